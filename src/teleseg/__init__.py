"""teleseg: hide network latency in cloud-based teleoperation with shared motion models.

Roles, one sub-package each:

- :mod:`teleseg.data`     loaders (2Dletters, CSV folders), the embedded generator, features
- :mod:`teleseg.models`   GMM / HMM / HSMM / stationary-point segments as pure functions
- :mod:`teleseg.cloud`    training of the per-letter model bank and its file format
- :mod:`teleseg.viz`      figures (kept away from the math)
- :mod:`teleseg.cli`      the ``teleseg`` command
"""

__version__ = "0.1.0"
