"""Command line: ``vrbopt validate SPEC``, ``vrbopt solve SPEC --out DIR``,
``vrbopt compare SPEC --out DIR``, ``vrbopt export SPEC --format F --out DIR``,
``vrbopt simulate SPEC --out DIR`` and ``vrbopt report SPEC --out DIR``.

Exit codes: 0 every check passed; 2 bad input (nothing written); 3 solved, but a check failed
(outputs written, the first line says which); 1 a solver failed (nothing written).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .errors import SolverError, SpecError

EXIT_OK, EXIT_SOLVER, EXIT_BAD_INPUT, EXIT_CHECKS_FAILED = 0, 1, 2, 3


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vrbopt", description="Virtual-rigid-body formation flight design for quadrotor teams.")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("validate", help="check a show spec and report every problem")
    v.add_argument("spec", help="show spec (YAML)")
    s = sub.add_parser("solve", help="solve a show spec and write setpoints, VRB table, plan and diagnostics")
    s.add_argument("spec", help="show spec (YAML)")
    s.add_argument("--out", required=True, help="output folder (created if missing)")
    s.add_argument("--rate", type=float, default=None, metavar="HZ", help="setpoint sample rate (overrides output.rate_hz)")
    s.add_argument("--check-rate", type=float, default=None, metavar="HZ", help="actuator-check rate (overrides output.check_rate_hz)")
    s.add_argument("--no-timings", action="store_true", help="leave stage timings out of diagnostics.json (byte-identical reruns)")
    c = sub.add_parser("compare", help="plan every transition with each method and compare them")
    c.add_argument("spec", help="show spec (YAML)")
    c.add_argument("--out", required=True, help="output folder (created if missing)")
    c.add_argument("--methods", default="straight,vector_field,optimized",
                   help="comma-separated methods (default: straight,vector_field,optimized)")
    c.add_argument("--no-figures", action="store_true", help="write the tables only")
    m = sub.add_parser("simulate", help="fly the planned show in closed loop (SE(3) controller, disturbances)")
    m.add_argument("spec", help="show spec (YAML)")
    m.add_argument("--out", required=True, help="output folder (created if missing)")
    _simulation_options(m)
    r = sub.add_parser("report", help="figures and a summary page for a show (plan and closed-loop flight)")
    r.add_argument("spec", help="show spec (YAML)")
    r.add_argument("--out", required=True, help="output folder (created if missing)")
    _simulation_options(r)
    e = sub.add_parser("export", help="export a solved show for real vehicles (Crazyflie or Skybrush)")
    e.add_argument("spec", help="show spec (YAML); the show is solved first")
    e.add_argument("--format", required=True, choices=["crazyflie", "skybrush"])
    e.add_argument("--out", required=True, help="output folder (created if missing)")
    e.add_argument("--tolerance-m", type=float, default=0.01, help="Crazyflie: position fit tolerance (default 0.01 m)")
    e.add_argument("--yaw-tolerance-deg", type=float, default=1.0, help="Crazyflie: yaw fit tolerance (default 1 deg)")
    e.add_argument("--rate", type=float, default=4.0, metavar="HZ", help="Skybrush: sample rate (default 4 Hz)")
    return p


def _simulation_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--disturbances", choices=["none", "standard"], default="none",
                   help="start from no disturbance or the documented standard set (2 m/s wind with gusts, "
                        "10 %% mass and inertia error, 5 cm offsets, sensor noise)")
    p.add_argument("--wind", type=str, default=None, metavar="X,Y,Z", help="constant wind (m/s)")
    p.add_argument("--gust", type=float, default=None, metavar="STD", help="gust standard deviation (m/s)")
    p.add_argument("--mass-error", type=float, default=None, help="true mass / model mass - 1")
    p.add_argument("--inertia-error", type=float, default=None, help="true inertia / model inertia - 1")
    p.add_argument("--offset", type=float, default=None, metavar="M", help="initial position offset (m)")
    p.add_argument("--position-noise", type=float, default=None, metavar="M", help="position noise std (m)")
    p.add_argument("--attitude-noise", type=float, default=None, metavar="DEG", help="attitude noise std (deg)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--no-feedforward", action="store_true", help="no feed-forward of body rates and torques")
    p.add_argument("--control-rate", type=float, default=500.0, metavar="HZ")


def _simulation_settings(args):
    from dataclasses import replace

    from .simulate import Disturbances, SimulationSettings

    d = Disturbances.standard() if args.disturbances == "standard" else Disturbances()
    problems = []
    changes = {}
    if args.wind is not None:
        try:
            wind = tuple(float(x) for x in args.wind.split(","))
            assert len(wind) == 3 and all(np.isfinite(wind))
            changes["wind_mps"] = wind
            if d.drag_nspm == 0.0:
                changes["drag_nspm"] = -1.0  # wind acts through the preset's drag
        except (ValueError, AssertionError):
            problems.append(f"--wind: {args.wind!r} is not three finite numbers X,Y,Z")
    for flag, key, value, lo in (("--gust", "gust_std_mps", args.gust, 0.0), ("--mass-error", "mass_error", args.mass_error, -0.9),
                                 ("--inertia-error", "inertia_error", args.inertia_error, -0.9),
                                 ("--offset", "initial_offset_m", args.offset, 0.0),
                                 ("--position-noise", "position_noise_m", args.position_noise, 0.0),
                                 ("--attitude-noise", "attitude_noise_deg", args.attitude_noise, 0.0)):
        if value is None:
            continue
        if not (np.isfinite(value) and value >= lo):
            problems.append(f"{flag}: {value:g} must be a finite number >= {lo:g}")
        changes[key] = value
    if args.gust and d.drag_nspm == 0.0:
        changes.setdefault("drag_nspm", -1.0)
    if args.seed is not None:
        changes["seed"] = args.seed
    if not (10.0 <= args.control_rate <= 100000.0):
        problems.append(f"--control-rate: {args.control_rate:g} Hz must be between 10 and 100000")
    if problems:
        raise SpecError(problems)
    return SimulationSettings(control_rate_hz=args.control_rate, feedforward=not args.no_feedforward,
                              disturbances=replace(d, **changes))


def _simulate(args, show) -> int:
    import json

    from .export import write_atomic
    from .show import solve_show
    from .simulate import simulate, summary, tracking_csv

    try:
        settings = _simulation_settings(args)
        result = solve_show(show)
    except SpecError as exc:
        return _bad_input(exc.problems)
    except SolverError as exc:
        print(f"SOLVER FAILED: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    sim = simulate(result, settings)
    report = summary(sim, show)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "tracking.csv", tracking_csv(sim, show, show.rate_hz))
    write_atomic(out / "simulation.json", json.dumps(report, indent=2) + "\n")
    if args.command == "report":
        from .report import show_report

        show_report(result, sim, report, out)
    sep = report["closed_loop_min_separation"]
    lines = [("OK" if report["clearance_held"] else "CLEARANCE BROKEN") + f": {show.name}: closed loop at "
             f"{settings.control_rate_hz:g} Hz, feed-forward {'on' if settings.feedforward else 'off'}, "
             f"simulated in {report['wall_time_s']:.2f} s"]
    lines.append(f"closed-loop min separation {sep['distance_m']:.4f} m between {sep['pair'][0]} and {sep['pair'][1]} "
                 f"at t = {sep['time_s']:.3f} s (limit {sep['limit_m']:.3f} m)")
    for name, v in report["vehicles"].items():
        lines.append(f"{name}: position error rms {v['rms_position_error_m'] * 1e3:.3f} mm, max "
                     f"{v['max_position_error_m'] * 1e3:.3f} mm at {v['max_position_error_time_s']:.2f} s; "
                     f"attitude error max {v['max_attitude_error_deg']:.3f} deg; saturated {v['saturated_s']:.3f} s")
    for b in sep["breaches"]:
        lines.append(f"breach: {b['pair'][0]}-{b['pair'][1]} came to {b['distance_m']:.4f} m at t = {b['time_s']:.3f} s "
                     f"(limit {b['limit_m']:.3f} m)")
    print("\n".join(lines))
    return EXIT_OK if report["clearance_held"] else EXIT_CHECKS_FAILED


def _bad_input(problems: list[str]) -> int:
    print(f"invalid spec: {len(problems)} problem{'s' if len(problems) != 1 else ''}", file=sys.stderr)
    for line in problems:
        print(line, file=sys.stderr)
    return EXIT_BAD_INPUT


def _load(args) -> object:
    from dataclasses import replace

    from .spec import load_show

    show = load_show(args.spec)
    rate = getattr(args, "rate", None) if args.command == "solve" else None
    check_rate = getattr(args, "check_rate", None)
    problems = []
    for flag, value in (("--rate", rate), ("--check-rate", check_rate)):
        if value is not None and not (0 < value < 1e6):
            problems.append(f"{flag}: {value:g} Hz must be positive")
    if problems:
        raise SpecError(problems)
    if rate is not None:
        show = replace(show, rate_hz=rate, check_rate_hz=max(show.check_rate_hz, rate))
    if check_rate is not None:
        if check_rate < show.rate_hz:
            raise SpecError([f"--check-rate: {check_rate:g} Hz is below the setpoint rate {show.rate_hz:g} Hz"])
        show = replace(show, check_rate_hz=check_rate)
    return show


def _summary(result, elapsed_s: float) -> list[str]:
    d = result.diagnostics
    c = d.clearance
    show = result.show
    lines = []
    if d.passed:
        lines.append(f"OK: {show.name}: every check passed")
    else:
        kinds = sorted({v.quantity for v in c.violations + d.violations})
        lines.append(f"CHECKS FAILED: {show.name}: {len(c.violations) + len(d.violations)} violation(s) of {', '.join(kinds)}")
    lines.append(
        f"{show.n_vehicles} vehicles, {len(result.phases)} phases, {result.vrb.end - result.vrb.start:g} s, "
        f"{result.samples.t.size} samples at {show.rate_hz:g} Hz; checks at {show.check_rate_hz:g} Hz"
    )
    if show.n_vehicles > 1:
        lines.append(
            f"min separation {c.certified_m:.4f} m (certified) between {c.pair[0]} and {c.pair[1]} "
            f"at t = {c.time_s:.3f} s, limit {c.limit_m:.4f} m"
        )
    transitions = [st for key, st in d.solver_statuses.items() if key.startswith("phase")]
    if transitions:
        kinds = sorted({st.split(" (")[0] for st in transitions})
        lines.append(f"{len(transitions)} transitions: {'; '.join(kinds)}")
    worst = {}
    for qs in d.margins.values():
        for q, m in qs.items():
            if q not in worst or m.margin < worst[q].margin:
                worst[q] = m
    for q, m in worst.items():
        lines.append(f"worst {q}: {m.value:.4g} at t = {m.time_s:.3f} s (limit {m.limit:.4g}, margin {m.margin:.4g})")
    for v in (c.violations + d.violations)[:20]:
        lines.append("violation: " + v.message())
    extra = len(c.violations) + len(d.violations) - 20
    if extra > 0:
        lines.append(f"... and {extra} more violations (diagnostics.json lists them all)")
    for w in d.warnings:
        lines.append("warning: " + w)
    lines.append(f"solved in {sum(d.timings_s.values()):.3f} s ({elapsed_s:.3f} s with loading and writing)")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    t0 = time.perf_counter()
    try:
        show = _load(args)
    except SpecError as exc:
        return _bad_input(exc.problems)
    if args.command == "validate":
        print(f"OK: {args.spec}: {show.n_vehicles} vehicles, {len(show.formations)} formations, "
              f"{show.keyframe_times_s.size} keyframes, {len(show.phases)} phases")
        for w in show.warnings:
            print("warning: " + w)
        return EXIT_OK
    if args.command == "compare":
        return _compare(args, show)
    if args.command == "export":
        return _export(args, show)
    if args.command in ("simulate", "report"):
        return _simulate(args, show)
    from .export import write_outputs
    from .show import solve_show

    try:
        result = solve_show(show)
    except SolverError as exc:
        print(f"SOLVER FAILED: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    write_outputs(result, Path(args.out), timings=not args.no_timings)
    print("\n".join(_summary(result, time.perf_counter() - t0)))
    return EXIT_OK if result.diagnostics.passed else EXIT_CHECKS_FAILED


def _export(args, show) -> int:
    import json

    from .export import write_atomic
    from .show import solve_show

    problems = []
    for flag, value in (("--tolerance-m", args.tolerance_m), ("--yaw-tolerance-deg", args.yaw_tolerance_deg),
                        ("--rate", args.rate)):
        if not (0 < value < 1e6):
            problems.append(f"{flag}: {value:g} must be positive")
    if problems:
        return _bad_input(problems)
    try:
        result = solve_show(show)
    except SolverError as exc:
        print(f"SOLVER FAILED: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    out = Path(args.out)
    lines = []
    if not result.diagnostics.passed:
        lines.append(f"CHECKS FAILED: {show.name}: the show breaks its own checks (see vrbopt solve); exported anyway")
    if args.format == "crazyflie":
        from . import crazyflie

        reports = crazyflie.export(result, out, args.tolerance_m, args.yaw_tolerance_deg)
        write_atomic(out / "crazyflie_report.json", json.dumps(
            {"show": show.name, "tolerance_m": args.tolerance_m, "yaw_tolerance_deg": args.yaw_tolerance_deg,
             "memory_bytes": crazyflie.MEMORY_BYTES, "piece_bytes": crazyflie.PIECE_BYTES,
             "vehicles": [r.as_dict() for r in reports]}, indent=2) + "\n")
        lines.append(f"{'vehicle':12} {'pieces':>6} {'pos err mm':>10} {'yaw err deg':>11} {'bytes':>6}  memory")
        for r in reports:
            memory = "fits in 4096 bytes" if r.fits_memory else (
                f"needs {r.bytes} bytes: {len(r.uploads)} uploads starting at "
                + ", ".join(f"{u['start_s']:.2f} s" for u in r.uploads))
            lines.append(f"{r.vehicle:12} {r.pieces:6d} {r.max_position_error_m * 1e3:10.3f} "
                         f"{np.degrees(r.max_yaw_error_rad):11.4f} {r.bytes:6d}  {memory}")
    else:
        from . import skybrush

        report = skybrush.export(result, out / "skybrush.zip", args.rate)
        write_atomic(out / "skybrush_report.json", json.dumps({"show": show.name, **report}, indent=2) + "\n")
        lines.append(f"skybrush.zip: {report['drones']} drones, {report['samples']} samples at {report['rate_hz']:g} Hz")
        lines += ["warning: " + w for w in report["warnings"]]
    print("\n".join(lines))
    return EXIT_OK if result.diagnostics.passed else EXIT_CHECKS_FAILED


def _compare(args, show) -> int:
    import csv
    import io
    import json

    from .compare import METHOD_NAMES, compare_show, table
    from .export import write_atomic

    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    unknown = [m for m in methods if m not in METHOD_NAMES]
    if unknown or not methods:
        return _bad_input([f"--methods: unknown method {m!r} (use {', '.join(METHOD_NAMES)})" for m in unknown] or
                          ["--methods: name at least one method"])
    try:
        comparisons = compare_show(show, methods)
    except SolverError as exc:
        print(f"SOLVER FAILED: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    rows = [r.as_dict() for c in comparisons for r in c.rows]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if rows:
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        write_atomic(out / "comparison.csv", buf.getvalue())
    write_atomic(out / "comparison.json", json.dumps({"show": show.name, "rows": rows}, indent=2) + "\n")
    if not args.no_figures:
        from .report import transition_figures

        for c in comparisons:
            transition_figures(show, c, out)
    lines = table(comparisons)
    write_atomic(out / "comparison.txt", "\n".join(lines) + "\n")
    print(f"{show.name}: {len(comparisons)} transitions x {len(methods)} methods")
    print("\n".join(lines))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
