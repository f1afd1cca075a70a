#!/usr/bin/env python
"""Fig. 7 benchmark (recognition and synthesis error vs length, commit rules, baselines).

A thin wrapper of :mod:`teleseg.bench.recognition` (also ``teleseg bench recognition``); see its
docstring for the protocol, the options and the output layout::

    python bench/recognition_bench.py [--data DIR | --train DIR --test DIR] [--quick]
                                      [--json PATH] [--csv PATH] [--out DIR] [--seed N]
"""

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

from teleseg.bench.recognition import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
