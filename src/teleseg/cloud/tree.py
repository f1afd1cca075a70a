"""The motion tree: which letters share their beginning, and the shared motion as a model.

The paper's closing idea (section 8, Fig. 8 right): super-nodes such as {B, P} whose letters
are drawn alike at first, so that the robot can execute the shared *meta-segment* before the
operator has shown which letter it is. Here the tree is computed from the bank alone (the
Cloud does it when it trains, :func:`teleseg.cloud.train.train_bank`; Remote and Edge read it
from the bank):

1. Every letter's *nominal path*: what the synthesizer draws from the letter's start under its
   HSMM (:func:`teleseg.protocols.prefix.nominal_paths`).
2. Two letters *share* their first ``τ`` seconds while their nominal paths stay within
   ``tol_cm`` of each other at equal times (in space and in time).
   :func:`default_tolerance` takes ``tol_cm`` from the models themselves: the median radial
   spread of the states' positions (``sqrt(trace Σ_pos)``; about 1.8 cm on 2Dletters), i.e.
   paths that the models cannot tell apart by more than one state's spread.
3. Complete-linkage agglomeration on the shared time: a node's ``shared_s`` is the *least*
   shared time of any two of its members, so every member is drawn like every other for that
   long. Nodes whose shared time is below ``min_shared_s`` are dissolved into their parent
   (the root, the whole alphabet, shares nothing).
4. A super-node's meta-segment is a model of its own: the HSMM of its *medoid* member (the one
   whose nominal path is nearest to the others' during the shared time), cut to the states
   whose expected end lies within ``shared_s``, the last of them absorbing. The Edge
   synthesizes it like a letter (it is a left-to-right HSMM that ends).

A node's name is its members in braces, ``{B,P}``; a leaf's name is its label. In the bank the
tree is JSON in the header (``tree``) plus the meta-segments' arrays (``tree/<i>/...``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.gaussian import check_covariances
from ..models.hsmm import HSMMParams

DEFAULT_MIN_SHARED_S = 0.25
"""Shortest shared beginning worth a node of its own (s): a quarter second, about the
duration of one HSMM state of a 2Dletters letter; a shorter meta-segment holds no whole state."""


def node_name(labels) -> str:
    """``{B,P}`` for the node of letters B and P."""
    return "{" + ",".join(labels) + "}"


def node_members(name: str) -> tuple[str, ...] | None:
    """The labels of a node's name, or None for a plain label."""
    if len(name) >= 2 and name[0] == "{" and name[-1] == "}":
        return tuple(name[1:-1].split(","))
    return None


def covers(executed: str, letter: str) -> bool:
    """Whether an executed motion named ``executed`` (a label or a node's name) is part of
    ``letter``."""
    members = node_members(executed)
    return executed == letter if members is None else letter in members


@dataclass(frozen=True)
class TreeNode:
    """One node of the tree.

    Attributes
    ----------
    name : ``{B,P}`` for a super-node, the label for a leaf, ``{*}`` for the root
    members : letter indices (into the bank's labels), sorted
    shared_s : how long every member is drawn like every other from the start (s); a leaf:
        its nominal duration; the root: 0
    parent : index of the parent node (-1: the root)
    medoid : the member whose states make the meta-segment (-1: none)
    last_state : the meta-segment is the medoid's states ``0..last_state`` (-1: none)
    model : the meta-segment's HSMM (super-nodes only)
    """

    name: str
    members: tuple[int, ...]
    shared_s: float
    parent: int
    medoid: int = -1
    last_state: int = -1
    model: HSMMParams | None = None

    @property
    def is_leaf(self) -> bool:
        return len(self.members) == 1

    @property
    def is_super(self) -> bool:
        return self.model is not None


@dataclass(frozen=True)
class MotionTree:
    """The tree of shared motion of a bank (see the module docstring).

    ``nodes[0]`` is the root; every super-node comes before its children; leaves last, one per
    label in the bank's order.
    """

    nodes: tuple[TreeNode, ...]
    tol_cm: float
    min_shared_s: float

    @property
    def super_nodes(self) -> list[TreeNode]:
        return [n for n in self.nodes if n.is_super]

    def index(self, name: str) -> int:
        for i, n in enumerate(self.nodes):
            if n.name == name:
                return i
        raise KeyError(f"the motion tree has no node {name!r}")

    def node(self, name: str) -> TreeNode:
        return self.nodes[self.index(name)]

    def model(self, name: str) -> HSMMParams | None:
        """A super-node's meta-segment model (None: no such super-node)."""
        for n in self.nodes:
            if n.name == name and n.is_super:
                return n.model
        return None

    def membership(self, n_letters: int) -> np.ndarray:
        """(n_super, L) 0/1: which letters each super-node holds (a node's posterior is
        ``membership @ letter_posterior``)."""
        sup = self.super_nodes
        m = np.zeros((len(sup), n_letters))
        for i, n in enumerate(sup):
            m[i, list(n.members)] = 1.0
        return m

    def chain(self, letter: int) -> list[TreeNode]:
        """The super-nodes from the root down to ``letter``, shallowest first."""
        leaf = next(i for i, n in enumerate(self.nodes) if n.members == (letter,))
        out = []
        i = self.nodes[leaf].parent
        while i > 0:
            if self.nodes[i].is_super:
                out.append(self.nodes[i])
            i = self.nodes[i].parent
        return out[::-1]

    def describe(self, labels) -> list[str]:
        """One line per super-node: name, shared time, the meta-segment."""
        return [f"{n.name}: shared {n.shared_s:.2f} s, meta-segment = states 0-{n.last_state} "
                f"of {labels[n.medoid]}" for n in self.super_nodes]

    # ------------------------------------------------------------------ serialization
    def to_parts(self) -> tuple[dict, dict[str, np.ndarray]]:
        meta = {"tol_cm": self.tol_cm, "min_shared_s": self.min_shared_s, "nodes": []}
        arrays = {}
        for i, n in enumerate(self.nodes):
            meta["nodes"].append({"name": n.name, "members": list(n.members),
                                  "shared_s": n.shared_s, "parent": n.parent,
                                  "medoid": n.medoid, "last_state": n.last_state})
            if n.model is not None:
                for f in ("initial_probs", "transition_matrix", "means", "covs",
                          "duration_pmf"):
                    arrays[f"tree/{i}/{f}"] = getattr(n.model, f)
        return meta, arrays

    @classmethod
    def from_parts(cls, meta: dict, arrays: dict[str, np.ndarray], n_letters: int,
                   n_features: int) -> MotionTree:
        """Inverse of :meth:`to_parts`; ValueError names what is inconsistent."""
        nodes = []
        for i, d in enumerate(meta["nodes"]):
            members = tuple(int(m) for m in d["members"])
            if not members or any(not 0 <= m < n_letters for m in members):
                raise ValueError(f"tree node {i} has members {members} outside the bank's "
                                 f"{n_letters} labels")
            if not (-1 <= int(d["parent"]) < i or (i == 0 and int(d["parent"]) == -1)):
                raise ValueError(f"tree node {i} has parent {d['parent']}")
            model = None
            key = f"tree/{i}/means"
            if key in arrays:
                model = HSMMParams(*(arrays[f"tree/{i}/{f}"] for f in
                                     ("initial_probs", "transition_matrix", "means", "covs",
                                      "duration_pmf")))
                k = model.n_states
                if (model.means.shape != (k, n_features)
                        or model.transition_matrix.shape != (k, k)
                        or model.covs.shape != (k, n_features, n_features)
                        or model.initial_probs.shape != (k,)
                        or model.duration_pmf.shape[0] != k):
                    raise ValueError(f"tree node {i} ({d['name']}): meta-segment arrays of "
                                     f"inconsistent shapes")
                check_covariances(model.covs, f"tree node {i} covs")
            nodes.append(TreeNode(str(d["name"]), members, float(d["shared_s"]),
                                  int(d["parent"]), int(d["medoid"]), int(d["last_state"]),
                                  model))
        return cls(tuple(nodes), float(meta["tol_cm"]), float(meta["min_shared_s"]))


def default_tolerance(bank) -> float:
    """The median radial spread of the states' positions, ``sqrt(trace Σ_pos)`` (cm)."""
    d = bank.n_dims
    c = bank.hsmm.covs[..., :d, :d]
    return float(np.median(np.sqrt(np.trace(c, axis1=-2, axis2=-1))))


def shared_times(paths, dt: float, tol: float) -> np.ndarray:
    """(L, L) seconds two nominal paths stay within ``tol`` of each other from the start
    (the diagonal: each path's duration)."""
    L = len(paths)
    out = np.zeros((L, L))
    for a in range(L):
        out[a, a] = (len(paths[a]) - 1) * dt
        for b in range(a + 1, L):
            n = min(len(paths[a]), len(paths[b]))
            dist = np.linalg.norm(paths[a][:n] - paths[b][:n], axis=-1)
            apart = np.flatnonzero(dist > tol)
            k = int(apart[0]) if apart.size else n
            out[a, b] = out[b, a] = max(k - 1, 0) * dt
    return out


def meta_segment(params: HSMMParams, last_state: int) -> HSMMParams:
    """One letter's HSMM cut to its states ``0..last_state``, the last one absorbing."""
    k = int(last_state) + 1
    pi = params.initial_probs[:k].copy()
    pi = pi / pi.sum() if pi.sum() > 0 else np.eye(k)[0]
    A = params.transition_matrix[:k, :k].copy()
    A[k - 1] = 0.0
    A[k - 1, k - 1] = 1.0
    rows = A.sum(-1)
    # a state whose transitions all led past the cut now leads to the last state kept
    for j in range(k - 1):
        if rows[j] <= 0:
            A[j, k - 1] = 1.0
        else:
            A[j] /= rows[j]
    return HSMMParams(pi, A, params.means[:k].copy(), params.covs[:k].copy(),
                      params.duration_pmf[:k].copy())


def build_tree(bank, tol_cm: float | None = None,
               min_shared_s: float = DEFAULT_MIN_SHARED_S, paths=None) -> MotionTree:
    """The motion tree of ``bank`` (module docstring). ``paths``: the nominal paths, if the
    caller has them."""
    if paths is None:
        from ..protocols.prefix import nominal_paths

        paths = nominal_paths(bank)
    tol = default_tolerance(bank) if tol_cm is None else float(tol_cm)
    if not (np.isfinite(tol) and tol > 0):
        raise ValueError(f"the tree's tolerance must be a positive number of cm, got {tol_cm}")
    S = shared_times(paths, bank.dt, tol)
    L = len(paths)
    all_nodes = merge_log(S)  # complete linkage: cluster id -> (members, shared, children)
    root_id = max(all_nodes)
    ends = np.cumsum(bank.durations.mean() * bank.dt, axis=1)  # (L, K) expected state ends

    nodes: list[TreeNode] = [TreeNode("{*}", tuple(range(L)), 0.0, -1)]
    leaves: list[tuple[int, int]] = []  # (letter, parent)

    def visit(cid, parent):
        members, shared, children = all_nodes[cid]
        if len(members) == 1:
            leaves.append((members[0], parent))
            return
        here = parent
        if shared >= min_shared_s and cid != root_id:
            medoid = _medoid(paths, members, shared, bank.dt)
            last = int(np.searchsorted(ends[medoid], shared + 1e-9, side="right")) - 1
            if last >= 0:
                labels = [bank.labels[m] for m in members]
                nodes.append(TreeNode(node_name(labels), members, shared, parent, medoid,
                                      last, meta_segment(bank.hsmm[medoid], last)))
                here = len(nodes) - 1
        for c in children:
            visit(c, here)

    visit(root_id, 0)
    for letter, parent in sorted(leaves):
        nodes.append(TreeNode(bank.labels[letter], (letter,), float(S[letter, letter]), parent))
    return MotionTree(tuple(nodes), tol, float(min_shared_s))


def merge_log(S: np.ndarray) -> dict:
    """Complete-linkage merges of the shared-time matrix: cluster id -> (members, shared,
    children); ids 0..L-1 are the letters, the last id the root."""
    L = len(S)
    live = {i: (i,) for i in range(L)}
    log = {i: ((i,), float(S[i, i]), ()) for i in range(L)}
    nid = L
    while len(live) > 1:
        keys = sorted(live)
        best, pair = -1.0, None
        for ai, a in enumerate(keys):
            for b in keys[ai + 1:]:
                s = float(S[np.ix_(live[a], live[b])].min())
                if s > best:
                    best, pair = s, (a, b)
        a, b = pair
        members = tuple(sorted(live[a] + live[b]))
        log[nid] = (members, best, (a, b))
        live[nid] = members
        del live[a], live[b]
        nid += 1
    return log


def _medoid(paths, members, shared_s: float, dt: float) -> int:
    """The member whose nominal path is nearest (mean distance) to the others' during the
    shared time."""
    n = int(round(shared_s / dt)) + 1
    best, arg = np.inf, members[0]
    for a in members:
        d = np.mean([np.linalg.norm(paths[a][:n] - paths[b][:n], axis=-1).mean()
                     for b in members if b != a])
        if d < best:
            best, arg = d, a
    return arg


_TREES: dict[int, tuple] = {}


def tree_of(bank) -> MotionTree:
    """The bank's motion tree; for a bank stored without one, the tree computed from its
    models (the same on Remote and Edge, remembered for the few banks last asked about)."""
    if bank.tree is not None:
        return bank.tree
    hit = _TREES.get(id(bank))
    if hit is not None and hit[0] is bank:
        return hit[1]
    tree = build_tree(bank)
    if len(_TREES) >= 4:
        _TREES.pop(next(iter(_TREES)))
    _TREES[id(bank)] = (bank, tree)
    return tree
