"""One-way network link models: delay, loss, duplication, reordering, outages.

Everything here is pure and seeded: a :class:`Link` owns a :class:`numpy.random.Generator`
family derived from its seed and never touches a socket, a clock or a file (except
:meth:`TraceDelay.from_csv`, which only reads the trace once). All times are in **seconds**.

The core call is :meth:`Link.send`::

    link = Link(UniformJitter(0.300, 0.100), loss=BernoulliLoss(0.01), mode="datagram", seed=1)
    link.send(0.0, "hello")        # -> [(0.27..., "hello")]   (one copy)
                                   # -> []                      (lost)
                                   # -> [(t1, m), (t2, m)]      (duplicated)

Building blocks
---------------
Delay models (``sample(t_send, rng) -> delay``; combine with ``+``, the sum is clipped at 0):
:class:`ConstantDelay`, :class:`UniformJitter`, :class:`ShiftedGamma`, :class:`LogNormalDelay`,
:class:`TraceDelay`.

Loss models (a small state machine stepped once per transmission; the state lives in the
link, so one model object may be shared by several links): :class:`BernoulliLoss`,
:class:`GilbertElliott`.

Other impairments: :class:`Duplication`, :class:`Reorder`, :class:`Outage`.

Delivery modes
--------------
``mode="datagram"`` (UDP-like)
    Each message is delivered independently at ``t_tx + delay`` (``t_tx`` is the send time,
    plus the :class:`Reorder` hold if drawn). Independent delays therefore reorder messages
    whenever the jitter exceeds the send interval. Lost messages (loss model or outage) are
    gone; duplicated messages arrive twice.

``mode="stream"`` (TCP-like, the simple model used here)
    * A message sent during an :class:`Outage` is held and first transmitted at the end of
      the outage interval.
    * Each transmission attempt is subject to the loss model. A lost attempt is retransmitted
      ``rto`` seconds later (fixed retransmission timeout, no exponential backoff; an attempt
      that would fall inside an outage waits for its end). After ``max_retries``
      retransmissions have failed too, the message is given up (returned as lost) and does not
      block the messages after it; with ``max_retries`` large this essentially never happens
      for loss rates < 1.
    * The successful attempt at ``t_attempt`` gets one delay draw ``d`` (evaluated at
      ``t_attempt``), plus the :class:`Reorder` hold if drawn.
    * In-order delivery (head-of-line blocking): ``arrival_i = max(t_attempt_i + d_i + hold_i,
      arrival_{i-1})`` over the messages actually delivered, so a slow message delays every
      message behind it and arrival times are non-decreasing in send order.
    * :class:`Duplication` is ignored: the transport de-duplicates, the application sees each
      message once.

Randomness is split into independent streams (delay, loss, duplication, reorder) spawned from
the seed, and every message draws exactly one delay, whether it is delivered or not. So for the
same seed and no loss, the stream mode's arrivals are the running maximum of the datagram
mode's arrivals: stream delays are never shorter than datagram ones.

Send times must be non-decreasing (one sender, one link).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np


def _stats():
    """scipy.stats, imported when a quantile is first asked for: it costs a live node's start
    a second or more (seconds on a loaded machine), and only the link models' quantiles use
    it."""
    from scipy import stats

    return stats


__all__ = [
    "DelayModel", "ConstantDelay", "UniformJitter", "ShiftedGamma", "LogNormalDelay",
    "TraceDelay", "SumDelay", "TraceFormatError",
    "LossModel", "NoLoss", "BernoulliLoss", "GilbertElliott",
    "Duplication", "Reorder", "Outage",
    "Link", "SendRecord", "LinkStats", "measure",
]

Mode = Literal["datagram", "stream"]


def _check_finite(owner: str, name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: {name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{owner}: {name} must be finite, got {value!r}")
    return v


def _check_nonneg(owner: str, name: str, value: float) -> float:
    v = _check_finite(owner, name, value)
    if v < 0.0:
        raise ValueError(f"{owner}: {name} must be >= 0 seconds, got {value!r}")
    return v


def _check_prob(owner: str, name: str, value: float) -> float:
    v = _check_finite(owner, name, value)
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{owner}: {name} must be a probability in [0, 1], got {value!r}")
    return v


# --------------------------------------------------------------------------------------------
# delay models


class DelayModel:
    """A one-way delay distribution, possibly depending on the send time.

    Subclasses implement ``sample(t_send, rng) -> float`` (seconds, >= 0). ``a + b`` builds a
    :class:`SumDelay` (total clipped at 0).
    """

    def sample(self, t_send: float, rng: np.random.Generator) -> float:  # pragma: no cover
        raise NotImplementedError

    def __add__(self, other: DelayModel) -> SumDelay:
        if not isinstance(other, DelayModel):
            return NotImplemented
        left = self.parts if isinstance(self, SumDelay) else (self,)
        right = other.parts if isinstance(other, SumDelay) else (other,)
        return SumDelay(left + right)


@dataclass(frozen=True)
class ConstantDelay(DelayModel):
    """Constant delay.

    Parameters
    ----------
    d : float
        One-way delay in seconds, >= 0.
    """

    d: float

    def __post_init__(self):
        object.__setattr__(self, "d", _check_nonneg("ConstantDelay", "d", self.d))

    def sample(self, t_send, rng):
        return self.d

    def mean(self) -> float:
        return self.d

    def quantile(self, q: float) -> float:
        return self.d


@dataclass(frozen=True)
class UniformJitter(DelayModel):
    """Uniform jitter: ``base + U(-jitter, +jitter)``, clipped at 0.

    Parameters
    ----------
    base : float
        Centre delay in seconds, >= 0.
    jitter : float
        Half-width of the uniform jitter in seconds, >= 0. If ``jitter > base`` the lower part
        is clipped to 0 (so the mean is then above ``base``).
    """

    base: float
    jitter: float

    def __post_init__(self):
        object.__setattr__(self, "base", _check_nonneg("UniformJitter", "base", self.base))
        object.__setattr__(self, "jitter", _check_nonneg("UniformJitter", "jitter", self.jitter))

    def sample(self, t_send, rng):
        if self.jitter == 0.0:
            return self.base
        return max(0.0, self.base + self.jitter * (2.0 * rng.random() - 1.0))

    def mean(self) -> float:
        lo, hi = self.base - self.jitter, self.base + self.jitter
        if lo >= 0.0 or self.jitter == 0.0:
            return self.base
        # E[max(0, U(lo, hi))] = hi^2 / (2 (hi - lo))
        return hi * hi / (2.0 * (hi - lo))

    def quantile(self, q: float) -> float:
        return max(0.0, self.base - self.jitter + 2.0 * self.jitter * q)


@dataclass(frozen=True)
class ShiftedGamma(DelayModel):
    """Heavy(ier)-tailed delay: ``shift + Gamma(shape, scale=mean_extra / shape)``.

    A classic fit for one-way delays: a fixed propagation/processing part plus a right-skewed
    queueing part.

    Parameters
    ----------
    shift : float
        Minimum delay in seconds, >= 0.
    mean_extra : float
        Mean of the gamma part in seconds, > 0 (the total mean is ``shift + mean_extra``).
    shape : float
        Gamma shape ``k`` > 0; smaller is more skewed (``k=1`` is exponential).
    """

    shift: float
    mean_extra: float
    shape: float = 2.0

    def __post_init__(self):
        object.__setattr__(self, "shift", _check_nonneg("ShiftedGamma", "shift", self.shift))
        me = _check_finite("ShiftedGamma", "mean_extra", self.mean_extra)
        if me <= 0.0:
            raise ValueError(f"ShiftedGamma: mean_extra must be > 0 seconds, got {me!r}")
        k = _check_finite("ShiftedGamma", "shape", self.shape)
        if k <= 0.0:
            raise ValueError(f"ShiftedGamma: shape must be > 0, got {k!r}")
        object.__setattr__(self, "mean_extra", me)
        object.__setattr__(self, "shape", k)

    @property
    def scale(self) -> float:
        return self.mean_extra / self.shape

    def sample(self, t_send, rng):
        return self.shift + rng.gamma(self.shape, self.scale)

    def mean(self) -> float:
        return self.shift + self.mean_extra

    def quantile(self, q: float) -> float:
        return self.shift + float(_stats().gamma.ppf(q, self.shape, scale=self.scale))

    @classmethod
    def fit(cls, mean: float, q_value: float, q: float = 0.99, shape: float = 2.0
            ) -> ShiftedGamma:
        """The shifted gamma with the given ``shape``, ``mean`` and ``q``-quantile ``q_value``.

        With the shape fixed, ``q_value - mean = scale * (G_k^{-1}(q) - k)`` gives the scale and
        ``shift = mean - k * scale``. Raises ValueError if the implied shift is negative (the
        tail is too heavy for this shape: lower ``shape``).
        """
        mean = _check_finite("ShiftedGamma.fit", "mean", mean)
        q_value = _check_finite("ShiftedGamma.fit", "q_value", q_value)
        if not 0.0 < q < 1.0:
            raise ValueError(f"ShiftedGamma.fit: q must be in (0, 1), got {q!r}")
        if q_value <= mean:
            raise ValueError(
                f"ShiftedGamma.fit: q_value must exceed mean, got {q_value!r} <= {mean!r}")
        g = float(_stats().gamma.ppf(q, shape))
        if g <= shape:
            raise ValueError(f"ShiftedGamma.fit: q={q} is not above the mean for shape={shape}")
        scale = (q_value - mean) / (g - shape)
        shift = mean - shape * scale
        if shift < 0.0:
            raise ValueError(
                f"ShiftedGamma.fit: shape={shape} implies a negative shift ({shift:.3g} s); "
                "use a smaller shape")
        return cls(shift=shift, mean_extra=shape * scale, shape=shape)


@dataclass(frozen=True)
class LogNormalDelay(DelayModel):
    """Log-normal delay: ``shift + exp(N(log(median), sigma^2))``.

    Parameters
    ----------
    median : float
        Median of the log-normal part in seconds, > 0 (the total median is
        ``shift + median``).
    sigma : float
        Standard deviation of the log of the delay, >= 0 (0 is constant).
    shift : float
        Minimum delay in seconds, >= 0 (default 0).
    """

    median: float
    sigma: float
    shift: float = 0.0

    def __post_init__(self):
        m = _check_finite("LogNormalDelay", "median", self.median)
        if m <= 0.0:
            raise ValueError(f"LogNormalDelay: median must be > 0 seconds, got {m!r}")
        object.__setattr__(self, "median", m)
        object.__setattr__(self, "sigma", _check_nonneg("LogNormalDelay", "sigma", self.sigma))
        object.__setattr__(self, "shift", _check_nonneg("LogNormalDelay", "shift", self.shift))

    def sample(self, t_send, rng):
        return self.shift + self.median * math.exp(self.sigma * rng.standard_normal())

    def mean(self) -> float:
        return self.shift + self.median * math.exp(0.5 * self.sigma ** 2)

    def quantile(self, q: float) -> float:
        return self.shift + self.median * math.exp(self.sigma * float(_stats().norm.ppf(q)))

    @classmethod
    def fit(cls, mean: float, q_value: float, q: float = 0.99, shift: float = 0.0
            ) -> LogNormalDelay:
        """The log-normal with the given ``shift``, ``mean`` and ``q``-quantile ``q_value``.

        Solves ``log((q_value - shift) / (mean - shift)) = z sigma - sigma^2 / 2`` (``z`` the
        normal ``q``-quantile) for the smaller root ``sigma``.
        """
        mean = _check_finite("LogNormalDelay.fit", "mean", mean)
        q_value = _check_finite("LogNormalDelay.fit", "q_value", q_value)
        shift = _check_nonneg("LogNormalDelay.fit", "shift", shift)
        if not 0.5 < q < 1.0:
            raise ValueError(f"LogNormalDelay.fit: q must be in (0.5, 1), got {q!r}")
        if not shift < mean < q_value:
            raise ValueError("LogNormalDelay.fit: need shift < mean < q_value, got "
                             f"{shift!r}, {mean!r}, {q_value!r}")
        z = float(_stats().norm.ppf(q))
        r = math.log((q_value - shift) / (mean - shift))
        disc = z * z - 2.0 * r
        if disc < 0.0:
            raise ValueError("LogNormalDelay.fit: no log-normal has this mean and quantile "
                             "(q_value too far above the mean); raise shift")
        sigma = z - math.sqrt(disc)
        median = (mean - shift) * math.exp(-0.5 * sigma * sigma)
        return cls(median=median, sigma=sigma, shift=shift)


class TraceFormatError(ValueError):
    """A malformed delay trace file; the message names the file and the line."""


@dataclass(frozen=True)
class TraceDelay(DelayModel):
    """Replay of a measured one-way delay trace.

    The delay of a message sent at ``t`` is looked up in the trace by its send time:

    * ``interpolation="linear"`` (default): linear interpolation between the two trace samples
      around ``t``;
    * ``interpolation="step"``: the delay of the last trace sample at or before ``t``
      (zero-order hold).

    Before the first sample the first delay is used. After the last sample the last delay is
    held, or with ``loop=True`` the trace repeats with period ``times[-1] - times[0]`` (plus the
    mean sample spacing, so the first and last samples do not collide).
    The lookup is deterministic; ``rng`` is not used.

    Parameters
    ----------
    times : array, shape (n,)
        Trace time stamps in seconds, strictly increasing.
    delays : array, shape (n,)
        One-way delays in seconds, >= 0.
    """

    times: np.ndarray
    delays: np.ndarray
    interpolation: Literal["linear", "step"] = "linear"
    loop: bool = False
    source: str = field(default="<array>", compare=False)

    def __post_init__(self):
        t = np.asarray(self.times, dtype=float).reshape(-1)
        d = np.asarray(self.delays, dtype=float).reshape(-1)
        if t.size == 0:
            raise ValueError("TraceDelay: times must not be empty")
        if t.shape != d.shape:
            raise ValueError(f"TraceDelay: times and delays must have the same length, got "
                             f"{t.size} and {d.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(d))):
            raise ValueError("TraceDelay: times and delays must be finite")
        if np.any(np.diff(t) <= 0):
            raise ValueError("TraceDelay: times must be strictly increasing")
        if np.any(d < 0):
            raise ValueError("TraceDelay: delays must be >= 0 seconds")
        if self.interpolation not in ("linear", "step"):
            raise ValueError(f"TraceDelay: interpolation must be 'linear' or 'step', got "
                             f"{self.interpolation!r}")
        t.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "delays", d)

    @property
    def period(self) -> float:
        """Loop period: the trace span plus one mean sample spacing (0 for one sample)."""
        t = self.times
        if t.size < 2:
            return 0.0
        return float(t[-1] - t[0]) * t.size / (t.size - 1)

    @classmethod
    def from_csv(cls, path: str | Path, interpolation: Literal["linear", "step"] = "linear",
                 loop: bool = False) -> TraceDelay:
        """Read a trace from a CSV file with a header ``t,delay`` (seconds).

        Blank lines and lines starting with ``#`` are skipped. Raises
        :class:`TraceFormatError` (a ValueError) naming the file and line for a missing or wrong
        header, a row without exactly two numbers, a non-finite or negative value, or a time
        that does not increase; FileNotFoundError if the file does not exist.
        """
        path = Path(path)
        times: list[float] = []
        delays: list[float] = []
        header_seen = False
        with path.open(newline="") as fh:
            for lineno, row in enumerate(csv.reader(fh), start=1):
                cells = [c.strip() for c in row]
                if not cells or all(c == "" for c in cells) or cells[0].startswith("#"):
                    continue
                where = f"{path}:{lineno}"
                if not header_seen:
                    if [c.lower() for c in cells] != ["t", "delay"]:
                        raise TraceFormatError(
                            f"{where}: expected the header 't,delay', got {','.join(cells)!r}")
                    header_seen = True
                    continue
                if len(cells) != 2:
                    raise TraceFormatError(
                        f"{where}: expected 2 columns (t,delay), got {len(cells)}")
                try:
                    t, d = float(cells[0]), float(cells[1])
                except ValueError:
                    raise TraceFormatError(
                        f"{where}: not a number in {','.join(cells)!r}") from None
                if not (math.isfinite(t) and math.isfinite(d)):
                    raise TraceFormatError(f"{where}: values must be finite")
                if d < 0:
                    raise TraceFormatError(f"{where}: delay must be >= 0 seconds, got {d!r}")
                if times and t <= times[-1]:
                    raise TraceFormatError(
                        f"{where}: t must increase strictly, got {t!r} after {times[-1]!r}")
                times.append(t)
                delays.append(d)
        if not header_seen:
            raise TraceFormatError(f"{path}: empty trace file (expected the header 't,delay')")
        if not times:
            raise TraceFormatError(f"{path}: the trace has a header but no rows")
        return cls(np.array(times), np.array(delays), interpolation=interpolation, loop=loop,
                   source=str(path))

    def delay_at(self, t: float) -> float:
        """The trace delay for a message sent at ``t`` (see the class docstring)."""
        times, delays = self.times, self.delays
        if self.loop and times.size > 1:
            t = times[0] + (t - times[0]) % self.period
        if self.interpolation == "linear":
            # beyond the last sample of a looped trace, interpolate back to the first one
            if self.loop and times.size > 1 and t > times[-1]:
                w = (t - times[-1]) / (times[0] + self.period - times[-1])
                return float((1.0 - w) * delays[-1] + w * delays[0])
            return float(np.interp(t, times, delays))
        i = int(np.searchsorted(times, t, side="right")) - 1
        return float(delays[max(i, 0)])

    def sample(self, t_send, rng):
        return self.delay_at(t_send)

    def mean(self) -> float:
        return float(np.mean(self.delays))


@dataclass(frozen=True)
class SumDelay(DelayModel):
    """The sum of independent delay components, clipped at 0 (built by ``a + b``)."""

    parts: tuple[DelayModel, ...]

    def __post_init__(self):
        parts = tuple(self.parts)
        if not parts:
            raise ValueError("SumDelay: parts must not be empty")
        for p in parts:
            if not isinstance(p, DelayModel):
                raise ValueError(f"SumDelay: parts must be DelayModels, got {p!r}")
        object.__setattr__(self, "parts", parts)

    def sample(self, t_send, rng):
        return max(0.0, sum(p.sample(t_send, rng) for p in self.parts))

    def mean(self) -> float:
        """Sum of the parts' means (exact unless the clip at 0 is active)."""
        return sum(p.mean() for p in self.parts)  # type: ignore[attr-defined]


# --------------------------------------------------------------------------------------------
# loss models


class LossModel:
    """Per-transmission loss process: ``step(state, t, rng) -> (lost, new_state)``.

    Parameters only; the state is created by ``initial_state(rng)`` and kept by the link.
    """

    def initial_state(self, rng: np.random.Generator) -> Any:
        return None

    def step(self, state: Any, t: float, rng: np.random.Generator
             ) -> tuple[bool, Any]:  # pragma: no cover
        raise NotImplementedError

    def stationary_loss_rate(self) -> float:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class NoLoss(LossModel):
    """Nothing is lost."""

    def step(self, state, t, rng):
        return False, state

    def stationary_loss_rate(self) -> float:
        return 0.0


@dataclass(frozen=True)
class BernoulliLoss(LossModel):
    """Independent losses.

    Parameters
    ----------
    p : float
        Probability that a transmission is lost, in [0, 1].
    """

    p: float

    def __post_init__(self):
        object.__setattr__(self, "p", _check_prob("BernoulliLoss", "p", self.p))

    def step(self, state, t, rng):
        return (self.p > 0.0 and rng.random() < self.p), state

    def stationary_loss_rate(self) -> float:
        return self.p


@dataclass(frozen=True)
class GilbertElliott(LossModel):
    """Bursty losses: a two-state (Good/Bad) Markov chain stepped once per transmission.

    At each transmission the chain first moves (Good->Bad with probability ``p_gb``, Bad->Good
    with ``p_bg``), then the transmission is lost with the current state's loss probability.
    The initial state is drawn from the stationary distribution, so the loss process is
    stationary from the first message.

    Parameters
    ----------
    p_gb : float
        Good->Bad transition probability per transmission, in [0, 1].
    p_bg : float
        Bad->Good transition probability per transmission, in [0, 1] (mean burst length in
        the Bad state is ``1 / p_bg`` transmissions). ``p_gb + p_bg`` must be > 0.
    loss_good : float
        Loss probability in the Good state (default 0).
    loss_bad : float
        Loss probability in the Bad state (default 1: the Gilbert model).
    """

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def __post_init__(self):
        for name in ("p_gb", "p_bg", "loss_good", "loss_bad"):
            object.__setattr__(self, name, _check_prob("GilbertElliott", name,
                                                       getattr(self, name)))
        if self.p_gb + self.p_bg <= 0.0:
            raise ValueError("GilbertElliott: p_gb + p_bg must be > 0 (the chain must move)")

    def stationary_bad(self) -> float:
        """Long-run fraction of transmissions in the Bad state: ``p_gb / (p_gb + p_bg)``."""
        return self.p_gb / (self.p_gb + self.p_bg)

    def stationary_loss_rate(self) -> float:
        """Long-run loss rate ``(p_bg loss_good + p_gb loss_bad) / (p_gb + p_bg)``."""
        pi_b = self.stationary_bad()
        return (1.0 - pi_b) * self.loss_good + pi_b * self.loss_bad

    def initial_state(self, rng):
        return bool(rng.random() < self.stationary_bad())  # True = Bad

    def step(self, state, t, rng):
        u_move, u_loss = rng.random(2)
        bad = (u_move >= self.p_bg) if state else (u_move < self.p_gb)
        p = self.loss_bad if bad else self.loss_good
        return bool(u_loss < p), bad


@dataclass(frozen=True)
class _AnyLoss(LossModel):
    models: tuple[LossModel, ...]

    def initial_state(self, rng):
        return tuple(m.initial_state(rng) for m in self.models)

    def step(self, state, t, rng):
        lost = False
        new = []
        for m, s in zip(self.models, state, strict=True):
            lo, s2 = m.step(s, t, rng)
            lost = lost or lo
            new.append(s2)
        return lost, tuple(new)

    def stationary_loss_rate(self) -> float:
        keep = 1.0
        for m in self.models:
            keep *= 1.0 - m.stationary_loss_rate()
        return 1.0 - keep


# --------------------------------------------------------------------------------------------
# other impairments


@dataclass(frozen=True)
class Duplication:
    """Datagram duplication.

    Parameters
    ----------
    p : float
        Probability that a delivered datagram arrives twice, in [0, 1].
    extra_delay : float
        The copy arrives this many seconds after the original (>= 0).

    Ignored in stream mode (the transport de-duplicates).
    """

    p: float
    extra_delay: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "p", _check_prob("Duplication", "p", self.p))
        object.__setattr__(self, "extra_delay",
                           _check_nonneg("Duplication", "extra_delay", self.extra_delay))


@dataclass(frozen=True)
class Reorder:
    """Explicit reordering: a message is held back ``extra`` seconds with probability ``p``.

    In datagram mode the held message arrives after the ones sent within ``extra`` after it;
    in stream mode the hold delays it and, by head-of-line blocking, everything behind it.

    Parameters
    ----------
    p : float
        Probability of holding a message, in [0, 1].
    extra : float
        Hold time in seconds, >= 0.
    """

    p: float
    extra: float

    def __post_init__(self):
        object.__setattr__(self, "p", _check_prob("Reorder", "p", self.p))
        object.__setattr__(self, "extra", _check_nonneg("Reorder", "extra", self.extra))


@dataclass(frozen=True)
class Outage:
    """Link outages over half-open send-time intervals ``[t0, t1)``.

    A message whose transmission time falls in an interval is lost in datagram mode and held
    until ``t1`` (then transmitted) in stream mode. Messages already in flight when an outage
    starts are not affected (the outage acts at transmission time).

    Parameters
    ----------
    intervals : sequence of (t0, t1)
        Outage intervals in seconds, ``t0 < t1``; they are sorted and overlapping or touching
        intervals are merged.
    """

    intervals: tuple[tuple[float, float], ...]

    def __post_init__(self):
        ivs = []
        for i, iv in enumerate(self.intervals):
            try:
                t0, t1 = iv
            except (TypeError, ValueError):
                raise ValueError(f"Outage: intervals[{i}] must be a pair (t0, t1), "
                                 f"got {iv!r}") from None
            t0 = _check_finite("Outage", f"intervals[{i}][0]", t0)
            t1 = _check_finite("Outage", f"intervals[{i}][1]", t1)
            if not t0 < t1:
                raise ValueError(f"Outage: intervals[{i}] must have t0 < t1, got {iv!r}")
            ivs.append((t0, t1))
        ivs.sort()
        merged: list[tuple[float, float]] = []
        for t0, t1 in ivs:
            if merged and t0 <= merged[-1][1]:
                merged[-1] = (merged[-1][0], max(merged[-1][1], t1))
            else:
                merged.append((t0, t1))
        object.__setattr__(self, "intervals", tuple(merged))
        object.__setattr__(self, "_starts", np.array([a for a, _ in merged]))

    def end_of(self, t: float) -> float | None:
        """The end of the outage containing ``t``, or None if the link is up at ``t``."""
        i = int(np.searchsorted(self._starts, t, side="right")) - 1  # type: ignore[attr-defined]
        if i >= 0 and t < self.intervals[i][1]:
            return self.intervals[i][1]
        return None


# --------------------------------------------------------------------------------------------
# the link


@dataclass(frozen=True)
class SendRecord:
    """What happened to one message: its sequence number, send time and arrival times."""

    seq: int
    t_send: float
    arrivals: tuple[float, ...]


class Link:
    """A one-way link: ``send(t_send, message) -> [(arrival_time, message), ...]``.

    Parameters
    ----------
    delay : DelayModel or float
        One-way delay model (a float is a :class:`ConstantDelay`).
    loss : LossModel, float, sequence of LossModel, or None
        Loss process (a float is a :class:`BernoulliLoss`; a sequence loses a transmission if
        any member does). None: no loss.
    duplication : Duplication or None
    reorder : Reorder or None
    outage : Outage, sequence of (t0, t1), or None
    mode : "datagram" or "stream"
        Delivery semantics, see the module docstring.
    rto : float
        Stream mode: retransmission timeout in seconds (> 0), fixed, no backoff.
    max_retries : int
        Stream mode: retransmissions before a message is given up (>= 0).
    seed : int, numpy SeedSequence, or None
        Seed of the link's random streams (None: fresh entropy, not reproducible).
    record : bool
        Keep a :class:`SendRecord` per message in ``records`` (for :class:`LinkStats`).
    """

    def __init__(self, delay: DelayModel | float, *,
                 loss: LossModel | float | Sequence[LossModel] | None = None,
                 duplication: Duplication | None = None, reorder: Reorder | None = None,
                 outage: Outage | Iterable[tuple[float, float]] | None = None,
                 mode: Mode = "datagram", rto: float = 0.2, max_retries: int = 16,
                 seed: int | np.random.SeedSequence | None = 0, record: bool = False):
        if not isinstance(delay, DelayModel):
            delay = ConstantDelay(_check_nonneg("Link", "delay", delay))
        self.delay = delay
        if loss is None:
            loss = NoLoss()
        elif isinstance(loss, LossModel):
            pass
        elif isinstance(loss, (int, float)):
            loss = BernoulliLoss(loss)
        else:
            models = tuple(loss)
            if not all(isinstance(m, LossModel) for m in models):
                raise ValueError(f"Link: loss must be a LossModel, a probability or a sequence "
                                 f"of LossModels, got {loss!r}")
            loss = _AnyLoss(models)
        self.loss: LossModel = loss
        if duplication is not None and not isinstance(duplication, Duplication):
            raise ValueError(f"Link: duplication must be a Duplication, got {duplication!r}")
        if reorder is not None and not isinstance(reorder, Reorder):
            raise ValueError(f"Link: reorder must be a Reorder, got {reorder!r}")
        if outage is not None and not isinstance(outage, Outage):
            outage = Outage(tuple(outage))
        self.duplication = duplication
        self.reorder = reorder
        self.outage = outage
        if mode not in ("datagram", "stream"):
            raise ValueError(f"Link: mode must be 'datagram' or 'stream', got {mode!r}")
        self.mode: Mode = mode
        rto = _check_finite("Link", "rto", rto)
        if rto <= 0.0:
            raise ValueError(f"Link: rto must be > 0 seconds, got {rto!r}")
        self.rto = rto
        if int(max_retries) != max_retries or max_retries < 0:
            raise ValueError(f"Link: max_retries must be an integer >= 0, got {max_retries!r}")
        self.max_retries = int(max_retries)
        self.seed = seed
        self.record = bool(record)
        self.reset()

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """Rewind to the initial state (optionally with a new seed) and clear the records."""
        if seed is not None:
            self.seed = seed
        ss = (self.seed if isinstance(self.seed, np.random.SeedSequence)
              else np.random.SeedSequence(self.seed))
        if isinstance(self.seed, np.random.SeedSequence):
            # re-derive from the entropy so that reset() replays the same streams
            ss = np.random.SeedSequence(ss.entropy, spawn_key=ss.spawn_key)
        r_delay, r_loss, r_dup, r_reo = (np.random.default_rng(s) for s in ss.spawn(4))
        self._rng_delay, self._rng_loss, self._rng_dup, self._rng_reorder = (
            r_delay, r_loss, r_dup, r_reo)
        self._loss_state = self.loss.initial_state(self._rng_loss)
        self._last_send = -math.inf
        self._last_arrival = -math.inf
        self._seq = 0
        self.records: list[SendRecord] = []

    def __repr__(self) -> str:
        return (f"Link(delay={self.delay!r}, loss={self.loss!r}, mode={self.mode!r}, "
                f"seed={self.seed!r})")

    def _outage_end(self, t: float) -> float | None:
        return None if self.outage is None else self.outage.end_of(t)

    def _hold(self) -> float:
        r = self.reorder
        if r is None or r.p == 0.0:
            return 0.0
        return r.extra if self._rng_reorder.random() < r.p else 0.0

    def send(self, t_send: float, message: object) -> list[tuple[float, object]]:
        """Send ``message`` at ``t_send``; return its ``(arrival_time, message)`` deliveries.

        Empty if lost, two entries if duplicated (datagram mode), sorted by arrival time.
        ``t_send`` must be finite and not earlier than the previous send.
        """
        t_send = float(t_send)
        if not math.isfinite(t_send):
            raise ValueError(f"Link.send: t_send must be finite, got {t_send!r}")
        if t_send < self._last_send:
            raise ValueError(f"Link.send: t_send must be non-decreasing, got {t_send!r} after "
                             f"{self._last_send!r}")
        self._last_send = t_send
        if self.mode == "datagram":
            out = self._send_datagram(t_send, message)
        else:
            out = self._send_stream(t_send, message)
        if self.record:
            self.records.append(SendRecord(self._seq, t_send, tuple(a for a, _ in out)))
        self._seq += 1
        return out

    def _send_datagram(self, t: float, message):
        d = self.delay.sample(t, self._rng_delay)  # one delay draw per message, always
        hold = self._hold()
        lost, self._loss_state = self.loss.step(self._loss_state, t, self._rng_loss)
        if self._outage_end(t) is not None or lost:
            return []
        arrival = t + hold + d
        dup = self.duplication
        if dup is not None and dup.p > 0.0 and self._rng_dup.random() < dup.p:
            return [(arrival, message), (arrival + dup.extra_delay, message)]
        return [(arrival, message)]

    def _send_stream(self, t: float, message):
        t_try = t
        delivered = False
        for _ in range(self.max_retries + 1):
            end = self._outage_end(t_try)
            if end is not None:
                t_try = end
            lost, self._loss_state = self.loss.step(self._loss_state, t_try, self._rng_loss)
            if not lost:
                delivered = True
                break
            t_try += self.rto
        d = self.delay.sample(t_try, self._rng_delay)
        hold = self._hold()
        if not delivered:
            return []
        arrival = max(t_try + hold + d, self._last_arrival)
        self._last_arrival = arrival
        return [(arrival, message)]

    def stats(self) -> LinkStats:
        """Summary of the recorded sends (needs ``record=True``)."""
        return LinkStats.from_records(self.records)


# --------------------------------------------------------------------------------------------
# statistics


@dataclass(frozen=True)
class LinkStats:
    """Summary of a run over a link.

    Delays are those of each delivered message's first copy (``first arrival - t_send``).
    ``reordered`` counts delivered messages that arrived after a message sent later had
    already arrived (RFC 4737's reordered packets: a lower sequence number than the highest
    seen so far); ties in arrival time are not reordering.
    """

    n_sent: int
    n_delivered: int
    n_duplicates: int
    loss_rate: float
    mean: float
    median: float
    p99: float
    min: float
    max: float
    reordered: int

    @classmethod
    def from_records(cls, records: Iterable[SendRecord | tuple[float, Sequence[float]]]
                     ) -> LinkStats:
        """From :class:`SendRecord` objects or ``(t_send, arrival_times)`` pairs, in send
        order."""
        t_send: list[float] = []
        first: list[float] = []
        n_sent = n_dup = 0
        for r in records:
            ts, arr = (r.t_send, r.arrivals) if isinstance(r, SendRecord) else r
            n_sent += 1
            if len(arr):
                t_send.append(float(ts))
                first.append(float(min(arr)))
                n_dup += len(arr) - 1
        n_del = len(first)
        if n_del:
            a = np.asarray(first)
            delays = a - np.asarray(t_send)
            mean, median = float(delays.mean()), float(np.median(delays))
            p99 = float(np.quantile(delays, 0.99))
            lo, hi = float(delays.min()), float(delays.max())
            # reordered: arrives after a later-sent one; in arrival order (stable: ties keep
            # send order), count entries below the running maximum of send index
            order = np.argsort(a, kind="stable")
            running = np.maximum.accumulate(order)
            reordered = int(np.count_nonzero(order[1:] < running[:-1]))
        else:
            mean = median = p99 = lo = hi = math.nan
            reordered = 0
        loss = (n_sent - n_del) / n_sent if n_sent else math.nan
        return cls(n_sent=n_sent, n_delivered=n_del, n_duplicates=n_dup, loss_rate=loss,
                   mean=mean, median=median, p99=p99, min=lo, max=hi, reordered=reordered)

    def __str__(self) -> str:
        ms = 1e3
        return (f"{self.n_sent} sent, {self.n_delivered} delivered "
                f"(loss {100 * self.loss_rate:.2f} %, {self.n_duplicates} duplicates, "
                f"{self.reordered} reordered); delay mean {self.mean * ms:.2f} ms, "
                f"median {self.median * ms:.2f} ms, p99 {self.p99 * ms:.2f} ms")


def measure(link: Link, send_times: Iterable[float]) -> LinkStats:
    """Send a dummy message over ``link`` at each of ``send_times`` and summarize."""
    recs = [(t, tuple(a for a, _ in link.send(t, None))) for t in send_times]
    return LinkStats.from_records(recs)
