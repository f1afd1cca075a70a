"""One control period of many double-integrator plants at once: the tracking law, the safety
filter and the integration, compiled, in one call for all the plants of an Edge process (the
sessions :func:`teleseg.live.edge.run_edges` ticks).

:func:`step_integrators` does for every plant exactly what
:meth:`~teleseg.plants.integrator.IntegratorPlant.step` does for one: the same operations in
the same order on the same floats (the same accelerations and flags, the same counters, the
same state afterwards; ``tests/test_liveperf2.py`` checks it against the plants stepped one by
one, to 1e-12, on states and commands that trip every constraint).

Why compiled: on this machine one plant's step costs about 100 µs in Python (the safety filter
on floats 50, the tracking law on 2-vectors 21), and the same step as numpy arrays over the
plants about 590 µs for one plant and 670 / 810 µs for 5 / 10 (each of its ~100 numpy calls on
tiny arrays costs a few µs): numpy pays off only beyond about seven plants. The compiled kernel
(numba, the ``fast`` extra) costs a few µs per plant. Without numba, or for plants it cannot
take (another kind, such as the MuJoCo arm, whose physics step stays per session; other
limits, period or gains), :func:`step_plants` steps them one by one with their own ``step``.
"""

from __future__ import annotations

import math

import numpy as np

from .base import PlantState
from .integrator import IntegratorPlant, _vec
from .limits import _FLAGS, Intervention, _bound, _reach

try:  # the ``fast`` extra
    from numba import njit
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None

__all__ = ["HAVE_KERNEL", "batchable", "step_integrators", "step_plants", "warm"]

HAVE_KERNEL = njit is not None
"""Whether the compiled kernel is there (else :func:`step_plants` steps plants one by one)."""

_HOLD, _NONFINITE = int(Intervention.HOLD), int(Intervention.NONFINITE)
_ACC, _SPEED, _WORK = (int(Intervention.ACCELERATION), int(Intervention.SPEED),
                       int(Intervention.WORKSPACE))


def _key(plant):
    """Plants with the same key can be stepped together (None: never batched)."""
    if type(plant) is not IntegratorPlant:
        return None
    return (plant.limits, plant.dt, plant.gains)


_GROUPS: dict = {}  # key -> group number, once per plant (hashing limits costs µs)


def _group(plant) -> int:
    """The plant's group number (-1: not batched); limits, period and gains of a plant never
    change (frozen), so it is worked out once."""
    g = plant.__dict__.get("_batch_group")
    if g is None:
        k = _key(plant)
        g = -1 if k is None else _GROUPS.setdefault(k, len(_GROUPS))
        plant.__dict__["_batch_group"] = g
    return g


def batchable(plants) -> bool:
    """Whether :func:`step_integrators` can step ``plants`` together: all
    :class:`~teleseg.plants.integrator.IntegratorPlant` with the same limits, period and
    gains."""
    groups = {_group(p) for p in plants}
    return len(groups) == 1 and -1 not in groups


def _ball(w0, d, radius):
    """Largest ``s`` in [0, 1] with ``||w0 + s d|| <= radius`` (1-d arrays)."""
    n = w0.shape[0]
    dd = 0.0
    w11 = 0.0
    wd = 0.0
    w00 = 0.0
    for k in range(n):  # each sum in order from the first axis, as the scalar filter's
        dd += d[k] * d[k]
        w1 = w0[k] + d[k]
        w11 += w1 * w1
        wd += w0[k] * d[k]
        w00 += w0[k] * w0[k]
    if w11 <= radius * radius or dd == 0.0:
        return 1.0
    c = w00 - radius * radius
    disc = max(wd * wd - dd * c, 0.0)
    s = (-wd + math.sqrt(disc)) / dd
    return min(max(s, 0.0), 1.0)


def _norm(x):
    s = 0.0
    for k in range(x.shape[0]):
        s += x[k] * x[k]
    return math.sqrt(s)


def _steps(X, R, hold, AB, par, Xn, acc, flags):
    """The kernel: for each plant ``i`` (rows), :meth:`IntegratorPlant.step` on floats.
    ``X`` (N, 2n) states; ``R`` (N, 3n) setpoints (position, velocity, acceleration; NaN:
    malformed); ``hold`` (N,) rows without a setpoint; ``AB`` (2n, 3n) the plant's ``[A B]``;
    ``par``: ``kp, kd, a_max, v_max, dt``, then ``lo`` and ``hi`` of each axis (few arguments:
    numba's call costs per argument). Writes ``Xn``, ``acc``, ``flags``; returns the first
    row whose state is not finite (-1: none)."""
    N, n = acc.shape
    kp, kd, a_max, v_max, dt = par[0], par[1], par[2], par[3], par[4]
    lo, hi = par[5:5 + n], par[5 + n:5 + 2 * n]
    b = a_max / math.sqrt(n)
    a = np.empty(n)
    u = np.empty(n)
    c = np.empty(n)
    t = np.empty(n)
    d = np.empty(n)
    w0 = np.empty(n)
    dtd = np.empty(n)
    out = np.empty(n)
    for i in range(N):
        for k in range(2 * n):
            if not math.isfinite(X[i, k]):
                return i
        f = 0
        finite = not hold[i]
        for k in range(n):
            p, v = X[i, k], X[i, n + k]
            c[k] = min(max(-v / dt, -b), b)
            # the tracking law: acc_ref + kp (pos_ref - pos) + kd (vel_ref - vel)
            a[k] = R[i, 2 * n + k] + kp * (R[i, k] - p) + kd * (R[i, n + k] - v)
            if not math.isfinite(a[k]):
                finite = False
        if not finite:
            for k in range(n):
                acc[i, k] = c[k]
            flags[i] = _HOLD if hold[i] else _NONFINITE
        else:
            m = 0.0
            for k in range(n):
                m = max(m, abs(a[k]))
            if m > b:  # the direction without overflow, for huge commands
                for k in range(n):
                    u[k] = a[k] / m
                nu = _norm(u)
                if m * nu > a_max:
                    for k in range(n):
                        a[k] = u[k] * (a_max / nu)
                    f |= _ACC
            changed = False
            for k in range(n):
                p, v = X[i, k], X[i, n + k]
                hi_eff = max(hi[k], _reach(p, v, c[k], b, dt))
                lo_eff = min(lo[k], -_reach(-p, -v, -c[k], b, dt))
                a_up = max(_bound(p, v, hi_eff, b, dt), c[k])
                a_lo = min(-_bound(-p, -v, -lo_eff, b, dt), c[k])
                t[k] = min(max(a[k], a_lo), a_up)
                changed = changed or t[k] != a[k]
                d[k] = t[k] - c[k]
                w0[k] = v + c[k] * dt
                dtd[k] = d[k] * dt
            if changed:
                f |= _WORK
            s_acc = _ball(c, d, a_max)
            v_lim = max(v_max, _norm(w0))
            s_vel = _ball(w0, dtd, v_lim)
            if s_acc < 1.0:
                f |= _ACC
            if s_vel < 1.0:
                f |= _SPEED
            s = min(s_acc, s_vel)
            for k in range(n):
                out[k] = t[k] if s >= 1.0 else c[k] + s * d[k]
            na = _norm(out)
            for k in range(n):
                acc[i, k] = out[k] * (a_max / na) if na > a_max else out[k]
            flags[i] = f
        for r in range(2 * n):  # A x + B acc, summed as numpy's matrix-vector products
            xa = 0.0
            for k in range(2 * n):
                xa += AB[r, k] * X[i, k]
            xb = 0.0
            for k in range(n):
                xb += AB[r, 2 * n + k] * acc[i, k]
            Xn[i, r] = xa + xb
    return -1


if njit is not None:
    # the safety filter's per-axis helpers are limits.py's own, compiled here
    _reach = njit(cache=True, inline="always")(_reach)
    _bound = njit(cache=True, inline="always")(_bound)
    _ball = njit(cache=True)(_ball)
    _norm = njit(cache=True, inline="always")(_norm)
    _steps = njit(cache=True)(_steps)


_CONST: dict = {}


def _constants(plant):
    """The kernel's ``AB`` and ``par`` for ``plant`` (made once per limits, period, gains)."""
    k = _group(plant)
    c = _CONST.get(k)
    if c is None:
        g, lim = plant.gains, plant.limits
        AB = np.ascontiguousarray(np.hstack([plant.A, plant.B]), float)
        par = np.array([g.kp, g.kd, lim.a_max, lim.v_max, plant.dt, *lim.lo, *lim.hi], float)
        c = _CONST[k] = (AB, par)
    return c


def step_integrators(plants, refs) -> list[PlantState]:
    """``[p.step(r) for p, r in zip(plants, refs)]`` for double integrators that
    :func:`batchable` accepts, in one call of the kernel (without numba: its Python form,
    slow, for the tests)."""
    if len(plants) != len(refs):
        raise ValueError(f"{len(plants)} plants but {len(refs)} setpoints")
    if not plants:
        return []
    p0 = plants[0]
    n, N = p0.n_dims, len(plants)
    X = np.array([p._x for p in plants], float).reshape(N, 2 * n)
    hold = np.zeros(N, np.bool_)
    rows = []
    nan = np.full(3 * n, np.nan)
    for i, ref in enumerate(refs):
        if ref is None:
            hold[i] = True
            rows.append(nan)
        elif not isinstance(ref, tuple) or len(ref) != 3 or ref[0] is None:
            rows.append(nan)  # (as tracking_acceleration: a request the filter refuses)
        else:
            rows.append(np.concatenate([_field(ref[0], n), _field(ref[1], n),
                                        _field(ref[2], n)]))
    R = np.array(rows)
    Xn, acc, flags = np.empty_like(X), np.empty((N, n)), np.empty(N, np.int64)
    AB, par = _constants(p0)
    bad = _steps(X, R, hold, AB, par, Xn, acc, flags)
    if bad >= 0:
        raise ValueError(f"plant state must be finite, got pos {X[bad, :n].tolist()}, vel "
                         f"{X[bad, n:].tolist()}")
    # the states' arrays are copies (as the plant's state property gives), the plants keep
    # their own rows
    pos, vel, a_out = Xn[:, :n].copy(), Xn[:, n:].copy(), acc.copy()
    out = []
    for i, p in enumerate(plants):
        fl = int(flags[i])
        p.filter.count(fl)
        p._x = Xn[i]
        p._k += 1
        p._acc = acc[i]
        p._flags = f = _FLAGS[fl]
        out.append(PlantState(p._k * p.dt, pos[i], vel[i], a_out[i], f, None))
    return out


def _field(x, n: int):
    """A setpoint field as :func:`teleseg.plants.integrator._vec` reads it (None: zeros),
    without a copy when it is a float vector already."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,):
        return x
    return _vec(x, n)


def step_plants(plants, refs) -> list[PlantState]:
    """One control period of every plant: with the compiled kernel, the batchable ones
    together (:func:`step_integrators`, grouped by limits, period and gains); the others,
    and all of them without numba, one by one (their own ``step``)."""
    if not HAVE_KERNEL:
        return [p.step(r) for p, r in zip(plants, refs, strict=True)]
    groups = [_group(p) for p in plants]
    g0 = groups[0] if groups else -1
    if g0 >= 0 and groups.count(g0) == len(groups):  # the usual case: one kind of plant
        return step_integrators(plants, refs)
    out: list = [None] * len(plants)
    by: dict = {}
    for i, g in enumerate(groups):
        if g < 0:
            out[i] = plants[i].step(refs[i])
        else:
            by.setdefault(g, []).append(i)
    for idx in by.values():
        for i, st in zip(idx, step_integrators([plants[i] for i in idx],
                                               [refs[i] for i in idx]), strict=True):
            out[i] = st
    return out


def warm(plant) -> None:
    """Load (or compile) the kernel now, on a copy of ``plant``, not at the control loop's
    first tick (loading numba's cached kernel takes about half a second of CPU)."""
    if HAVE_KERNEL and _group(plant) >= 0:
        import copy

        step_integrators([copy.deepcopy(plant)], [None])
