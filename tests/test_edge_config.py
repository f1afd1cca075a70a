"""The Edge's settings are checked when it is made (protocols.edge.Edge): a speed-up mode it
knows, a finite non-negative fit margin."""

from __future__ import annotations

import pytest

from teleseg.protocols import Edge


def test_the_edge_refuses_settings_it_cannot_run(small_bank):
    assert Edge(small_bank, fit_margin_s=0.0).fit_margin_s == 0.0
    assert Edge(small_bank, speedup_mode="fit").speedup_mode == "fit"
    for bad in (-0.1, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="fit_margin_s"):
            Edge(small_bank, fit_margin_s=bad)
    with pytest.raises(ValueError, match="speedup_mode"):
        Edge(small_bank, speedup_mode="fastest")
