"""Stationary-point motion segmentation (paper section 5.1, eqs. 5-7).

The pipeline, as pure functions over arrays:

1. **Stationarity** (eq. 5). ``H_t = ||v_t||^2 + ||a_t||^2`` with velocity and acceleration from
   :func:`teleseg.data.features.derivatives` (``np.gradient``). Velocity (cm/s) and acceleration
   (cm/s^2) live on very different scales, so each term is divided by its **median over all samples
   of all training demonstrations** of the letter (:func:`stationarity_scale`)::

       H_t = ||v_t||^2 / median(||v||^2) + ||a_t||^2 / median(||a||^2)

   so that a "typical" sample scores about 1 per term. The median (not the RMS) is used because the
   squared norms are heavy-tailed (a few fast strokes would dominate an RMS). A side effect: the
   normalised ``H`` does not depend on ``dt`` at all (``v`` scales with ``1/dt``, ``a`` with
   ``1/dt^2``, and so do their medians), so 100 Hz and the paper's 60 Hz give the same segmentation.
2. **Events** (:func:`stationary_runs`, :func:`stationary_events`, :func:`merge_close_events`). A
   sample is stationary when ``H_t < threshold`` (default :data:`DEFAULT_THRESHOLD` = 0.3, about a
   tenth of the median ``H``, which is about 3 on 2Dletters). The threshold is global per letter,
   so it assumes strokes of comparable speed: a stop between two strokes several times faster than
   the letter's median may stay above it and be missed. Runs of stationary samples separated by at
   most ``merge_gap`` non-stationary samples are merged (a single noisy sample should not split one
   stop into two), and each run becomes one *event*, represented by the argmin of ``H`` in the run
   (``event_time="argmin"``) or by the run's first sample (``"onset"``: the time the pen arrives).
   The first and the last sample of every demonstration are always events: the pen starts and ends
   at rest. Finally consecutive events between which the pen travels (path length) less than
   ``min_travel`` times the letter's size (RMS spread of all its training positions) are merged: a
   creep of a few millimetres between two stops is one stop.
3. **Clusters** (eq. 6). The start events (sample 0) form cluster 0 and the end events (last
   sample) cluster ``K - 1`` by construction, so the segments always cover the whole drawing and a
   letter that ends where it starts ("O") is not folded onto itself. The interior events of all
   demonstrations are pooled and grouped by scikit-learn ``KMeans`` (seeded, ``n_init`` restarts)
   into ``K - 2`` clusters, on the event position plus the normalised event time
   ``t / (n_samples - 1)`` times ``time_weight`` times the letter's size (``time_weight=0``:
   position only); the time feature keeps apart stops at one place but at different moments.
   ``K`` defaults to the median number of events per demonstration (start and end included,
   halves rounded up). Interior clusters are re-ordered by the mean time of their events so that
   cluster ids follow the drawing order; ``waypoints`` are the mean event positions per cluster.
4. **Boundaries** (:func:`align_boundaries`). Each training demo gets one time index per cluster,
   strictly increasing, chosen by dynamic programming that minimises, summed over clusters,
   ``||x_t - mu_k||^2 / s^2 + H_t / threshold + miss_penalty * [t is not an event of cluster k]``
   (``s^2`` the mean within-cluster variance of the events). So a demo with exactly one event in
   a cluster uses that event; with several events in a cluster it takes the one nearest the
   centroid that keeps the order; with none it falls back to the slowest sample near the centroid
   between its neighbours (and pays ``miss_penalty``). The start and end clusters are pinned to
   the first and the last sample.
5. **Segments**. ``K`` clusters give ``K - 1`` segments between consecutive boundaries.
   ``durations`` are per-segment medians over the demos (steps); ``nominal_boundaries`` are the
   per-cluster median boundaries (what :func:`segment_of` uses), so ``sum(durations)`` may differ
   from ``nominal_boundaries[-1] - nominal_boundaries[0]`` by a few steps.
   ``templates`` are pre-stored example trajectories for replay: per segment the mean of the
   demos' segments, each linearly time-normalised to ``durations[i] + 1`` samples (both boundary
   samples included), or the segment of the medoid demonstration (``template="medoid"``).

On 2Dletters "A" (first 8 demos) the defaults give 5 clusters (start, apex, bottom right, left
end of the cross bar, right end of the cross bar) and 4 segments of about 49, 53, 46 and 51
steps. The paper reports 63, 43, 81 and 12; those match the *onsets* of the stationary runs of
the first demonstration alone (0, 63, 106, [150 missing], 187, 199), i.e. the paper merged the
last two strokes and counted the final rest (187-199) as a segment. See ``tests/test_segments.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from teleseg.data.features import derivatives, time_normalize

DEFAULT_THRESHOLD = 0.3
"""Default stationarity threshold on the median-normalised ``H`` (median ``H`` is about 3).

2Dletters "A" gives the same four segments for any threshold in 0.1 .. 0.4; 0.3 keeps corners
of fast minimum-jerk strokes (>= 25 samples per stroke) below threshold."""

DEFAULT_MERGE_GAP = 3
"""Default largest gap (samples) between two below-threshold runs that are merged into one."""

DEFAULT_MIN_TRAVEL = 0.2
"""Default merge distance of consecutive events, as a fraction of the letter's RMS size."""

MIN_SAMPLES = 3
"""Fewest samples per demonstration that :func:`fit_segments` accepts."""

EVENT_TIMES = ("argmin", "onset")
TEMPLATES = ("mean", "medoid")


@dataclass(frozen=True)
class SegmentModel:
    """Stationary-point segmentation of one letter, learnt from its training demonstrations.

    Attributes
    ----------
    waypoints : array, shape (K, n_dims)
        Cluster centroids (mean event positions, cm) in drawing order: ``waypoints[0]`` is where
        the drawing starts, ``waypoints[-1]`` where it ends.
    boundaries : int array, shape (n_demos, K)
        Time index of each cluster in each training demonstration, strictly increasing per row;
        column 0 is always 0 and column K - 1 always ``n_samples - 1``.
    nominal_boundaries : int array, shape (K,)
        Per-cluster median of ``boundaries`` (rounded), the boundaries of a "nominal" demo.
    durations : int array, shape (K - 1,)
        Per-segment duration in steps: median over demos of ``np.diff(boundaries, axis=1)``
        (rounded to the nearest integer, at least 1).
    templates : tuple of arrays, length K - 1
        ``templates[i]`` has shape (durations[i] + 1, n_dims): an example trajectory of segment
        ``i`` for replay, from waypoint ``i`` to waypoint ``i + 1``.
    dt : float
        Time step in seconds.
    n_samples : int
        Samples per training demonstration.
    scale : array, shape (2,)
        ``(median ||v||^2, median ||a||^2)`` used to normalise ``H``; pass it to
        :func:`stationarity` to score new data on the same scale.
    threshold : float
        Stationarity threshold on the normalised ``H``.
    n_events : int array, shape (n_demos,)
        Number of stationary events found per training demonstration (start and end included).
    """

    waypoints: np.ndarray
    boundaries: np.ndarray
    nominal_boundaries: np.ndarray
    durations: np.ndarray
    templates: tuple[np.ndarray, ...]
    dt: float
    n_samples: int
    scale: np.ndarray
    threshold: float
    n_events: np.ndarray

    @property
    def n_clusters(self) -> int:
        return self.waypoints.shape[0]

    @property
    def n_segments(self) -> int:
        return self.waypoints.shape[0] - 1

    @property
    def n_dims(self) -> int:
        return self.waypoints.shape[1]


def _check_pos(pos, min_samples: int = MIN_SAMPLES) -> np.ndarray:
    try:
        pos = np.asarray(pos, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"pos must be a numeric array: {exc}") from exc
    if pos.ndim != 3:
        raise ValueError(f"pos must have shape (n_demos, n_samples, n_dims), got {pos.shape}")
    n_demos, n_samples, n_dims = pos.shape
    if n_demos < 1 or n_dims < 1:
        raise ValueError(f"pos needs at least one demo and one dimension, got {pos.shape}")
    if n_samples < min_samples:
        raise ValueError(f"need at least {min_samples} samples per demonstration, got {n_samples}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("pos contains NaN or inf")
    return pos


def _check_dt(dt) -> float:
    try:
        dt = float(dt)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"dt must be a positive number, got {dt!r}") from exc
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number, got {dt}")
    return dt


def _squared_norms(pos: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    _, vel, acc = derivatives(pos, dt, order=2, axis=-2)
    return np.sum(vel**2, axis=-1), np.sum(acc**2, axis=-1)


def stationarity_scale(pos, dt: float) -> np.ndarray:
    """Normalisers of eq. (5): median squared speed and median squared acceleration.

    Parameters
    ----------
    pos : array, shape (n_demos, n_samples, n_dims)
        Training positions (cm).
    dt : float
        Time step (s).

    Returns
    -------
    scale : array, shape (2,)
        ``(median ||v||^2, median ||a||^2)`` over all samples of all demos (cm^2/s^2, cm^2/s^4).
        A zero median (e.g. a motionless recording) is replaced by the mean, then by 1.
    """
    pos, dt = _check_pos(pos), _check_dt(dt)
    v2, a2 = _squared_norms(pos, dt)
    out = []
    for x in (v2, a2):
        m = float(np.median(x))
        if not m > 0:
            m = float(np.mean(x))
        out.append(m if m > 0 else 1.0)
    return np.asarray(out)


def stationarity(pos, dt: float, scale=None) -> np.ndarray:
    """Normalised stationarity score ``H`` of eq. (5) (small = pen at rest).

    Parameters
    ----------
    pos : array, shape (n_demos, n_samples, n_dims)
    dt : float
    scale : array, shape (2,), optional
        Normalisers from :func:`stationarity_scale` (default: computed from ``pos`` itself).

    Returns
    -------
    H : array, shape (n_demos, n_samples)
        ``||v_t||^2 / scale[0] + ||a_t||^2 / scale[1]``; dimensionless.
    """
    pos, dt = _check_pos(pos), _check_dt(dt)
    if scale is None:
        scale = stationarity_scale(pos, dt)
    scale = np.asarray(scale, dtype=float)
    if scale.shape != (2,) or not np.all(np.isfinite(scale) & (scale > 0)):
        raise ValueError(f"scale must be two positive numbers, got {scale}")
    v2, a2 = _squared_norms(pos, dt)
    return v2 / scale[0] + a2 / scale[1]


def _check_H(H) -> np.ndarray:
    H = np.asarray(H, dtype=float)
    if H.ndim == 1:
        H = H[None]
    if H.ndim != 2 or H.shape[1] < 2:
        raise ValueError(f"H must have shape (n_demos, n_samples >= 2), got {H.shape}")
    if not np.all(np.isfinite(H)):
        raise ValueError("H contains NaN or inf")
    return H


def stationary_runs(H, threshold: float = DEFAULT_THRESHOLD,
                    merge_gap: int = DEFAULT_MERGE_GAP) -> list[np.ndarray]:
    """Runs of stationary samples ``H < threshold``, with short gaps closed.

    Parameters
    ----------
    H : array, shape (n_demos, n_samples) or (n_samples,)
        Normalised stationarity score (:func:`stationarity`).
    threshold : float
        A sample is stationary when ``H < threshold``.
    merge_gap : int
        Runs separated by at most this many non-stationary samples are merged into one.

    Returns
    -------
    runs : list of int arrays of shape (n_runs, 2), one per demo
        Inclusive ``(first, last)`` sample of each run, in time order.
    """
    H = _check_H(H)
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive number, got {threshold}")
    if int(merge_gap) != merge_gap or merge_gap < 0:
        raise ValueError(f"merge_gap must be a non-negative integer, got {merge_gap}")
    return [np.asarray(_runs((h < threshold) | _deep_dips(h), int(merge_gap)),
                       dtype=int).reshape(-1, 2) for h in H]


DIP_RATIO = 0.05
"""A local minimum of ``H`` counts as stationary, even above the threshold, when it is below
``DIP_RATIO`` times the lower of the highest ``H`` within ``DIP_WINDOW`` samples on either side
(and below ``DIP_CAP``): the pen all but stopped between two strokes. This catches the stop at a
corner between strokes of different speeds, which one global threshold on the median-normalised
``H`` can miss."""
DIP_WINDOW = 10
DIP_CAP = 1.5


def _deep_dips(h: np.ndarray) -> np.ndarray:
    n = len(h)
    out = np.zeros(n, dtype=bool)
    if n < 3:
        return out
    interior = np.arange(1, n - 1)
    local_min = (h[interior] <= h[interior - 1]) & (h[interior] <= h[interior + 1])
    for t in interior[local_min]:
        left = h[max(t - DIP_WINDOW, 0):t].max()
        right = h[t + 1:t + 1 + DIP_WINDOW].max()
        if h[t] < DIP_CAP and h[t] < DIP_RATIO * min(left, right):
            out[t] = True
    return out


def stationary_events(H, threshold: float = DEFAULT_THRESHOLD,
                      merge_gap: int = DEFAULT_MERGE_GAP,
                      event_time: str = "argmin") -> list[np.ndarray]:
    """Stationary events: one time index per run of :func:`stationary_runs`.

    Parameters
    ----------
    H : array, shape (n_demos, n_samples) or (n_samples,)
        Normalised stationarity score (:func:`stationarity`).
    threshold, merge_gap
        See :func:`stationary_runs`.
    event_time : {"argmin", "onset"}
        Represent a run by the argmin of ``H`` in it, or by its first sample. The event at the
        start of a demo is always sample 0 and the one at the end always the last sample, whether
        or not ``H`` is small there (the pen starts and ends at rest).

    Returns
    -------
    events : list of int arrays, one per demo
        Strictly increasing time indices; always contains ``0`` and ``n_samples - 1``.
    """
    if event_time not in EVENT_TIMES:
        raise ValueError(f"event_time must be one of {EVENT_TIMES}, got {event_time!r}")
    H = _check_H(H)
    n = H.shape[1]
    out = []
    for h, runs in zip(H, stationary_runs(H, threshold, merge_gap), strict=True):
        times = []
        for i, j in runs:  # run covers samples i..j inclusive
            if i == 0:
                t = 0
            elif j == n - 1:
                t = n - 1
            elif event_time == "onset":
                t = int(i)
            else:
                t = int(i) + int(np.argmin(h[i:j + 1]))
            times.append(t)
        times = sorted(set(times) | {0, n - 1})
        out.append(np.asarray(times, dtype=int))
    return out


def _runs(mask: np.ndarray, merge_gap: int) -> list[tuple[int, int]]:
    """Inclusive (start, end) of the True runs of ``mask`` after closing gaps <= merge_gap."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > merge_gap + 1)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def merge_close_events(pos, H, events, min_travel: float) -> list[np.ndarray]:
    """Merge consecutive events between which the pen travels less than ``min_travel``.

    A stop followed by a creep of a few millimetres and another stop is one stop, not two, and a
    segment that does not move the pen is no segment. Travel is the **path length** between the
    events (not their distance), so a closed loop that returns to its start is not merged away.
    Events are scanned in time order and compared with the last kept event; of two merged events
    the start (index 0) or end (last index) is kept if involved, otherwise the one with lower ``H``.

    Parameters
    ----------
    pos : array, shape (n_demos, n_samples, n_dims)
    H : array, shape (n_demos, n_samples)
    events : list of int arrays, one per demo (from :func:`stationary_events`)
    min_travel : float
        Path length (cm) below which two consecutive events are merged; 0 disables merging.

    Returns
    -------
    events : list of int arrays, one per demo, still containing 0 and ``n_samples - 1``
    """
    pos = np.asarray(pos, dtype=float)
    H = np.asarray(H, dtype=float)
    n = pos.shape[1]
    step = np.linalg.norm(np.diff(pos, axis=1), axis=-1)
    arc = np.concatenate([np.zeros((pos.shape[0], 1)), np.cumsum(step, axis=1)], axis=1)
    out = []
    for i, ev in enumerate(events):
        kept: list[int] = []
        for t in (int(x) for x in ev):
            if kept and arc[i, t] - arc[i, kept[-1]] < min_travel:
                prev = kept[-1]
                if prev == 0:  # the start is never replaced, nor merged with the end
                    if t == n - 1:
                        kept.append(t)
                elif t == n - 1 or H[i, t] < H[i, prev]:
                    kept[-1] = t
            else:
                kept.append(t)
        out.append(np.asarray(kept, dtype=int))
    return out


def _cluster_events(points: np.ndarray, k: int, seed: int, n_init: int) -> np.ndarray:
    from sklearn.cluster import KMeans

    km = KMeans(n_clusters=k, n_init=n_init, random_state=seed)
    return km.fit_predict(points)


def align_boundaries(pos_demo, H_demo, events, labels, waypoints, spread2: float,
                     threshold: float, miss_penalty: float = 4.0,
                     pin_ends: bool = True) -> np.ndarray:
    """One strictly increasing time index per cluster for one demonstration.

    Dynamic programming over ``b_0 < b_1 < ... < b_{K-1}`` minimising
    ``sum_k ||x_{b_k} - mu_k||^2 / spread2 + H_{b_k} / threshold
    + miss_penalty * [b_k is not an event of this demo labelled k]``.

    Parameters
    ----------
    pos_demo : array, shape (n_samples, n_dims)
    H_demo : array, shape (n_samples,)
    events : int array, shape (n_events,)
        Event times of this demo.
    labels : int array, shape (n_events,)
        Cluster id (drawing order) of each event.
    waypoints : array, shape (K, n_dims)
    spread2 : float
        Positive squared length scale of the distance term.
    threshold : float
        Stationarity threshold (scales the ``H`` term).
    miss_penalty : float
        Cost of using a sample that is not one of the cluster's events.
    pin_ends : bool
        Force ``b_0 = 0`` and ``b_{K-1} = n_samples - 1`` (start and end clusters).

    Returns
    -------
    b : int array, shape (K,)
    """
    n = pos_demo.shape[0]
    K = waypoints.shape[0]
    if n < K:
        raise ValueError(f"cannot place {K} boundaries in {n} samples")
    d2 = np.sum((pos_demo[None, :, :] - waypoints[:, None, :]) ** 2, axis=-1) / spread2
    cost = d2 + H_demo[None, :] / threshold + miss_penalty
    cost[np.asarray(labels, dtype=int), np.asarray(events, dtype=int)] -= miss_penalty
    if pin_ends:
        cost[0, 1:] = np.inf
        cost[-1, :-1] = np.inf
    D = np.full((K, n), np.inf)
    back = np.zeros((K, n), dtype=int)
    D[0] = cost[0]
    for k in range(1, K):
        prev = D[k - 1]
        # best predecessor s < t: running argmin of prev[0..t-1]
        run_arg = np.zeros(n, dtype=int)
        best = 0
        for t in range(1, n):
            if prev[t - 1] < prev[best]:
                best = t - 1
            run_arg[t] = best
        D[k, 1:] = cost[k, 1:] + prev[run_arg[1:]]
        back[k] = run_arg
    b = np.zeros(K, dtype=int)
    b[-1] = int(np.argmin(D[-1]))
    for k in range(K - 1, 0, -1):
        b[k - 1] = back[k, b[k]]
    return b


def fit_segments(pos, dt: float, n_clusters: int | None = None,
                 threshold: float = DEFAULT_THRESHOLD, seed: int = 0, *,
                 merge_gap: int = DEFAULT_MERGE_GAP, event_time: str = "argmin",
                 min_travel: float = DEFAULT_MIN_TRAVEL, time_weight: float = 1.0,
                 n_init: int = 10, miss_penalty: float = 4.0,
                 template: str = "mean") -> SegmentModel:
    """Learn the stationary-point segmentation of one letter (section 5.1).

    Parameters
    ----------
    pos : array, shape (n_demos, n_samples, n_dims)
        Training demonstrations (cm), all of the same length.
    dt : float
        Time step (s). The segmentation itself does not depend on it (see module docstring).
    n_clusters : int, optional
        Number K of clusters (K - 1 segments), >= 2. Default: the median number of stationary
        events per demonstration (rounded, at least 2).
    threshold : float
        Stationarity threshold on the median-normalised ``H`` (:func:`stationary_events`).
    seed : int
        ``random_state`` of KMeans.
    merge_gap, event_time
        See :func:`stationary_events`.
    min_travel : float
        Consecutive events of a demo between which the pen travels less than ``min_travel``
        times the letter's size (RMS spread of all training positions, cm) are merged
        (:func:`merge_close_events`).
    time_weight : float
        Weight of the normalised-time feature in K-means (0: position only).
    n_init : int
        KMeans restarts.
    miss_penalty : float
        See :func:`align_boundaries`.
    template : {"mean", "medoid"}
        How ``templates`` are built (module docstring, step 5).

    Returns
    -------
    SegmentModel

    Raises
    ------
    ValueError
        Bad shape, fewer than :data:`MIN_SAMPLES` samples, NaN/inf, bad parameters, or fewer
        pooled events than clusters.
    """
    pos, dt = _check_pos(pos), _check_dt(dt)
    n_demos, n_samples, n_dims = pos.shape
    if not (np.isfinite(time_weight) and time_weight >= 0):
        raise ValueError(f"time_weight must be >= 0, got {time_weight}")
    if template not in TEMPLATES:
        raise ValueError(f"template must be one of {TEMPLATES}, got {template!r}")
    if int(n_init) != n_init or n_init < 1:
        raise ValueError(f"n_init must be a positive integer, got {n_init}")

    scale = stationarity_scale(pos, dt)
    H = stationarity(pos, dt, scale)
    events = stationary_events(H, threshold, merge_gap, event_time)
    size = float(np.sqrt(np.mean(np.var(pos.reshape(-1, n_dims), axis=0))))
    size = size if size > 0 else 1.0
    if not (np.isfinite(min_travel) and min_travel >= 0):
        raise ValueError(f"min_travel must be >= 0, got {min_travel}")
    events = merge_close_events(pos, H, events, min_travel * size)
    n_events = np.array([len(e) for e in events], dtype=int)

    if n_clusters is None:
        n_clusters = max(2, int(np.floor(np.median(n_events) + 0.5)))
    if int(n_clusters) != n_clusters or n_clusters < 2:
        raise ValueError(f"n_clusters must be an integer >= 2, got {n_clusters}")
    K = int(n_clusters)
    if K > n_samples:
        raise ValueError(f"n_clusters={K} exceeds the {n_samples} samples per demonstration")

    demo_of = np.concatenate([np.full(len(e), i) for i, e in enumerate(events)])
    t_ev = np.concatenate(events)
    x_ev = pos[demo_of, t_ev]
    labels = np.full(len(t_ev), -1, dtype=int)
    labels[t_ev == 0] = 0
    labels[t_ev == n_samples - 1] = K - 1
    interior = labels < 0
    if K > 2:
        if np.count_nonzero(interior) < K - 2:
            raise ValueError(f"only {np.count_nonzero(interior)} interior stationary events in "
                             f"total for {K - 2} interior clusters; lower n_clusters or raise "
                             "the threshold")
        # time feature scaled by the RMS spread of all training positions (the letter's size)
        tau = t_ev[interior] / (n_samples - 1)
        feats = np.column_stack([x_ev[interior], time_weight * size * tau])
        raw = _cluster_events(feats, K - 2, seed, int(n_init))
        # drawing order: interior clusters sorted by the mean time of their events
        mean_t = np.array([tau[raw == c].mean() if np.any(raw == c) else np.inf
                           for c in range(K - 2)])
        order = np.argsort(mean_t, kind="stable")
        relabel = np.empty(K - 2, dtype=int)
        relabel[order] = np.arange(1, K - 1)
        labels[interior] = relabel[raw]
    # K = 2: interior events keep -1, they belong to no cluster
    waypoints = np.array([x_ev[labels == k].mean(axis=0) if np.any(labels == k)
                          else np.full(n_dims, np.nan) for k in range(K)])
    if np.any(np.isnan(waypoints)):
        raise ValueError("a cluster has no stationary events; lower n_clusters")
    used = labels >= 0
    t_ev, x_ev, labels, demo_of = t_ev[used], x_ev[used], labels[used], demo_of[used]

    resid = x_ev - waypoints[labels]
    spread2 = float(np.mean(np.sum(resid**2, axis=1)))
    spread2 = max(spread2, 1e-4 * size**2)

    boundaries = np.empty((n_demos, K), dtype=int)
    for i in range(n_demos):
        sel = demo_of == i
        boundaries[i] = align_boundaries(pos[i], H[i], t_ev[sel], labels[sel], waypoints,
                                         spread2, threshold, miss_penalty)

    durs = np.diff(boundaries, axis=1)
    durations = np.maximum(1, np.floor(np.median(durs, axis=0) + 0.5)).astype(int)
    nominal = np.floor(np.median(boundaries, axis=0) + 0.5).astype(int)
    nominal = np.maximum.accumulate(nominal)
    templates = _templates(pos, boundaries, durations, template)

    for arr in (waypoints, boundaries, nominal, durations, scale, n_events, *templates):
        arr.flags.writeable = False  # the model is frozen: so are its arrays
    return SegmentModel(waypoints=waypoints, boundaries=boundaries, nominal_boundaries=nominal,
                        durations=durations, templates=templates, dt=dt, n_samples=n_samples,
                        scale=scale, threshold=float(threshold), n_events=n_events)


def _templates(pos, boundaries, durations, kind: str) -> tuple[np.ndarray, ...]:
    n_demos = pos.shape[0]
    K = boundaries.shape[1]
    per_seg = []
    for k in range(K - 1):
        m = int(durations[k]) + 1
        per_seg.append(np.stack([
            time_normalize(pos[i, boundaries[i, k]:boundaries[i, k + 1] + 1], m)
            for i in range(n_demos)]))
    if kind == "mean":
        return tuple(s.mean(axis=0) for s in per_seg)
    # medoid: the demo whose boundaries are closest (L1) to the median boundaries
    med = np.median(boundaries, axis=0)
    i = int(np.argmin(np.abs(boundaries - med).sum(axis=1)))
    return tuple(s[i] for s in per_seg)


def assign_waypoint(model: SegmentModel, x) -> int:
    """Eq. (7): id (drawing order) of the cluster centroid nearest to position ``x``.

    Parameters
    ----------
    model : SegmentModel
    x : array, shape (n_dims,)
        A position (cm), e.g. a stationary point of the operator's trajectory.

    Returns
    -------
    int in ``0 .. K - 1``
    """
    x = np.asarray(x, dtype=float)
    if x.shape != (model.n_dims,):
        raise ValueError(f"x must have shape ({model.n_dims},), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x contains NaN or inf")
    return int(np.argmin(np.sum((model.waypoints - x) ** 2, axis=1)))


def segment_of(model: SegmentModel, t_index: int) -> int:
    """Segment (``0 .. K - 2``) that time index ``t_index`` of a nominal demo falls in.

    Segment ``i`` spans ``[nominal_boundaries[i], nominal_boundaries[i + 1])``; samples before the
    first boundary belong to segment 0 and those from the last boundary on to segment ``K - 2``.

    Raises
    ------
    ValueError
        ``t_index`` is not an integer in ``0 .. n_samples - 1``.
    """
    if isinstance(t_index, bool) or int(t_index) != t_index:
        raise ValueError(f"t_index must be an integer, got {t_index!r}")
    t = int(t_index)
    if not 0 <= t < model.n_samples:
        raise ValueError(f"t_index must be in 0..{model.n_samples - 1}, got {t}")
    j = int(np.searchsorted(model.nominal_boundaries, t, side="right")) - 1
    return int(np.clip(j, 0, model.n_segments - 1))
