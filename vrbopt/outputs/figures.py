"""Figures and the report page (the only matplotlib importer, lazily). PNG files, rendered
off-screen (Agg), written through :func:`~vrbopt.outputs.files.write_atomic`."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..compare import TransitionComparison
from ..spec import Show
from .files import write_atomic

COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")


#: Vehicles named in a figure's legend; beyond, the legend says how many are drawn.
LEGEND_VEHICLES = 12


def _vehicle_legend(fig, n: int, ax=None) -> None:
    """The vehicles' colours by name (the first LEGEND_VEHICLES), below the panels."""
    handles, labels = (ax or fig.axes[0]).get_legend_handles_labels()
    if len(labels) < n:
        handles = handles + [fig.axes[0].plot([], [], color="none")[0]]
        labels = labels + [f"... {n} vehicles in all"]
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), fontsize=8, frameon=False)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return write_atomic(path, buf.getvalue())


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
    fig = plt.figure(figsize=(4.4 * len(methods), 5.2))
    for m, name in enumerate(methods):
        ax = fig.add_subplot(1, len(methods), m + 1, projection="3d")
        r = comparison.plans[name].local(t)
        for i in range(n):
            c = COLOURS[i % len(COLOURS)]
            ax.plot(r[:, i, 0], r[:, i, 1], r[:, i, 2], color=c, lw=1.4,
                    label=show.vehicle_names[i] if m == 0 and i < LEGEND_VEHICLES else None)
            ax.scatter(*comparison.start_local[i], color=c, marker="o", s=18)
            ax.scatter(*comparison.goal_local[i], color=c, marker="x", s=28)
        row = rows[name]
        sep = f"min sep {row.min_separation_m:.3f} m, " if n > 1 else ""
        ax.set_title(f"{name}\n{sep}snap {row.snap_integral_m2ps7:.3g}", fontsize=9)
        ax.set_xlabel("x_v (m)", fontsize=8)
        ax.set_ylabel("y_v (m)", fontsize=8)
        ax.set_zlabel("z_v (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1), zoom=0.85)  # zoomed out a little: the axis labels stay inside
    fig.suptitle(f"transition {comparison.index}: {comparison.rows[0].formation_from} -> "
                 f"{comparison.rows[0].formation_to}, paths in the VRB frame (o start, x goal)", fontsize=10)
    _vehicle_legend(fig, n)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.14, top=0.84, wspace=0.12)
    paths.append(_save(fig, out_dir / f"transition_{comparison.index:02d}_paths.png"))
    plt.close(fig)

    if n < 2:  # a lone vehicle has no pair to plot
        return paths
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


def show_report(result, sim, sim_summary: dict, out_dir: Path) -> list[Path]:
    """Figures of a solved and flown show, and ``report.md`` that links them."""
    plt = _pyplot()
    out_dir = Path(out_dir)
    return [_paths_figure(plt, result, out_dir), _separation_figure(plt, result, sim, out_dir),
            _actuators_figure(plt, result, out_dir), _tracking_figure(plt, result, sim, out_dir),
            _report_page(result, sim_summary, out_dir)]


def _paths_figure(plt, result, out_dir: Path) -> Path:
    """World paths with the formation drawn at mid-hold (the paper's Fig. 6 and 9)."""
    show, s = result.show, result.samples
    n = show.n_vehicles
    p = s.position[0]  # (T, N, 3)
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    for i in range(n):
        ax.plot(p[:, i, 0], p[:, i, 1], p[:, i, 2], color=COLOURS[i % len(COLOURS)], lw=0.9 if n < 10 else 0.4,
                label=show.vehicle_names[i] if i < LEGEND_VEHICLES else None)
    instants = [0.5 * (ph.phase.start_s + ph.phase.end_s) for ph in result.phases if ph.phase.kind == "hold"]
    for t_i in instants:
        k = int(np.argmin(np.abs(s.t - t_i)))
        q = p[k]
        if n <= 12:
            loop = np.vstack([q, q[:1]])
            ax.plot(loop[:, 0], loop[:, 1], loop[:, 2], color="m", lw=1.4)
        ax.scatter(q[:, 0], q[:, 1], q[:, 2], color="m", s=10)
    lo, hi = p.reshape(-1, 3).min(axis=0), p.reshape(-1, 3).max(axis=0)
    c, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) + 0.1
    z0 = max(0.0, c[2] - half) if lo[2] >= 0.0 else c[2] - half  # the ground at the bottom, same scale
    ax.set_xlim(c[0] - half, c[0] + half), ax.set_ylim(c[1] - half, c[1] + half), ax.set_zlim(z0, z0 + 2 * half)
    ax.set_box_aspect((1, 1, 1), zoom=0.9)  # one metre is as long on every axis
    ax.set_xlabel("x (m)"), ax.set_ylabel("y (m)"), ax.set_zlabel("z (m)")
    ax.set_title(f"{show.name}: planned paths, formations (magenta) at mid-hold", fontsize=10)
    _vehicle_legend(fig, n, ax)
    fig.subplots_adjust(left=0.0, right=0.98, bottom=0.06, top=0.93)
    path = _save(fig, out_dir / "paths.png")
    plt.close(fig)
    return path


def _separation_figure(plt, result, sim, out_dir: Path) -> Path:
    """Closest pair over time, planned and flown, against the clearance."""
    show, s = result.show, result.samples
    n = show.n_vehicles
    p = s.position[0]
    fig, ax = plt.subplots(figsize=(9, 3.4))
    limit = float(np.max(show.clearance_m[:, None] + show.clearance_m[None, :])) if n > 1 else 0.0
    if n > 1:
        def closest(pos, times):
            return np.array([cKDTree(pos[k]).query(pos[k], k=2)[0][:, 1].min() for k in range(times.size)])

        stride = max(1, int(round(sim.settings.control_rate_hz / show.rate_hz)))
        ax.plot(s.t, closest(p, s.t), color=COLOURS[0], lw=1.4, label="planned")
        ax.plot(sim.t[::stride], closest(sim.position[::stride], sim.t[::stride]), color=COLOURS[1], lw=1.0, ls="--",
                label="closed loop")
        ax.axhline(limit, color="k", ls=":", lw=1.0, label="clearance s_i + s_j")
        for ph in result.phases:
            if ph.phase.kind == "transition":
                ax.axvspan(ph.phase.start_s, ph.phase.end_s, color="0.9", zorder=0)
        ax.legend(fontsize=8)
    ax.set_xlabel("t (s)"), ax.set_ylabel("closest pair (m)")
    ax.set_title("minimum pairwise distance (transitions shaded)", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = _save(fig, out_dir / "separation.png")
    plt.close(fig)
    return path


def _actuators_figure(plt, result, out_dir: Path) -> Path:
    """Rotor forces, tilt and body rate of the feed-forward against the vehicle's limits."""
    show, s = result.show, result.samples
    st, veh = s.state, show.vehicle
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    axes[0].fill_between(s.t, st.rotor_force_n.min(axis=(1, 2)), st.rotor_force_n.max(axis=(1, 2)), color=COLOURS[0], alpha=0.5,
                         label="rotor forces, all vehicles")
    axes[0].axhline(veh.rotor_force_max_n, color="r", ls="--", lw=1, label="limits")
    axes[0].axhline(veh.rotor_force_min_n, color="r", ls="--", lw=1)
    axes[0].set_ylabel("rotor force (N)")
    axes[1].plot(s.t, np.degrees(st.tilt_rad.max(axis=1)), color=COLOURS[2])
    axes[1].axhline(np.degrees(veh.max_tilt_rad), color="r", ls="--", lw=1)
    axes[1].set_ylabel("max tilt (deg)")
    axes[2].plot(s.t, np.degrees(np.linalg.norm(st.body_rate_radps, axis=-1).max(axis=1)), color=COLOURS[3])
    axes[2].axhline(np.degrees(veh.max_body_rate_radps), color="r", ls="--", lw=1)
    axes[2].set_ylabel("max body rate (deg/s)")
    axes[2].set_xlabel("t (s)")
    axes[0].legend(fontsize=8, loc="upper right")
    for a in axes:
        a.grid(alpha=0.3)
    axes[0].set_title("feed-forward against the vehicle's limits (dashed)", fontsize=10)
    fig.tight_layout()
    path = _save(fig, out_dir / "actuators.png")
    plt.close(fig)
    return path


def _tracking_figure(plt, result, sim, out_dir: Path) -> Path:
    """Closed-loop position and attitude errors."""
    names = list(result.show.vehicle_names)
    n = len(names)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    err = sim.position_error_m
    for i in range(min(n, 8)):
        axes[0].plot(sim.t, err[:, i] * 1e3, color=COLOURS[i % len(COLOURS)], lw=0.8, label=names[i])
        axes[1].plot(sim.t, np.degrees(sim.attitude_error_rad[:, i]), color=COLOURS[i % len(COLOURS)], lw=0.8)
    if n > 8:
        axes[0].plot(sim.t, err.max(axis=1) * 1e3, color="k", lw=1.0, label="worst vehicle")
    axes[0].set_ylabel("position error (mm)")
    axes[1].set_ylabel("attitude error (deg)")
    axes[1].set_xlabel("t (s)")
    axes[0].legend(fontsize=7, ncol=4)
    d = sim.settings.disturbances
    axes[0].set_title(f"closed loop at {sim.settings.control_rate_hz:g} Hz, feed-forward "
                      f"{'on' if sim.settings.feedforward else 'off'}; wind {d.wind_mps} m/s, gusts {d.gust_std_mps} m/s, "
                      f"mass error {d.mass_error:+.0%}, offsets {d.initial_offset_m} m", fontsize=9)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    path = _save(fig, out_dir / "tracking.png")
    plt.close(fig)
    return path


def _report_page(result, sim_summary: dict, out_dir: Path) -> Path:
    """``report.md``: the verdicts in two sentences and the figures."""
    show = result.show
    n, veh = show.n_vehicles, show.vehicle
    diag = result.diagnostics
    c = diag.clearance
    sep = sim_summary["closed_loop_min_separation"]
    errors = [v["max_position_error_m"] for v in sim_summary["vehicles"].values()]
    worst = "diverged" if None in errors else f"worst position error {max(errors) * 1e3:.2f} mm"
    if n > 1:
        plan = (f"smallest clearance margin {c.margin_m:.4f} m ({c.pair[0]}-{c.pair[1]} {c.certified_m:.4f} m apart at "
                f"{c.time_s:.2f} s, limit {c.limit_m:.3f} m)")
        flown = (f"minimum separation {sep['distance_m']:.4f} m ({sep['pair'][0]}-{sep['pair'][1]} at "
                 f"{sep['time_s']:.2f} s), clearance {'held' if sim_summary['clearance_held'] else 'BROKEN'}; "
                 if sep["distance_m"] is not None else "")
    else:
        plan, flown = "a single vehicle", ""
    lines = [
        f"# {show.name}",
        "",
        f"{n} vehicles ({veh.name}), {result.vrb.end - result.vrb.start:g} s, {len(result.phases)} phases. "
        f"Plan: {'every check passed' if diag.passed else 'CHECKS FAILED'}; {plan}.",
        "",
        f"Closed loop: {'OK' if sim_summary['passed'] else 'FAILED'}; {flown}{worst}.",
        "",
        "| figure | shows |",
        "| --- | --- |",
        "| [paths.png](paths.png) | planned world paths with the formation drawn at mid-hold |",
        "| [separation.png](separation.png) | closest pair over time, planned and flown, against the clearance |",
        "| [actuators.png](actuators.png) | rotor forces, tilt and body rate of the feed-forward against the limits |",
        "| [tracking.png](tracking.png) | closed-loop position and attitude errors |",
        "",
        "![paths](paths.png)",
        "",
        "![separation](separation.png)",
        "",
        "![actuators](actuators.png)",
        "",
        "![tracking](tracking.png)",
        "",
    ]
    return write_atomic(out_dir / "report.md", "\n".join(lines))
