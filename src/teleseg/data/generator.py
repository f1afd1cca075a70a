"""Embedded generator of handwriting-like single-stroke capital letters (no download needed).

This is a data set of its own, not a copy or an imitation of 2Dletters: it has the same *form*
(per letter, demonstrations of ``n_samples`` pen positions in cm, one continuous stroke that
starts and ends at rest, letters roughly inside [-10, 10] cm) so that the whole pipeline and the
fast tests run on a fresh machine. Every demonstration is made in five steps.

1. **Template.** Each letter ``A``..``Z`` is a hand-made list of pieces, drawn in one stroke
   inside a box of about [-8, 8] cm x [-9, 9] cm (y up): straight lines (``L``), elliptical arcs
   (``E``: centre, radii, start and end angle) and cubic Bezier curves (``C``: two control points
   and an end point). Consecutive pieces either join smoothly (same tangent direction) or meet at
   a **corner**, where the tangent turns by more than :data:`CORNER_DEG` degrees; the pen stops
   at corners. ``A`` for instance is up-stroke, down-stroke, back up the right leg to the
   crossbar and across it (corners at the apex, the bottom right and the crossbar); ``O`` is one
   smooth loop with no corner. :func:`template` returns the dense noise-free path.
2. **Shape jitter.** Control nodes are placed along the stroke at its start, its end, every
   corner, and in between at most :data:`JITTER_SPACING_CM` cm apart; each node gets an
   independent Gaussian offset (standard deviation :data:`JITTER_CM` cm per axis, clipped at
   2.5 sd), and the offsets are spread over the stroke by a cubic spline in arc length. The
   displacement is smooth, so smooth passages stay smooth and corners stay corners.
3. **Affine transform** about the origin: anisotropic scale ``1 + U(-SCALE, SCALE)`` per axis,
   shear (slant) ``x += U(-SHEAR, SHEAR) * y``, rotation ``U(-ROTATION_DEG, ROTATION_DEG)``
   degrees, then translation ``U(-SHIFT_CM, SHIFT_CM)`` cm per axis.
4. **Timing.** Between consecutive corners (and the start and end) the arc length ``L`` of the
   deformed path is covered with the minimum-jerk time law ``s(t) = L (10 u^3 - 15 u^4 + 6 u^5)``,
   ``u = t / T``, so speed and acceleration are zero at every corner and at the start and end,
   and the speed is bell-shaped in between. Piece durations are
   ``T = speed * TIME_SCALE_S * (L / 1 cm) ** DURATION_EXPONENT * exp(N(0, DURATION_SPREAD^2))``
   with one overall factor ``speed = exp(N(0, SPEED_SPREAD^2))`` per demonstration; the pen
   rests at each corner for ``U(0, DWELL_MAX_S)`` s.
5. **Resampling** to exactly ``n_samples`` samples uniformly in time over the demonstration's
   total duration (as the 2Dletters demos were), reported with the caller's time step ``dt``.
   Because of this, the overall speed factor only changes the share of time spent resting at
   corners; the relative piece durations change where along the stroke each sample falls.

Randomness is a :class:`numpy.random.Generator` seeded per letter with
``SeedSequence([seed, ord(letter)])``: one seed gives the same data on every machine, and two
letters drawn with the same seed get unrelated noise. Demonstration ``i`` of letter ``X`` has
source ``"generator:X:seed<seed>#<i>"``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import cache
from numbers import Integral

import numpy as np

from .dataset import DataError, Dataset, Demos
from .letters2d import LETTERS

__all__ = ["LETTERS", "template", "generate_letter", "generate_dataset"]

# --- parameters (documented in the module docstring) ------------------------------------------
CORNER_DEG = 30.0
"""A joint between two pieces whose tangent turns by more than this is a corner (pen stops)."""
JITTER_CM = 0.4
"""Standard deviation (cm, per axis) of the offset of each shape-jitter control node."""
JITTER_SPACING_CM = 7.0
"""Largest arc-length gap (cm) between consecutive shape-jitter control nodes."""
ROTATION_DEG = 8.0
SCALE = 0.10
SHEAR = 0.10
SHIFT_CM = 1.0
TIME_SCALE_S = 0.12
"""Duration (s) of a 1 cm piece at nominal speed."""
DURATION_EXPONENT = 0.6
"""Piece duration grows like (arc length) ** DURATION_EXPONENT (sub-linear, as in handwriting)."""
DURATION_SPREAD = 0.15
"""Standard deviation of the log of each piece's duration ratio."""
SPEED_SPREAD = 0.15
"""Standard deviation of the log of the overall speed factor of one demonstration."""
DWELL_MAX_S = 0.03
"""Longest rest (s) of the pen at a corner."""

_STEP_CM = 0.02  # spacing of the dense template path

# --- templates ---------------------------------------------------------------------------------
# One stroke per letter, y up. Ops: ("M", p) start point; ("L", p) line to p;
# ("E", centre, radii, a0, a1) elliptical arc from angle a0 to a1 (degrees, a1 > a0 runs
# counter-clockwise) which must start at the current point (or starts the stroke);
# ("C", c1, c2, p) cubic Bezier from the current point through control points c1, c2 to p.
_TEMPLATES: dict[str, list[tuple]] = {
    "A": [("M", (-5.5, -8)), ("L", (0, 8)), ("L", (5.5, -8)), ("L", (3.44, -2)),
          ("L", (-3.44, -2))],
    "B": [("M", (-5, 8)), ("L", (-5, -8)), ("L", (0, -8)), ("E", (0, -4), (4.5, 4), -90, 90),
          ("L", (-3, 0)), ("L", (-0.5, 0)), ("E", (-0.5, 4), (4, 4), -90, 90), ("L", (-5, 8))],
    "C": [("E", (0, 0), (6, 8.5), 45, 315)],
    "D": [("M", (-5, 8)), ("L", (-5, -8)), ("L", (-1, -8)), ("E", (-1, 0), (6, 8), -90, 90),
          ("L", (-5, 8))],
    "E": [("M", (5, 8)), ("L", (-5, 8)), ("L", (-5, 0)), ("L", (3, 0)), ("L", (-5, 0)),
          ("L", (-5, -8)), ("L", (5, -8))],
    "F": [("M", (5, 8)), ("L", (-5, 8)), ("L", (-5, -8)), ("L", (-5, 0)), ("L", (3, 0))],
    "G": [("E", (0, 0), (6, 8.5), 45, 355), ("L", (1, -0.74))],
    "H": [("M", (-5, 8)), ("L", (-5, -8)), ("L", (-5, 0)), ("L", (5, 0)), ("L", (5, 8)),
          ("L", (5, -8))],
    "I": [("M", (0, 8)), ("L", (0, -8))],
    "J": [("M", (4, 8)), ("L", (4, -4)), ("E", (0, -4), (4, 4), 0, -170)],
    "K": [("M", (-5, 8)), ("L", (-5, -8)), ("L", (-5, 0)), ("L", (5, 8)), ("L", (-4, 0.5)),
          ("L", (5, -8))],
    "L": [("M", (-5, 8)), ("L", (-5, -8)), ("L", (5, -8))],
    "M": [("M", (-6, -8)), ("L", (-6, 8)), ("L", (0, -2)), ("L", (6, 8)), ("L", (6, -8))],
    "N": [("M", (-5, -8)), ("L", (-5, 8)), ("L", (5, -8)), ("L", (5, 8))],
    "O": [("E", (0, 0), (6, 8.5), 90, 450)],
    "P": [("M", (-5, -8)), ("L", (-5, 8)), ("L", (0, 8)), ("E", (0, 4), (5, 4), 90, -90),
          ("L", (-5, 0))],
    "Q": [("E", (0, 1), (6, 8), -60, 300), ("L", (0.5, -3)),
          ("C", (2.5, -5.5), (4, -8.5), (6.5, -8.5))],
    "R": [("M", (-5, -8)), ("L", (-5, 8)), ("L", (0, 8)), ("E", (0, 4), (5, 4), 90, -90),
          ("L", (-5, 0)), ("L", (5, -8))],
    "S": [("E", (0, 4), (5, 4), 30, 270), ("E", (0, -4), (5, 4), 90, -150)],
    "T": [("M", (-6, 8)), ("L", (6, 8)), ("L", (0, 8)), ("L", (0, -8))],
    "U": [("M", (-5, 8)), ("L", (-5, -3)), ("E", (0, -3), (5, 5), 180, 360), ("L", (5, 8))],
    "V": [("M", (-6, 8)), ("L", (0, -8)), ("L", (6, 8))],
    "W": [("M", (-7, 8)), ("L", (-3.5, -8)), ("L", (0, 4)), ("L", (3.5, -8)), ("L", (7, 8))],
    "X": [("M", (-5, 8)), ("L", (5, -8)), ("L", (5, 8)), ("L", (-5, -8))],
    "Y": [("M", (-6.5, 8)), ("L", (0, 1)), ("L", (6.5, 8)), ("L", (0, 1)), ("L", (0, -8))],
    "Z": [("M", (-5, 8)), ("L", (5, 8)), ("L", (-5, -8)), ("L", (5, -8))],
}


def _n_points(length: float) -> int:
    return max(8, int(math.ceil(length / _STEP_CM)) + 1)


def _ellipse(centre, radii, a0: float, a1: float) -> np.ndarray:
    (cx, cy), (rx, ry) = centre, radii
    approx = abs(math.radians(a1 - a0)) * max(rx, ry)
    a = np.radians(np.linspace(a0, a1, _n_points(approx)))
    return np.column_stack([cx + rx * np.cos(a), cy + ry * np.sin(a)])


def _bezier(p0, c1, c2, p3) -> np.ndarray:
    pts = np.array([p0, c1, c2, p3], dtype=float)
    approx = float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    t = np.linspace(0.0, 1.0, _n_points(approx))[:, None]
    return ((1 - t) ** 3 * pts[0] + 3 * (1 - t) ** 2 * t * pts[1] + 3 * (1 - t) * t ** 2 * pts[2]
            + t ** 3 * pts[3])


def _line(p0, p1) -> np.ndarray:
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    t = np.linspace(0.0, 1.0, _n_points(float(np.linalg.norm(p1 - p0))))[:, None]
    return p0 + t * (p1 - p0)


def _pieces(letter: str) -> list[np.ndarray]:
    """The dense points of each piece of ``letter``'s template, in drawing order."""
    ops = _TEMPLATES[letter]
    pieces: list[np.ndarray] = []
    cur = None
    for op in ops:
        kind = op[0]
        if kind == "M":
            if cur is not None:
                raise AssertionError(f"template {letter}: 'M' after the start (one stroke only)")
            cur = np.asarray(op[1], dtype=float)
            continue
        if kind == "L":
            piece = _line(cur, op[1])
        elif kind == "C":
            piece = _bezier(cur, op[1], op[2], op[3])
        elif kind == "E":
            piece = _ellipse(*op[1:])
            if cur is not None and np.linalg.norm(piece[0] - cur) > 0.05:
                raise AssertionError(f"template {letter}: arc starts at {piece[0]}, "
                                     f"not at the current point {cur}")
            if cur is not None:
                piece[0] = cur
        else:
            raise AssertionError(f"template {letter}: unknown op {kind!r}")
        pieces.append(piece)
        cur = piece[-1]
    return pieces


def _turn_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Turning angle (degrees) from the end of piece ``a`` to the start of piece ``b``."""
    u, v = a[-1] - a[-2], b[1] - b[0]
    cos = float(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)))
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


@cache
def _build(letter: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """Dense template path and the indices of its stop points (start, corners, end)."""
    pieces = _pieces(letter)
    path = [pieces[0]]
    stops = [0]
    n = len(pieces[0])
    for prev, piece in zip(pieces[:-1], pieces[1:], strict=True):
        if _turn_deg(prev, piece) > CORNER_DEG:
            stops.append(n - 1)
        path.append(piece[1:])
        n += len(piece) - 1
    stops.append(n - 1)
    out = np.concatenate(path)
    out.setflags(write=False)
    return out, tuple(stops)


def _joint_turns(letter: str) -> list[float]:
    """Turning angles (degrees) at every joint between pieces (for checking templates)."""
    pieces = _pieces(_check_letter(letter))
    return [_turn_deg(a, b) for a, b in zip(pieces[:-1], pieces[1:], strict=True)]


def _arclength(path: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


# --- argument checks ---------------------------------------------------------------------------
def _check_letter(letter) -> str:
    if not isinstance(letter, str) or letter not in _TEMPLATES:
        raise DataError(f"unknown letter {letter!r}: the generator draws the capital letters "
                        f"{''.join(LETTERS)}")
    return letter


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise DataError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise DataError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _check_dt(dt) -> float:
    try:
        dt_f = float(dt)
    except (TypeError, ValueError):
        raise DataError(f"dt must be a positive number of seconds, got {dt!r}") from None
    if not (math.isfinite(dt_f) and dt_f > 0):
        raise DataError(f"dt must be a positive number of seconds, got {dt!r}")
    return dt_f


# --- public API --------------------------------------------------------------------------------
def template(letter: str) -> np.ndarray:
    """The dense noise-free stroke of ``letter``: shape (m, 2), cm, points about 0.02 cm apart."""
    path, _ = _build(_check_letter(letter))
    return path.copy()


def _min_jerk(u: np.ndarray) -> np.ndarray:
    return u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)


def shape_field(base: np.ndarray, stops, rng, sd: float) -> np.ndarray:
    """A smooth displacement of the path ``base``: offsets of sd ``sd`` (clipped at 2.5 sd) at
    control nodes (start, corners, end, fill-ins every JITTER_SPACING_CM), joined by a natural
    cubic spline over arc length."""
    from scipy.interpolate import CubicSpline

    s0 = _arclength(base)
    total = s0[-1]
    node_s = [0.0]
    for s_next in s0[list(stops[1:])]:
        gap = s_next - node_s[-1]
        k = max(1, int(math.ceil(gap / JITTER_SPACING_CM)))
        node_s.extend(node_s[-1] + gap * np.arange(1, k + 1) / k)
    node_s = np.asarray(node_s)
    off = np.clip(rng.normal(0.0, sd, size=(len(node_s), 2)), -2.5 * sd, 2.5 * sd)
    if len(node_s) >= 3:
        return CubicSpline(node_s / total, off, bc_type="natural")(s0 / total)
    return off[0] + (s0 / total)[:, None] * (off[-1] - off[0])


def _one_demo(letter: str, rng: np.random.Generator, n_samples: int) -> np.ndarray:
    base, stops = _build(letter)

    # 2. shape jitter: offsets at control nodes (start, corners, end, fill-ins), cubic spline
    path = base + shape_field(base, stops, rng, JITTER_CM)

    # 3. affine transform
    sx, sy = 1.0 + rng.uniform(-SCALE, SCALE, size=2)
    shear = rng.uniform(-SHEAR, SHEAR)
    ang = math.radians(rng.uniform(-ROTATION_DEG, ROTATION_DEG))
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    lin = rot @ np.array([[1.0, shear], [0.0, 1.0]]) @ np.diag([sx, sy])
    path = path @ lin.T + rng.uniform(-SHIFT_CM, SHIFT_CM, size=2)

    # 4. timing: minimum-jerk between stops, durations ~ length ** p, rests at corners
    s = _arclength(path)
    s_stop = s[list(stops)]
    lengths = np.diff(s_stop)
    speed = math.exp(rng.normal(0.0, SPEED_SPREAD))
    durations = (speed * TIME_SCALE_S * lengths ** DURATION_EXPONENT
                 * np.exp(rng.normal(0.0, DURATION_SPREAD, size=len(lengths))))
    dwell = np.concatenate([rng.uniform(0.0, DWELL_MAX_S, size=len(lengths) - 1), [0.0]])
    t_start = np.concatenate([[0.0], np.cumsum(durations + dwell)[:-1]])
    t_total = t_start[-1] + durations[-1]

    # 5. resample uniformly in time
    t = np.linspace(0.0, t_total, n_samples)
    i = np.clip(np.searchsorted(t_start, t, side="right") - 1, 0, len(lengths) - 1)
    u = np.clip((t - t_start[i]) / durations[i], 0.0, 1.0)
    s_t = s_stop[i] + lengths[i] * _min_jerk(u)
    return np.column_stack([np.interp(s_t, s, path[:, 0]), np.interp(s_t, s, path[:, 1])])


def generate_letter(letter: str, n_demos: int = 10, n_samples: int = 200, dt: float = 0.01,
                    seed: int = 0) -> Demos:
    """``n_demos`` generated demonstrations of ``letter``, each ``n_samples`` positions in cm.

    Deterministic for a given ``seed`` (a non-negative integer); see the module docstring for
    how the data is made. Raises :class:`DataError` on bad arguments.
    """
    letter = _check_letter(letter)
    n_demos = _check_int("n_demos", n_demos, 1)
    n_samples = _check_int("n_samples", n_samples, 2)
    dt = _check_dt(dt)
    seed = _check_int("seed", seed, 0)
    rng = np.random.default_rng(np.random.SeedSequence([seed, ord(letter)]))
    pos = np.stack([_one_demo(letter, rng, n_samples) for _ in range(n_demos)])
    sources = tuple(f"generator:{letter}:seed{seed}#{i}" for i in range(n_demos))
    return Demos(letter, pos, dt, sources)


def generate_dataset(letters: Iterable[str] = LETTERS, n_demos: int = 10, n_samples: int = 200,
                     dt: float = 0.01, seed: int = 0) -> Dataset:
    """:func:`generate_letter` for each of ``letters``, as a :class:`Dataset` named "generated"."""
    if isinstance(letters, str):
        letters = tuple(letters)
    try:
        letters = list(dict.fromkeys(letters))
    except TypeError:
        raise DataError(f"letters must be an iterable of capital letters, "
                        f"got {letters!r}") from None
    if not letters:
        raise DataError("letters is empty: ask for at least one letter")
    for L in letters:
        _check_letter(L)
    return Dataset("generated", {L: generate_letter(L, n_demos, n_samples, dt, seed)
                                 for L in letters})
