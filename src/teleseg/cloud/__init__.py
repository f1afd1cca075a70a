"""The Cloud: learns every letter's models and serves them as one model bank."""

from .bank import Bank, BankError, load_bank, save_bank
from .train import TrainConfig, train_bank

__all__ = ["Bank", "BankError", "TrainConfig", "load_bank", "save_bank", "train_bank"]
