"""teleseg: hide network latency in cloud-based teleoperation with shared motion models.

The library in a few lines (:mod:`teleseg.api`)::

    import teleseg

    bank = teleseg.train("2dletters")            # calibrated; the embedded generator if absent
    rec = teleseg.Recognizer(bank)
    for x, y, t in pen_samples:                   # cm, s, at the bank's rate
        r = rec.update(x, y, t)                   # None on a letter's first sample
        if r is not None and r.posterior > 0.99:
            plan = teleseg.Synthesizer(bank).finish(rec, position=robot_xy)
            break

Roles, one sub-package each:

- :mod:`teleseg.data`     loaders (2Dletters, CSV folders), the embedded generator, features
- :mod:`teleseg.models`   GMM / HMM / HSMM / stationary-point segments as pure functions
- :mod:`teleseg.cloud`    training of the per-letter model bank and its file format
- :mod:`teleseg.recognition`, :mod:`teleseg.synthesis`, :mod:`teleseg.protocols`: the Remote's
  and the Edge's blocks; :mod:`teleseg.sim`, :mod:`teleseg.live`: where they run
- :mod:`teleseg.viz`      figures (kept away from the math)
- :mod:`teleseg.cli`      the ``teleseg`` command
"""

__version__ = "0.1.0"

_API = ("Limits", "Recognition", "Recognizer", "Synthesizer", "Trajectory", "load", "save",
        "train")
__all__ = list(_API)


def __getattr__(name):  # the library's names, imported on first use (the CLI starts fast)
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'teleseg' has no attribute {name!r}")
