"""Figures (the only matplotlib importer). PNG files, rendered off-screen (Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .compare import TransitionComparison
from .spec import Show

COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})
    tmp.replace(path)
    return path


def transition_figures(show: Show, comparison: TransitionComparison, out_dir: Path) -> list[Path]:
    """Two figures for one transition: the paths in the VRB frame for each method, and the
    pairwise distances over time against the clearance."""
    plt = _pyplot()
    methods = list(comparison.plans)
    rows = {r.method: r for r in comparison.rows}
    first = comparison.plans[methods[0]].local
    t = np.linspace(first.start, first.end, 401)
    n = show.n_vehicles
    paths = []

    all_r = np.concatenate([comparison.plans[name].local(t).reshape(-1, 3) for name in methods])
    centre = 0.5 * (all_r.min(axis=0) + all_r.max(axis=0))
    half = 0.55 * float(np.max(all_r.max(axis=0) - all_r.min(axis=0))) + 0.05  # one scale for all axes
    fig = plt.figure(figsize=(4.2 * len(methods), 4.4))
    for m, name in enumerate(methods):
        ax = fig.add_subplot(1, len(methods), m + 1, projection="3d")
        r = comparison.plans[name].local(t)
        for i in range(n):
            c = COLOURS[i % len(COLOURS)]
            ax.plot(r[:, i, 0], r[:, i, 1], r[:, i, 2], color=c, lw=1.4)
            ax.scatter(*comparison.start_local[i], color=c, marker="o", s=18)
            ax.scatter(*comparison.goal_local[i], color=c, marker="x", s=28)
        row = rows[name]
        ax.set_title(f"{name}\nmin sep {row.min_separation_m:.3f} m, snap {row.snap_integral_m2ps7:.3g}", fontsize=9)
        ax.set_xlabel("x_v (m)", fontsize=8)
        ax.set_ylabel("y_v (m)", fontsize=8)
        ax.set_zlabel("z_v (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
    fig.suptitle(f"transition {comparison.index}: {comparison.rows[0].formation_from} -> "
                 f"{comparison.rows[0].formation_to}, paths in the VRB frame (o start, x goal)", fontsize=10)
    fig.tight_layout()
    paths.append(_save(fig, out_dir / f"transition_{comparison.index:02d}_paths.png"))
    plt.close(fig)

    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 3.4), sharey=True, squeeze=False)
    limits = show.clearance_m[:, None] + show.clearance_m[None, :]
    iu, ju = np.triu_indices(n, 1)
    for m, name in enumerate(methods):
        ax = axes[0, m]
        r = comparison.plans[name].local(t)
        d = np.linalg.norm(r[:, iu] - r[:, ju], axis=-1)  # (T, pairs)
        ax.plot(t, d, color="0.75", lw=0.8)
        ax.plot(t, d.min(axis=1), color=COLOURS[m % len(COLOURS)], lw=1.8, label="closest pair")
        ax.axhline(float(limits[iu, ju].max()), color="k", ls="--", lw=1.0, label="clearance s_i + s_j")
        ax.set_title(f"{name}: certified min {rows[name].min_separation_m:.3f} m", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylim(bottom=0.0, top=max(1e-3, float(np.percentile(d, 95))) * 1.1)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("pairwise distance (m)")
    axes[0, 0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    paths.append(_save(fig, out_dir / f"transition_{comparison.index:02d}_distance.png"))
    plt.close(fig)
    return paths
