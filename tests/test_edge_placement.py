"""The letter where and as big as the operator draws it (issue 13, placement): the pure
placement of a model (synthesis/placement.py) against an explicit per-state oracle, the
Edge synthesizing a placed command (protocols/edge.py) and refusing one outside the
workspace, and the Remote filling the placement from its recognizer (protocols/remote.py)."""

from __future__ import annotations

import numpy as np
import pytest

from teleseg.models.hsmm import HSMMParams
from teleseg.protocols import PROTOCOLS, Edge, Message
from teleseg.protocols.edge import command_model, placement_start, plan_model
from teleseg.recognition import adapt
from teleseg.synthesis.placement import (
    place_letter,
    placed_position_means,
    placement_matrix,
    position_means,
)
from teleseg.synthesis.retime import synthesize_fast
from teleseg.synthesis.trajectory import Limits
from tests.test_tree import shared_bank, shared_data  # noqa: F401 (fixtures)

LIMITS = Limits(300.0, 1e4)
BOX = ((-12.0, 12.0), (-12.0, 12.0))


def _random_params(rng, K=3, d=2, blocks=2):
    D = d * blocks
    A = rng.normal(size=(K, D, D))
    return HSMMParams(np.full(K, 1.0 / K), np.eye(K), rng.normal(size=(K, D)) * 3,
                      A @ A.transpose(0, 2, 1) + np.eye(D), np.full((K, 4), 0.25))


def test_place_letter_against_the_per_state_oracle():
    """Positions ``origin + M (mean - start)``, velocities ``M mean``, covariance blocks
    ``M C M^T``, everything else unchanged; ``M = scale * linear``."""
    rng = np.random.default_rng(0)
    p = _random_params(rng)
    start, origin = np.array([1.0, -2.0]), np.array([4.0, 0.5])
    scale, linear = 1.2, (1.1, 0.3, -0.1, 0.8)
    q = place_letter(p, start, origin, scale, linear, ("pos", "vel"))
    M = scale * np.array(linear).reshape(2, 2)
    for k in range(3):
        mu = p.means[k]
        np.testing.assert_allclose(q.means[k, :2], origin + M @ (mu[:2] - start), rtol=1e-12)
        np.testing.assert_allclose(q.means[k, 2:], M @ mu[2:], rtol=1e-12)
        for i in range(2):
            for j in range(2):
                C = p.covs[k, 2 * i:2 * i + 2, 2 * j:2 * j + 2]
                np.testing.assert_allclose(q.covs[k, 2 * i:2 * i + 2, 2 * j:2 * j + 2],
                                           M @ C @ M.T, rtol=1e-12, atol=1e-12)
    for f in ("initial_probs", "transition_matrix", "duration_pmf"):
        assert getattr(q, f) is getattr(p, f)
    # a scale alone is the bench prototype's placed model (times s about the start)
    s = 0.8
    q = place_letter(p, start, origin, s, None)
    shift = np.r_[origin - s * start, 0.0, 0.0]
    np.testing.assert_allclose(q.means, p.means * s + shift, rtol=1e-12)
    np.testing.assert_allclose(q.covs, p.covs * s * s, rtol=1e-12)
    # no move: the same numbers
    q = place_letter(p, start, start)
    np.testing.assert_array_equal(q.means, p.means)
    np.testing.assert_array_equal(q.covs, p.covs)
    np.testing.assert_array_equal(placement_matrix(2, None, None), np.eye(2))
    with pytest.raises(ValueError, match="coordinates"):
        place_letter(p, start, (0.0, 0.0, 0.0))


def test_the_placed_position_means_are_those_of_the_placed_letter_to_the_bit():
    """What the Edge's workspace check reads (no placed covariances): the position means of
    place_letter, the same numbers, the same refusal of wrong coordinates."""
    rng = np.random.default_rng(3)
    p = _random_params(rng, K=4)
    start, origin = np.array([1.0, -2.0]), np.array([4.0, 0.5])
    for scale, linear in ((None, None), (1.3, None), (0.7, (1.1, 0.3, -0.1, 0.8))):
        np.testing.assert_array_equal(
            placed_position_means(p, start, origin, scale, linear),
            position_means(place_letter(p, start, origin, scale, linear), ("pos", "vel"), 2))
    with pytest.raises(ValueError, match="coordinates"):
        placed_position_means(p, start, (0.0, 0.0, 0.0))


def _cmd(seq=0, letter="O", **kw):
    return Message("letter", seq, 0.0, ttl=100.0, t_op=0.0, letter=letter, entries=(0.0,),
                   speedup=2.0, **kw)


def _plan(bank, x0, msg, workspace=None):
    e = Edge(bank, LIMITS, workspace=workspace)
    e.reset(x0)
    e.on_message(0.0, msg)
    return e


def test_a_placed_letter_is_the_same_plan_moved_and_its_models_plan(small_bank):
    """LQT is linear: the letter moved by ``d`` from a robot moved by ``d`` is the same plan,
    moved by ``d``. A scaled one is the synthesis of the placed model (the Edge's
    ``command_model``) and ends near its last state, not the bank's."""
    bank = small_bank
    start = placement_start(bank, "O")
    np.testing.assert_array_equal(start, adapt.letter_starts(bank)[bank.index("O")])
    d = np.array([3.0, -2.5])
    a = _plan(bank, start, _cmd())
    b = _plan(bank, start + d, _cmd(origin=tuple(start + d)))
    pa, pb = a.plan.traj, b.plan.traj
    assert pa.n_steps == pb.n_steps > 10
    np.testing.assert_allclose(pb.positions, pa.positions + d, atol=1e-8)
    np.testing.assert_allclose(pb.velocities, pa.velocities, atol=1e-8)
    # scaled and sheared: the synthesis of the placed model from the robot's state
    msg = _cmd(origin=tuple(start + d), scale=1.33, linear=(1.0, 0.2, 0.0, 1.0))
    e = _plan(bank, start + d, msg)
    placed = command_model(bank, msg)
    want = place_letter(plan_model(bank, "O"), start, start + d, 1.33, (1.0, 0.2, 0.0, 1.0))
    np.testing.assert_array_equal(placed.means, want.means)
    from teleseg.protocols.timeline import alpha_at

    ref = synthesize_fast(placed, alpha_at(placed, msg.entries, 0.0, bank.dt),
                          np.r_[start + d, 0.0, 0.0], bank.dt, speedup=2.0, limits=LIMITS,
                          kinds=bank.kinds, on_infeasible="fastest")
    np.testing.assert_allclose(e.plan.traj.positions, ref.positions, atol=1e-9)
    end_placed, end_bank = placed.means[-1, :2], plan_model(bank, "O").means[-1, :2]
    got = e.plan.traj.positions[-1]
    assert np.linalg.norm(got - end_placed) < 0.5 * np.linalg.norm(end_placed - end_bank)


def _extent(bank, letter, scale):
    """The placed letter's position means about its origin, (K, 2)."""
    p = place_letter(bank.hsmm[bank.index(letter)], placement_start(bank, letter),
                     np.zeros(2), scale)
    return p.means[:, :2]


def test_a_placed_letter_outside_the_workspace_is_shrunk_to_fit_or_refused(small_bank):
    """Shrunk about its origin to the largest size that fits (by at most MIN_FIT, the note
    in stats.shrunk, acknowledged), refused beyond that or with its origin outside the box
    (stats.refusals, not acknowledged, the robot holds); without a workspace, as placed."""
    from teleseg.protocols.edge import MIN_FIT, command_model

    bank = small_bank
    v = _extent(bank, "O", 1.33)
    hi = 12.0
    j = int(np.argmax(v.max(0)))  # the axis the letter runs furthest up
    assert v[:, j].max() > 1.0

    def origin(fit):  # the letter's top on axis j reaches the wall shrunk by ``fit``
        o = np.zeros(2) - v.mean(0)
        o[j] = hi - fit * v[:, j].max()
        return tuple(o)

    msg = _cmd(seq=1, origin=origin(0.8), scale=1.33)
    e = _plan(bank, np.array(msg.origin), msg, workspace=BOX)
    assert e.plan is not None and e.drain_acks() == [1] and not e.stats.refusals
    (_, seq, note), = e.stats.shrunk
    assert seq == 1 and note.startswith("placed letter shrunk to fit the workspace (x0.800")
    ref = _plan(bank, np.array(msg.origin), msg)  # no workspace: as placed, it leaves the box
    assert ref.plan.traj.positions[:, j].max() > hi + 0.5
    placed = command_model(bank, msg, 0.8)
    assert placed.means[:, j].max() == pytest.approx(hi, abs=1e-9)
    assert np.all(np.abs(placed.means[:, :2]) <= hi + 1e-9)
    from teleseg.protocols.timeline import alpha_at

    want = synthesize_fast(placed, alpha_at(placed, msg.entries, 0.0, bank.dt),
                           np.r_[msg.origin, 0.0, 0.0], bank.dt, speedup=2.0, limits=LIMITS,
                           kinds=bank.kinds, on_infeasible="fastest")
    np.testing.assert_allclose(e.plan.traj.positions, want.positions, atol=1e-9)
    for fit, why in ((MIN_FIT * 0.8, "fits only shrunk x0.40"), (None, "its origin")):
        o = origin(fit) if fit else (12.5, 0.0)
        e = _plan(bank, np.array([11.0, 0.0]), _cmd(seq=2, origin=o, scale=1.33),
                  workspace=BOX)
        assert e.plan is None and e.stats.rejected == 1 and e.drain_acks() == []
        (_, seq, reason), = e.stats.refusals
        assert seq == 2 and reason.startswith("placed letter outside the workspace (") \
            and why in reason, reason
        assert e.step(0.1).mode == "hold"
    with pytest.raises(ValueError, match="workspace"):
        Edge(bank, LIMITS, workspace=((-1.0, 1.0),))


def test_a_command_of_the_planned_letter_at_another_placement_is_planned_anew(small_bank):
    """The same letter with the same placement moves nothing (the plan goes on); with another
    scale the Edge plans again from the robot's actual state, without a planner and with one
    (the job being computed is not folded into)."""
    from tests.test_edge_rules import DeferredPlanner

    bank = small_bank
    start = tuple(placement_start(bank, "O"))
    e = _plan(bank, np.array(start), _cmd(0, origin=start, scale=0.75))
    plan = e.plan
    e.on_message(0.01, _cmd(1, origin=start, scale=0.75))
    assert e.plan is plan and e.stats.plans == 1
    e.on_message(0.02, _cmd(2, origin=start, scale=1.33))
    assert e.plan is not plan and e.stats.plans == 2 and e.plan.placement == (start, 1.33, None)
    planner = DeferredPlanner(bank)
    e = Edge(bank, LIMITS, planner=planner)
    e.reset(np.array(start))
    e.on_message(0.0, _cmd(0, origin=start, scale=0.75))
    e.on_message(0.01, _cmd(1, origin=start, scale=0.75))
    assert len(planner.jobs) == 1
    e.on_message(0.02, _cmd(2, origin=start, scale=1.15))
    assert len(planner.jobs) == 2 and e.job.msg.scale == 1.15


def test_a_placement_the_edge_cannot_use_is_refused(small_bank):
    """An origin of other coordinates than the robot's; a placed Protocol I segment (a stored
    replay is never placed)."""
    e = _plan(small_bank, np.zeros(2), _cmd(origin=(0.0, 0.0, 0.0), scale=1.0))
    assert e.plan is None and e.stats.rejected == 1
    assert "coordinates" in e.stats.refusals[0][2]
    wp = Message("segment", 0, 0.0, ttl=100.0, t_op=0.0, letter="O", entries=(0.0,),
                 speedup=2.0, segment=0, waypoints=((0.0, 0.0), (1.0, 1.0)), origin=(0.0, 0.0))
    e = _plan(small_bank, np.zeros(2), wp)
    assert e.stats.rejected == 1 and not e.pending
    assert "replay" in e.stats.refusals[0][2]  # said, so the live Edge tells the Remote


def _draw(remote, pos, scales=None):
    """The commands ``remote`` sends for ``pos``; with ``scales`` (a list) also the scale the
    filter held for each command's letter when it sent it."""
    dt = remote.bank.dt
    remote.reset()
    vel = np.gradient(pos, dt, axis=0)
    out = []
    for t in range(len(pos)):
        cmds = [m for m in remote.on_sample(t * dt, pos[t], vel[t]) if m.is_command()]
        if scales is not None:
            scales += [remote.filter.scale_of(remote.bank.index(m.letter)) for m in cmds]
        out += cmds
    return out


def test_the_remote_places_its_commands_when_its_positions_are_relative(small_bank, small_data):
    """With ``scales``: ``origin`` the letter's first sample, ``scale`` the command letter's
    most likely scale so far; with ``adapt_space`` also ``linear``, the operator's map; with
    absolute positions or ``place=False``: no placement (the bytes of before)."""
    bank = small_bank
    pos = small_data["O"].pos[5] * 1.2 + np.array([2.0, -1.0])
    r = PROTOCOLS["II"](bank, scales=adapt.SCALES, adapt_tempo=False)
    held = []
    cmds = _draw(r, pos, held)
    assert cmds, "no commit"
    assert [m.scale for m in cmds] == held and set(held) <= set(adapt.SCALES)
    assert all(m.origin == tuple(pos[0]) and m.linear is None for m in cmds)
    for kw in ({}, {"scales": adapt.SCALES, "place": False}):
        plain = _draw(PROTOCOLS["II"](bank, adapt_tempo=False, **kw), pos)
        assert plain and all(not c.placed() and b'"origin"' not in c.to_bytes() for c in plain)
    rs = PROTOCOLS["III"](bank, adapt_space=True, adapt_tempo=False)
    rs.space.A = np.array([[1.1, 0.1], [0.0, 0.9]])
    cmds = _draw(rs, pos)
    assert cmds and all(c.origin == tuple(pos[0]) and c.scale is None for c in cmds)
    assert all(c.linear == (1.1, 0.1, 0.0, 0.9) for c in cmds)
    # after the commit, the committed letter again at its new scale once it has held for
    # PLACEMENT_WINDOW samples: a revision of the same letter, not counted as a change of mind
    grown = small_data["O"].pos[5][0] + 1.3 * (small_data["O"].pos[5] - small_data["O"].pos[5][0])
    r = PROTOCOLS["II"](bank, scales=adapt.SCALES, adapt_tempo=False)
    held = []
    cmds = _draw(r, grown, held)
    assert [m.scale for m in cmds] == held
    first, *later = cmds
    assert first.kind == "letter" and later and r.replacements == len(later) - r.revisions
    assert all(m.kind == "revision" for m in later)
    same = [m for m in later if m.letter == first.letter]
    assert same and all(a.scale != b.scale for a, b in zip([first] + same, same, strict=False))
    assert cmds[-1].scale == r.filter.scale_of(bank.index(cmds[-1].letter)) == adapt.SCALES[-1]
    # Protocol I's segments are never placed
    wp = _draw(PROTOCOLS["I"](bank, scales=adapt.SCALES, adapt_tempo=False), pos)
    assert all(not c.placed() for c in wp)


def test_a_session_with_scales_ends_where_the_operator_does_and_the_wall_holds(small_bank,
                                                                             small_data):
    """The simulator's session (the Edge of teleseg demo, the plant's workspace): a letter
    drawn 1.3x bigger and moved is finished there; one drawn against the workspace's edge, whose
    placed letter leaves the box, is refused, and the robot never leaves the box."""
    from teleseg.plants import IntegratorPlant, RobotLimits
    from teleseg.recognition import calibrated_rule
    from teleseg.sim.teleop import SessionConfig, run_session

    bank = small_bank
    demo = small_data["O"].pos[5]
    config = SessionConfig(protocol="II", scenario="jittery-300", seed=7,
                           remote_kw={"rule": calibrated_rule(), "scales": adapt.SCALES})
    plant = IntegratorPlant(RobotLimits(workspace=((-20.0, 20.0),) * 2), dt=1 / 250)
    drawn = demo[0] + 1.3 * (demo - demo[0]) + np.array([2.0, 2.0])
    r = run_session(bank, drawn, "O", plant, config, keep_trace=True)
    assert r.executed_letter == "O"
    end = np.asarray(r.trace["pos"])[-1]
    assert np.linalg.norm(end - drawn[-1]) < 1.0
    place_false = SessionConfig(protocol="II", scenario="jittery-300", seed=7,
                                remote_kw=dict(config.remote_kw, place=False))
    old = run_session(bank, drawn, "O", plant, place_false, keep_trace=True)
    assert np.linalg.norm(np.asarray(old.trace["pos"])[-1] - drawn[-1]) > 2.0
    # begun 0.5 cm inside the default box, towards the walls it runs at: the letter drawn
    # past them, the placed letter too
    box = IntegratorPlant(RobotLimits(), dt=1 / 250)
    lo, hi = np.asarray(box.limits.workspace).T
    rel = drawn - drawn[0]
    towards_hi = rel.max(0) > -rel.min(0)
    edge = rel + np.where(towards_hi, hi - 0.5, lo + 0.5)
    assert np.any(edge > hi + 2) or np.any(edge < lo - 2)
    r = run_session(bank, edge, "O", box, config, keep_trace=True)
    assert r.dropped.rejected >= 1 and r.messages["letter"] >= 1
    assert r.executed == [] and r.limit_violations == 0
    pos = np.asarray(r.trace["pos"])
    assert np.all(pos <= hi + 1e-6) and np.all(pos >= lo - 1e-6)


def test_the_tree_protocol_places_its_super_node_at_the_medoids_start(
        shared_bank, shared_data):  # noqa: F811
    """A super-node's command carries the placement of its medoid letter (its meta-segment is
    the medoid's first states); the Edge plans the meta-segment placed from the medoid's
    start: the same plan moved, for a letter drawn moved."""
    from teleseg.protocols import TreeRemote

    bank = shared_bank
    node = bank.tree.super_nodes[0]
    d = np.array([2.0, -1.5])
    pos = shared_data["a"].pos[5] + d
    held = []
    r = TreeRemote(bank, speedup=2.0, scales=adapt.SCALES, adapt_tempo=False)
    vel = np.gradient(pos, bank.dt, axis=0)
    nodes = []
    for t in range(len(pos)):
        for m in r.on_sample(t * bank.dt, pos[t], vel[t]):
            if m.letter == node.name:
                nodes.append(m)
                held.append(r.filter.scale_of(node.medoid))
    assert nodes and [m.scale for m in nodes] == held
    m = nodes[0]
    assert m.origin == tuple(pos[0])
    start = placement_start(bank, node.name)
    np.testing.assert_array_equal(start, adapt.letter_starts(bank)[node.medoid])
    moved = Message(m.kind, 0, 0.0, 100.0, t_op=0.0, letter=m.letter, segment=m.segment,
                    entries=(0.0,), speedup=2.0, origin=tuple(start + d))
    here = Message(m.kind, 0, 0.0, 100.0, t_op=0.0, letter=m.letter, segment=m.segment,
                   entries=(0.0,), speedup=2.0)
    a, b = _plan(bank, start, here), _plan(bank, start + d, moved)
    assert a.plan.letter == b.plan.letter == node.name
    np.testing.assert_allclose(b.plan.traj.positions, a.plan.traj.positions + d, atol=1e-8)
