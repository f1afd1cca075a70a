"""Models: GMM, HMM, HSMM and stationary-point segments as pure functions over parameters."""
