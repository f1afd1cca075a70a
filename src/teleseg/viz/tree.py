"""The motion tree of a bank (the paper's Fig. 8 right, from the bank's own models).

Left: the complete-linkage dendrogram of shared beginnings (how long, in seconds from the
start, all letters below a junction are drawn alike), the cut at the tree's shortest node and
its super-nodes in colour. Right: each super-node's letters (their nominal paths from the
start, thin) and the meta-segment the Edge executes for the node (thick).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..cloud.tree import merge_log, shared_times, tree_of


def plot_motion_tree(bank, path: str | os.PathLike) -> Path:
    """Draw the bank's motion tree (module docstring) into the PNG ``path``."""
    from ..models.hsmm import initial_alpha
    from ..protocols.prefix import nominal_paths
    from ..synthesis.reference import synthesize

    tree = tree_of(bank)
    paths = nominal_paths(bank)
    S = shared_times(paths, bank.dt, tree.tol_cm)
    log = merge_log(S)
    L = len(bank.labels)
    sup = tree.super_nodes
    fig = Figure(figsize=(13.0, 5.2), dpi=130)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(1, 2, width_ratios=(1.25, 1.0))
    ax = fig.add_subplot(gs[0])
    # leaf order: depth-first through the merge log, so that no lines cross
    order: list[int] = []

    def walk(cid):
        members, _, children = log[cid]
        if not children:
            order.append(members[0])
        for c in children:
            walk(c)

    root = max(log)
    walk(root)
    ypos = {leaf: i for i, leaf in enumerate(order)}
    colors = {n.members: f"C{j % 10}" for j, n in enumerate(sup)}
    where: dict[int, tuple[float, float]] = {}
    for cid in sorted(log):
        members, shared, children = log[cid]
        if not children:
            where[cid] = (float(S[members[0], members[0]]), float(ypos[members[0]]))
            continue
        x = shared
        ys = []
        for c in children:
            xc, yc = where[c]
            color = colors.get(members, "0.45")
            ax.plot([xc, x], [yc, yc], color=color, lw=1.2)
            ys.append(yc)
        color = colors.get(members, "0.45")
        ax.plot([x, x], [min(ys), max(ys)], color=color, lw=2.4 if members in colors else 1.2)
        where[cid] = (x, float(np.mean(ys)))
    ax.set_yticks(range(L), [bank.labels[i] for i in order], fontsize=8)
    ax.axvline(tree.min_shared_s, color="k", ls=":", lw=1,
               label=f"shortest node {tree.min_shared_s:g} s")
    ax.set_xlabel("shared beginning [s from the letter's start]")
    ax.set_title(f"motion tree: letters drawn alike (within {tree.tol_cm:.2f} cm at equal "
                 f"times)", fontsize=10)
    for n in sup:
        ax.plot([], [], color=colors[n.members], lw=2.4, label=f"{n.name} {n.shared_s:.2f} s")
    ax.legend(fontsize=7, loc="center right")
    ax.grid(alpha=0.3)
    ax2 = fig.add_subplot(gs[1])
    for n in sup:
        c = colors[n.members]
        m = int(round(n.shared_s / bank.dt)) + 1
        for i in n.members:
            ax2.plot(*paths[i][: max(m + 40, m)].T, color=c, lw=0.7, alpha=0.6)
            ax2.annotate(bank.labels[i], paths[i][min(m + 40, len(paths[i]) - 1)], fontsize=7,
                         color=c)
        p = n.model
        meta = synthesize(p, initial_alpha(p.initial_probs, p.duration_pmf), None,
                          p.means[0, :bank.n_dims], bank.dt, kinds=bank.kinds).positions
        ax2.plot(*meta.T, color=c, lw=3.0)
    if not sup:
        ax2.text(0.5, 0.5, "no super-node: no two letters share a beginning", ha="center",
                 transform=ax2.transAxes)
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_title("super-nodes: their letters (thin) and meta-segment (thick)", fontsize=10)
    ax2.set_xlabel("x [cm]")
    ax2.set_ylabel("y [cm]")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
