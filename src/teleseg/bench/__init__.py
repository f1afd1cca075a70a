"""Benchmarks that the `teleseg bench` command runs (scripts under bench/ wrap them).

* :mod:`teleseg.bench.speed`: online update, synthesis and training speed.
* :mod:`teleseg.bench.recognition`: Fig. 7, recognition and synthesis error against the length
  of the partial trajectory, commit-rule trade-off, hmmlearn and DTW baselines.
"""
