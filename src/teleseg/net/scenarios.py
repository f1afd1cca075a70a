"""Named network scenarios: a pair of one-way links (remote->edge, edge->remote).

Each scenario is a one-way delay model per direction built from a published figure, plus jitter
and loss parameters with documented defaults. ``make_scenario(name, ...)`` returns two
:class:`~teleseg.net.links.Link` objects with independent random streams (spawned from
``seed``). For the round-trip-time (RTT) figures the one-way delay is ``RTT / 2`` in each
direction (symmetric paths).

Scenarios (one-way delays; "± j" is uniform jitter of half-width j, the default ``jitter``):

============================  =================================================================
``same-region``               RTT 2 ms: 1 ms ± 0.2 ms. Typical intra-region (same cloud
                              region, different availability zone) round trips of 1-2 ms.
``5g-uplink``                 One-way mean 6.5 ms, p99 9.9 ms: a shifted gamma (shape 2) fitted
                              to that mean and 99th percentile (``ShiftedGamma.fit``), the same
                              model in both directions; default jitter 0. Figures from published
                              5G (standalone) uplink user-plane latency measurements, as quoted
                              in this project's brief.
``washington-london``         RTT 75 ms: 37.5 ms ± 1 ms.
``dallas-tokyo``              RTT 143 ms: 71.5 ms ± 2 ms.
``frankfurt-tokyo``           RTT 232 ms: 116 ms ± 3 ms.
``sydney-sao-paulo``          RTT 328 ms: 164 ms ± 4 ms.
``paper-<d>``                 The paper's (section 7.2) constant one-way delays ``d`` seconds,
                              0 < d <= 1.5; registered: 0.1, 0.3, 0.5, 0.7, 1.0, 1.3, 1.4,
                              1.5 (the delays its protocols mitigate); any ``paper-<d>`` in
                              range is accepted, also written ``paper-<n>ms``. Default jitter 0.
``jittery-300``               300 ms ± 100 ms one way (the demo's adversarial link).
============================  =================================================================

The four inter-city RTTs are the kind of figure published in public city-to-city ping tables
(median round trips between data centres); the default jitters (about 2-3 % of the one-way
delay) are our assumption, not part of those sources.

Parameters of :func:`make_scenario`
-----------------------------------
``jitter`` (seconds)
    Half-width of a uniform jitter added around the scenario's fixed part (for ``5g-uplink``:
    around the gamma's shift, so the mean is unchanged unless the clip at 0 is reached).
    None: the scenario's default above.
``loss``
    None: the scenario default (0 for all: no loss); a float is a Bernoulli loss probability;
    a :class:`~teleseg.net.links.LossModel` (e.g. ``GilbertElliott``) is used for both links
    (each link keeps its own state).
``mode``
    ``"stream"`` (default: TCP-like, in order, retransmissions) or ``"datagram"``.
``rto``
    Stream retransmission timeout; None: ``max(0.2, RTT + 4 * jitter)`` (RFC 6298's
    ``SRTT + 4 RTTVAR`` with Linux's 200 ms floor, jitter standing in for RTTVAR).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .links import (
    BernoulliLoss,
    ConstantDelay,
    DelayModel,
    Link,
    LossModel,
    ShiftedGamma,
    UniformJitter,
)

__all__ = ["Scenario", "SCENARIOS", "list_scenarios", "make_scenario", "get_scenario",
           "FIVE_G_MEAN", "FIVE_G_P99", "PAPER_MAX_DELAY"]

FIVE_G_MEAN = 6.5e-3
FIVE_G_P99 = 9.9e-3
PAPER_MAX_DELAY = 1.5
PAPER_DELAYS = (0.1, 0.3, 0.5, 0.7, 1.0, 1.3, 1.4, 1.5)


@dataclass(frozen=True)
class Scenario:
    """A named scenario: how to build the one-way delay model of each direction.

    ``build(jitter) -> DelayModel``; ``mean_one_way`` is the nominal one-way mean delay (s).
    """

    name: str
    description: str
    source: str
    mean_one_way: float
    default_jitter: float
    build: Callable[[float], DelayModel]
    default_loss: float = 0.0

    @property
    def rtt(self) -> float:
        return 2.0 * self.mean_one_way


def _uniform(one_way: float) -> Callable[[float], DelayModel]:
    def build(jitter: float) -> DelayModel:
        return UniformJitter(one_way, jitter) if jitter > 0 else ConstantDelay(one_way)
    return build


def _five_g(jitter: float) -> DelayModel:
    g = ShiftedGamma.fit(FIVE_G_MEAN, FIVE_G_P99, q=0.99, shape=2.0)
    if jitter <= 0:
        return g
    # the jitter goes around the fixed part: shift +- jitter, then the gamma queueing part
    return UniformJitter(g.shift, jitter) + ShiftedGamma(0.0, g.mean_extra, g.shape)


def _rtt_scenario(name: str, rtt: float, jitter: float, source: str) -> Scenario:
    return Scenario(name, f"RTT {rtt * 1e3:g} ms: one way {rtt * 5e2:g} ms ± "
                    f"{jitter * 1e3:g} ms uniform jitter", source, rtt / 2.0, jitter,
                    _uniform(rtt / 2.0))


def _paper(d: float) -> Scenario:
    return Scenario(f"paper-{d:g}", f"constant one-way delay {d:g} s (paper section 7.2 range)",
                    "the paper's latency-tolerance figures (section 7.2)", d, 0.0, _uniform(d))


_PING = "public city-to-city ping statistics (median RTT between data centres)"

SCENARIOS: dict[str, Scenario] = {
    s.name: s for s in [
        _rtt_scenario("same-region", 2e-3, 0.2e-3,
                      "typical intra-region cloud round trip (1-2 ms)"),
        Scenario("5g-uplink", "5G uplink one way: shifted gamma, mean 6.5 ms, p99 9.9 ms",
                 "published 5G standalone uplink latency measurements (mean 6.5 ms, p99 9.9 "
                 "ms one way), as quoted in the project brief", FIVE_G_MEAN, 0.0, _five_g),
        _rtt_scenario("washington-london", 75e-3, 1e-3, _PING),
        _rtt_scenario("dallas-tokyo", 143e-3, 2e-3, _PING),
        _rtt_scenario("frankfurt-tokyo", 232e-3, 3e-3, _PING),
        _rtt_scenario("sydney-sao-paulo", 328e-3, 4e-3, _PING),
        *(_paper(d) for d in PAPER_DELAYS),
        Scenario("jittery-300", "300 ms ± 100 ms uniform one way (demo)", "the demo's "
                 "adversarial link", 0.3, 0.1, _uniform(0.3)),
    ]
}

_PAPER_RE = re.compile(r"^paper-(?P<num>\d+(?:\.\d*)?|\.\d+)(?P<ms>ms)?$")


def list_scenarios() -> list[str]:
    """The registered scenario names (``paper-<d>`` also accepts other d in (0, 1.5])."""
    return list(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """The :class:`Scenario` called ``name``; ValueError listing the known names if unknown."""
    if name in SCENARIOS:
        return SCENARIOS[name]
    m = _PAPER_RE.match(name)
    if m:
        d = float(m["num"]) * (1e-3 if m["ms"] else 1.0)
        if not 0.0 < d <= PAPER_MAX_DELAY:
            raise ValueError(f"scenario {name!r}: the paper's delays are in (0, "
                             f"{PAPER_MAX_DELAY}] s, got {d:g} s")
        return _paper(d)
    raise ValueError(f"unknown scenario {name!r}; known scenarios: "
                     f"{', '.join(list_scenarios())} (and paper-<d> for 0 < d <= "
                     f"{PAPER_MAX_DELAY} s)")


def make_scenario(name: str, seed: int = 0, jitter: float | None = None,
                  loss: float | LossModel | None = None, mode: str = "stream",
                  rto: float | None = None, record: bool = False) -> tuple[Link, Link]:
    """Build the scenario's ``(remote_to_edge, edge_to_remote)`` links.

    The two links get independent random streams spawned from ``seed``. See the module
    docstring for ``jitter``, ``loss``, ``mode`` and ``rto``.
    """
    sc = get_scenario(name)
    if jitter is None:
        jitter = sc.default_jitter
    jitter = float(jitter)
    if not (math.isfinite(jitter) and jitter >= 0.0):
        raise ValueError(f"make_scenario: jitter must be >= 0 seconds, got {jitter!r}")
    if loss is None:
        loss = sc.default_loss
    if isinstance(loss, LossModel):
        loss_model = loss
    else:
        loss_model = BernoulliLoss(float(loss))
    if rto is None:
        rto = max(0.2, sc.rtt + 4.0 * jitter)
    delay = sc.build(jitter)
    up, down = np.random.SeedSequence(seed).spawn(2)
    return (Link(delay, loss=loss_model, mode=mode, rto=rto, seed=up, record=record),
            Link(delay, loss=loss_model, mode=mode, rto=rto, seed=down, record=record))
