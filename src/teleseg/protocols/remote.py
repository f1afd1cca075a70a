"""The Remote's side of each protocol: operator samples in, messages out.

A Remote is a block with one input (``on_sample(t_op, position, velocity)``) and one output
(the list of :class:`~teleseg.protocols.messages.Message` it returns); it knows neither the
clock nor the transport, so the same object runs in the simulator and live. ``on_sample`` is
``sample_first`` (what goes out whatever the recognizer says: the streamed sample) and then
``sample_rest`` (the recognizer's update and what it decides); the live Remote sends the
first part before it runs the second.

=========== ==========================================================================
protocol    what the Remote sends
=========== ==========================================================================
direct      every sample
I           every sample, and at each recognized way-point of the top letter's
            stationary-point model the next segment (Protocol I, catch-up and wait)
II          samples until the commit rule fires, then the letter (recognize and finish);
            a revision if the recognition changes after the commit
III         samples, segments of the top letter as soon as every still-likely letter
            agrees on them (shared beginnings are executed before letters are told
            apart), then the letter at the commit; revisions as in II
=========== ==========================================================================

With positions relative to the letter's start (``scales`` or ``adapt_space``), every command of
Protocols II and III (and the tree protocol's) says where the operator draws the letter
(``place=True``, the default): ``origin`` (the letter's first sample), ``scale`` (the command
letter's most likely scale of the grid so far, with ``scales``) and ``linear`` (the operator's
shared map, with ``adapt_space``), so that the Edge synthesizes the letter there and at that
size (:mod:`teleseg.protocols.messages`). After the commit, when the committed letter's most
likely scale has differed from the one last sent for :data:`PLACEMENT_WINDOW` samples, the
Remote sends a revision of the same letter at the new scale (counted in ``replacements``, not
``revisions``); the Edge re-plans from the robot's actual state. ``place=False`` leaves them
out: the Edge draws the bank's letter at the bank's place and size. Protocol I's segments are
never placed (the Edge replays the stored segment as stored).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..recognition import CommitRule, LetterFilter, SensorNoise, TempoTracker
from ..recognition.adapt import SpaceTracker, relative_bank
from ..recognition.novelty import NoveltyGate
from ..recognition.scaled import ScaledLetterFilter, bank_scales
from .messages import Message
from .timeline import entries_from_states

END_REPEAT_S = 0.1
"""Seconds before the first repeat of an unacknowledged end; each later wait doubles, up to
:data:`END_REPEAT_MAX_S` (a long link is not flooded while its acknowledgement is on its way)."""
END_REPEAT_MAX_S = 1.0
END_REPEATS = 10
"""Most repeats of an end (they span 7.5 s)."""
PLACEMENT_WINDOW = 10
"""Samples the committed letter's most likely scale must differ from the one its last command
carried before the Remote sends a revision of the same letter at the new scale (the scale of
a letter's first samples is poorly known: a commit early in the letter carries a guess)."""


@dataclass
class PendingEnd:
    """The end of a letter while the Remote repeats it: its operator time, the pen-up pose it
    carries (or None), when it was last sent and how often it was repeated."""

    t_op: float
    position: tuple | None
    sent_at: float
    repeats: int = 0


class Remote:
    """Common part: the recognizer over all letters, the timeline of every letter, and
    message numbering. Subclasses decide what to send."""

    protocol = "base"

    def __init__(self, bank, noise: SensorNoise | None = None, speedup: float = 2.0,
                 ttl: float = 1.0, session: str = "default", adapt_tempo: bool = True,
                 adapt_space: bool = False, novelty: dict | None = None, scales=None,
                 place: bool = True):
        self.bank = bank
        self.noise = noise
        # adapt_space: positions relative to the letter's start and the operator's shared
        # affine map from the letters they finished (teleseg.recognition.adapt); novelty: a
        # motion not in the bank commits nothing (teleseg.recognition.novelty)
        self.space = SpaceTracker(bank) if adapt_space else None
        self.gate = NoveltyGate(novelty) if novelty is not None else None
        # scales: every letter at every scale, marginalized (size invariance within the letter,
        # teleseg.recognition.scaled); positions relative to the letter's start, as adapt_space;
        # None: the bank's setting (teleseg.recognition.scaled.with_scales; absent: off)
        if scales is None:
            scales = bank_scales(bank)
        self.scales = None if scales is None else tuple(map(float, scales))
        self._relative = adapt_space or self.scales is not None
        self.place = bool(place)  # commands carry where the letter is drawn (module docstring)
        self._rbank = relative_bank(bank) if self._relative else bank
        self.filter = self._new_filter(1.0)
        # the operator's tempo from the letters they finished; the next letter is recognized
        # with the models of that tempo (teleseg.recognition.tempo)
        self.tempo = TempoTracker(bank.expected_lengths) if adapt_tempo else None
        self.speedup = float(speedup)
        self.ttl = float(ttl)
        self.session = session
        self._seq = 0
        self.reset()

    def reset(self) -> None:
        """Before the next letter (of the same operator: the tempo estimate is kept)."""
        if self.tempo is not None and self.tempo.tempo != self.filter.tempo:
            self.filter = self._new_filter(self.tempo.tempo)
        self.filter.reset()
        self._letter_x: list[np.ndarray] = []  # the letter's features, for SpaceTracker
        self._start = None  # where the pen went down (relative positions)
        if self.gate is not None:
            self.gate.reset()
        self._times: list[float] = []
        self._states: list[np.ndarray] = []
        self.last_step = None  # the RecognitionStep the protocol last acted on (gated)
        self.robot_state: Message | None = None
        self._end: PendingEnd | None = None  # the end of the letter, while it is repeated
        self._last_sample_t: float | None = None  # operator time of the last sample sent
        self.sent = {"sample": 0, "segment": 0, "letter": 0, "revision": 0, "end": 0}
        self.placed_scale = None  # the scale the last command carried

    # ---------------------------------------------------------------- helpers
    def _new_filter(self, tempo: float):
        if self.scales is None:
            return LetterFilter.from_bank(self._rbank, self.noise, tempo=tempo)
        return ScaledLetterFilter(self._rbank, self.scales, self.noise, tempo=tempo)

    def _msg(self, kind: str, t_send: float, **kw) -> Message:
        m = Message(kind, self._seq, float(t_send), self.ttl, self.session, **kw)
        self._seq += 1
        self.sent[kind] += 1
        return m

    def _features(self, position, velocity) -> np.ndarray:
        kinds = self.bank.kinds
        parts = {"pos": np.asarray(position, float), "vel": np.asarray(velocity, float)}
        if "acc" in kinds:
            raise ValueError("the online Remote feeds position and velocity; a bank trained "
                             "with acceleration features needs an acceleration sensor")
        if self._relative:
            if self._start is None:
                self._start = parts["pos"]
            parts["pos"] = parts["pos"] - self._start
        return np.concatenate([parts[k] for k in kinds])

    def entries(self, letter: int) -> tuple[float, ...]:
        """The timeline of letter ``letter`` so far (operator times its states began)."""
        states = np.array([s[letter] for s in self._states])
        return tuple(entries_from_states(states, np.array(self._times),
                                         self.bank.n_states).tolist())

    def sample_message(self, t_op, position, velocity) -> Message:
        self._last_sample_t = float(t_op)
        return self._msg("sample", t_op, t_op=float(t_op),
                         position=tuple(map(float, position)),
                         velocity=tuple(map(float, velocity)))

    def command(self, kind: str, t_op: float, letter: int, **kw) -> Message:
        # the tempo the letter is recognized at: the Edge synthesizes those models, so the
        # speed-up is relative to this operator (absent at the demonstrations' tempo)
        m = self._msg(kind, t_op, t_op=float(t_op), letter=self.bank.labels[letter],
                      entries=self.entries(letter), speedup=self.speedup,
                      tempo=self._tempo(), **self.placement(letter), **kw)
        self.placed_scale = m.scale
        return m

    def _tempo(self) -> float | None:
        return None if self.filter.tempo == 1.0 else float(self.filter.tempo)

    def placement(self, letter: int) -> dict:
        """The placement fields of a command of letter ``letter`` (index; a super-node's: its
        medoid's): where the letter began, its most likely scale and the operator's map (the
        module docstring); empty when the positions are absolute, ``place`` is off, or no
        sample has come."""
        if not (self._relative and self.place) or self._start is None:
            return {}
        out = {"origin": tuple(map(float, self._start))}
        if self.scales is not None:
            out["scale"] = float(self.filter.scale_of(int(letter)))
        if self.space is not None:
            A = np.asarray(self.space.A, float)
            if not np.linalg.det(A) > 0:
                return {}  # a mirrored map (never estimated in practice) is not a placement
            out["linear"] = tuple(map(float, A.ravel()))
        return out

    # ---------------------------------------------------------------- input
    def observe(self, t_op: float, position, velocity):
        """Update the recognizer with one sample; returns its RecognitionStep."""
        x = self._features(position, velocity)
        if self.space is not None:
            self._letter_x.append(x)
            x = self.space.transform(x)
        r = self.filter.update(x)
        if self.gate is not None:
            self.gate.update(self.filter, x, r)
            r = self.gate.apply(r)
        self._times.append(float(t_op))
        self._states.append(r.state)
        self.last_step = r
        return r

    def on_sample(self, t_op: float, position, velocity) -> list[Message]:
        """The messages one operator sample makes: :meth:`sample_first`'s, then
        :meth:`sample_rest`'s (subclasses define those two, not this)."""
        return self.sample_first(t_op, position, velocity) + \
            self.sample_rest(t_op, position, velocity)

    def sample_first(self, t_op: float, position, velocity) -> list[Message]:
        """The part of :meth:`on_sample`'s output that no recognition decides (the sample
        itself, when the protocol streams it): the live Remote puts it on the wire before
        the recognizer's update (a few hundred microseconds of the hop), the simulator
        takes both parts at once. :meth:`sample_rest` must follow, with the same sample."""
        return [self.sample_message(t_op, position, velocity)]

    def sample_rest(self, t_op: float, position, velocity) -> list[Message]:
        """The rest of :meth:`on_sample`: the recognizer's update with the sample, and what
        the protocol sends on it (after :meth:`sample_first`'s messages)."""
        self.observe(t_op, position, velocity)
        return []

    def on_state(self, msg: Message) -> None:
        """The robot's state, back from the Edge (what the operator's console shows)."""
        if msg.kind == "state" and (self.robot_state is None or msg.seq > self.robot_state.seq):
            self.robot_state = msg

    def on_end(self, t_op: float, position=None) -> list[Message]:
        """The operator finished the letter (pen up) at ``position`` (optional).

        The end carries the pen-up pose only while the Edge is being streamed samples up to
        the end (direct following): it stands for the last sample, should that one be lost.
        After a commit the Edge executes a plan, and a bare pose would be a guess."""
        if self.tempo is not None and self._end is None and self._times:
            # one measurement of the tempo per letter, however often its end is reported: the
            # letter on top at pen-up, and the samples it took
            self.tempo.observe(int(self.filter.result().top), len(self._times))
        if self.space is not None and self._end is None and len(self._letter_x) >= 2:
            r = self.filter.result()
            self.space.observe(int(r.top), np.array(self._letter_x), tempo=self.filter.tempo,
                               confidence=float(r.posterior[r.top]))
        streamed = self._last_sample_t is not None and self._last_sample_t >= float(t_op) - 1e-9
        pos = None if position is None or not streamed else tuple(map(float, position))
        self._end = PendingEnd(float(t_op), pos, float(t_op))
        return [self._msg("end", t_op, t_op=float(t_op), position=pos)]

    def on_tick(self, now: float) -> list[Message]:
        """After the letter: repeat the end, fresh, until the robot's progress reaches it (the
        end is idempotent; a lost or expired one would leave the Edge waiting for samples that
        never come): after :data:`END_REPEAT_S`, then waits doubling up to
        :data:`END_REPEAT_MAX_S`, at most :data:`END_REPEATS` times."""
        e = self._end
        if e is None or e.repeats >= END_REPEATS:
            return []
        wait = min(END_REPEAT_S * 2.0 ** e.repeats, END_REPEAT_MAX_S)
        if now - e.sent_at < wait - 1e-9:
            return []
        st = self.robot_state
        if st is not None and st.t_op is not None and st.t_op >= e.t_op - 1e-9:
            return []  # arrived: the Edge has followed or finished the whole letter
        e.sent_at = float(now)
        e.repeats += 1
        return [self._msg("end", now, t_op=e.t_op, position=e.position)]


class DirectRemote(Remote):
    """Direct teleoperation: every sample goes to the Edge."""

    protocol = "direct"


class CommitRemote(Remote):
    """Protocol II, recognize and finish: samples until the commit rule fires, then the
    letter; afterwards the same rule watches for a different letter and sends a revision."""

    protocol = "II"

    def __init__(self, bank, rule: CommitRule | None = None, **kw):
        self.rule_template = rule or CommitRule(window=40)
        super().__init__(bank, **kw)

    def reset(self) -> None:
        super().reset()
        r = self.rule_template
        self.rule = CommitRule(r.window, r.threshold, r.min_samples)
        self.revise = CommitRule(r.window, r.threshold, r.min_samples)
        self.committed: int | None = None
        self.commit_t: float | None = None
        self.revisions = 0
        self.replacements = 0  # revisions of the committed letter at a new scale
        self._scale_run = 0

    def _watch(self, t_op, r) -> list[Message]:
        top, post = int(r.top), float(r.posterior[r.top])
        if self.committed is None:
            if self.rule.update(top, post) is not None:
                self.committed, self.commit_t = top, t_op
                return [self.command("letter", t_op, top)]
            return []
        fired = self.revise.update(top, post)
        if fired is not None:
            self.revise.reset()  # keep watching
            if fired != self.committed:
                self.committed = fired
                self.revisions += 1
                self._scale_run = 0
                return [self.command("revision", t_op, fired)]
        return self._replace(t_op)

    def _replace(self, t_op) -> list[Message]:
        """The committed letter again, at its new most likely scale, once that has differed
        from the scale last sent for :data:`PLACEMENT_WINDOW` samples (module docstring)."""
        if self.placed_scale is None:
            return []
        s = self.filter.scale_of(self.committed)
        self._scale_run = self._scale_run + 1 if s != self.placed_scale else 0
        if self._scale_run < PLACEMENT_WINDOW:
            return []
        self._scale_run = 0
        self.replacements += 1
        return [self.command("revision", t_op, self.committed)]

    def sample_first(self, t_op, position, velocity) -> list[Message]:
        # samples until the commit (the recognizer's update never changes ``committed``)
        if self.committed is not None:
            return []
        return [self.sample_message(t_op, position, velocity)]

    def sample_rest(self, t_op, position, velocity) -> list[Message]:
        r = self.observe(t_op, position, velocity)
        if self.committed is not None:
            return self._watch(t_op, r)
        return self._watch(t_op, r) or self._release(t_op, r)

    def _release(self, t_op, r) -> list[Message]:
        """What goes out before the commit beside the sample (Protocol II: nothing; III: the
        segments every likely letter shares; the tree: the deepest sure node)."""
        return []


class SegmentRemote(CommitRemote):
    """Protocol III, segment by segment.

    Before the commit, the Remote sends the top letter's next segments (HSMM states) as soon
    as every letter that is still likely (posterior >= ``candidate_p``) is drawn alike up to
    the end of those segments (:func:`teleseg.protocols.prefix.shared_prefix_table`): a
    shared beginning is executed before the letters are told apart. When the top letter is
    the only candidate for ``window`` samples it releases ``lookahead`` segments beyond the
    operator's current one. The commit and revisions are those of Protocol II.
    """

    protocol = "III"

    def __init__(self, bank, rule: CommitRule | None = None, candidate_p: float = 0.01,
                 lookahead: int = 1, window: int = 10, shared=None, **kw):
        from .prefix import shared_prefix_table

        self.candidate_p = candidate_p
        self.lookahead = lookahead
        self.window = window
        self.shared = shared_prefix_table(bank) if shared is None else shared
        # (L, K): expected end of each state from the letter's start, seconds
        self._ends = np.cumsum(bank.durations.mean() * bank.dt, axis=1)
        super().__init__(bank, rule=rule, **kw)

    def reset(self) -> None:
        super().reset()
        self.sent_upto = (-1, -1)  # (letter, last state released)
        self._top, self._run = -1, 0  # the top letter and for how many samples
        self._reached = np.zeros(len(self.bank.labels), dtype=int)

    def _release(self, t_op, r) -> list[Message]:
        # furthest state of every letter so far: the last entry of its timeline (called for
        # every sample before the commit, so this running maximum sees them all)
        np.maximum(self._reached, r.state, out=self._reached)
        top = int(r.top)
        self._run = self._run + 1 if top == self._top else 1
        self._top = top
        if self._run < self.window:
            return []
        cands = np.flatnonzero(r.posterior >= self.candidate_p)
        others = [c for c in cands if c != top]
        k_now = min(int(self._reached[top]), self.bank.n_states - 1)
        if others:
            horizon = float(min(self.shared[top, c] for c in others))
            # last state whose expected end (from the letter's start) is within the horizon
            k = int(np.searchsorted(self._ends[top], horizon, side="right")) - 1
        else:
            k = k_now + self.lookahead
        k = min(k, self.bank.n_states - 1)
        last_letter, last_k = self.sent_upto
        if k < k_now or (last_letter == top and k <= last_k):
            return []
        self.sent_upto = (top, k)
        return [self.command("segment", t_op, top, segment=int(k))]


class WaypointRemote(Remote):
    """Protocol I, catch-up and wait (section 5.2).

    Every sample is sent. When the operator's pen comes to rest (stationarity ``H`` of eq. 5
    below the top letter's threshold), the nearest way-point of the top letter's
    stationary-point model (eq. 7) says which segment starts here; if it is a new one, the
    Remote sends it (the segment index, its two way-points, the operator time). The Edge
    replays the stored segment at speed-up when its own progress reaches that point and
    waits at the next way-point. The first segment is not known before the first way-point:
    until then the Edge follows the samples, as in direct teleoperation.
    """

    protocol = "I"

    def reset(self) -> None:
        super().reset()
        self._prev_vel = None
        self._below = True  # the pen starts at rest
        self.last_waypoint = 0

    def placement(self, letter: int) -> dict:
        """None: the way-points are found and the segments replayed in the bank's coordinates
        (eq. 7 on absolute positions), so a segment is never placed."""
        return {}

    def sample_rest(self, t_op, position, velocity) -> list[Message]:
        r = self.observe(t_op, position, velocity)
        out = []
        v = np.asarray(velocity, float)
        acc = np.zeros_like(v) if self._prev_vel is None else (v - self._prev_vel) / self.bank.dt
        self._prev_vel = v
        label = self.bank.labels[int(r.top)]
        seg = self.bank.segments[label]
        h = float(v @ v / seg.scale[0] + acc @ acc / seg.scale[1])
        below = h < seg.threshold
        if below and not self._below:  # the pen just came to rest
            d = np.linalg.norm(seg.waypoints - np.asarray(position, float), axis=-1)
            i = int(d.argmin())  # eq. 7
            if self.last_waypoint < i < seg.n_clusters - 1:
                self.last_waypoint = i
                wp = (tuple(map(float, seg.waypoints[i])), tuple(map(float, seg.waypoints[i + 1])))
                out.append(self.command("segment", t_op, int(r.top), segment=i,
                                        waypoints=wp))
        self._below = below
        return out


class OracleRemote(Remote):
    """The bound no protocol can beat: a Remote told the letter before the operator starts.

    It sends the letter with the first sample; the Edge synthesizes it all from the start at
    speed-up ``s``, so at most ``(1 - 1/s) T`` of the delay can be hidden.
    """

    protocol = "oracle"

    def __init__(self, bank, letter: str, **kw):
        self.true_letter = bank.index(letter)
        super().__init__(bank, **kw)

    def sample_first(self, t_op, position, velocity) -> list[Message]:
        return []

    def sample_rest(self, t_op, position, velocity) -> list[Message]:
        first = not self._times
        self.observe(t_op, position, velocity)
        if first:
            self.committed = self.true_letter
            return [self.command("letter", t_op, self.true_letter)]
        return []


PROTOCOLS = {"direct": DirectRemote, "I": WaypointRemote, "II": CommitRemote,
             "III": SegmentRemote, "oracle": OracleRemote}
