"""The pieces of ``teleseg bench recognition`` (:mod:`teleseg.bench.recognition`), one concern
each: :mod:`.splits` (data, splits, the paper's sensor noise), :mod:`.methods` (teleseg,
hmmlearn and DTW as tasks over slices of a test set), :mod:`.commits` (the commit study),
:mod:`.tempo` (the tempo study), :mod:`.stats` (error records, bootstrap intervals),
:mod:`.report` (targets, tables, files, figures), :mod:`.context` (what a worker reads) and
:mod:`.runner` (the worker pool, any start method)."""
