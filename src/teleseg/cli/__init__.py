"""The ``teleseg`` command line."""
