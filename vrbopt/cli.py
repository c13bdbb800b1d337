"""Command line: ``vrbopt validate | solve | retime | compare | export | simulate | report | view``.

This module parses arguments, calls the library and maps outcomes to exit codes: 0 every check
passed; 2 bad input (a spec or an option; one line per problem, nothing written); 3 solved, but a
check failed (outputs written, the first line says which); 1 a solver failed (nothing written).
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import shutil
import sys
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from . import progress as progress_settings
from .compare import compare_show, table
from .entry import exit_code
from .errors import ExecutionError, InputError, SolverError, UsageError
from .executor import Serial, available_memory, make_executor, worker_count
from .outputs import write_atomic, write_outputs
from .outputs.columns import SETPOINT_COLUMNS, part_rows
from .outputs.figures import show_report, transition_figures
from .outputs.files import MANIFEST, OutputFolder, check_free_space, check_output_path, verify_folder
from .outputs.formats import FORMATS
from .outputs.parquet import require_pyarrow
from .outputs.player import is_player, player_html, read_view
from .outputs.summary import simulation_summary, solve_summary
from .outputs.tables import is_big, json_text, tracking_csv, warm_worker
from .pipeline import COMPILED_CHECK_SAMPLES, in_local_frame, solve_show
from .retime import Search, retime, retime_dict, retime_summary, spec_name, table_rows
from .sim import Disturbances, SimulationSettings, simulate, summary
from .spec import (
    MAX_OUTPUT_ROWS,
    MAX_RATE_HZ,
    SETPOINT_ROW_BYTES,
    load_show,
    output_rows,
    phase_sampling,
    read_spec_text,
)
from .transitions import method_names

EXIT_OK, EXIT_SOLVER, EXIT_BAD_INPUT, EXIT_CHECKS_FAILED = 0, 1, 2, 3
#: Check samples x vehicles from which the local workers are started ahead (a few seconds of work).
PARALLEL_SAMPLES = 1e6
#: Most local worker processes (each holds a copy of the plan's pieces for its task).
MAX_WORKERS = 256


EPILOG = """exit codes:
  0  every check passed
  1  a solver or the machinery failed (nothing written)
  2  bad input: a spec or an option, one line per problem naming its place (nothing written)
  3  solved, but a check failed (outputs written; the first line says which)
  130, 143  interrupted by SIGINT or SIGTERM (nothing published)

example:
  vrbopt solve problems/paper_airshow.yaml --out out/paper_airshow
"""


def _epilog(example: str) -> str:
    """A command's --help footer: the exit codes and one example."""
    return EPILOG.split("example:")[0] + "example:\n  " + example + "\n"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vrbopt", description="Virtual-rigid-body formation flight design for quadrotor teams.",
                                epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    quiet = argparse.ArgumentParser(add_help=False)
    quiet.add_argument("--quiet", action="store_true", help="no progress on stderr (shown only on a terminal anyway)")
    run = argparse.ArgumentParser(add_help=False)
    run.add_argument("--workers", type=int, default=None, metavar="N",
                     help="local worker processes for transitions, checks and tables (default: one per core; "
                          "1: this process only); the result is the same whatever N")
    run.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="run that work on a Dask distributed cluster (e.g. tcp://host:8786; needs vrbopt[cluster])")
    outp = argparse.ArgumentParser(add_help=False)
    outp.add_argument("--out", required=True, metavar="DIR",
                      help="output folder: created, or replaced when it holds an earlier vrbopt result (its "
                           "manifest lists every file); any other content is refused (exit 2) unless --force")
    outp.add_argument("--force", action="store_true",
                      help="replace the output folder even if it holds files vrbopt did not write (they are deleted)")
    v = sub.add_parser("validate", epilog=_epilog("vrbopt validate problems/paper_airshow.yaml"), formatter_class=argparse.RawDescriptionHelpFormatter, parents=[quiet], help="check a show spec and report every problem")
    v.add_argument("spec", help="show spec (YAML)")
    solving = argparse.ArgumentParser(add_help=False)
    solving.add_argument("spec", help="show spec (YAML)")
    solving.add_argument("--rate", type=float, default=None, metavar="HZ", help="setpoint sample rate (overrides output.rate_hz)")
    solving.add_argument("--check-rate", type=float, default=None, metavar="HZ", help="actuator-check rate (overrides output.check_rate_hz)")
    solving.add_argument("--no-timings", action="store_true", help="leave stage timings out of diagnostics.json (byte-identical reruns)")
    solving.add_argument("--html", action="store_true", help="also write player.html, the 3-D player (see vrbopt view)")
    solving.add_argument("--table-format", choices=["csv", "parquet"], default="csv",
                         help="setpoints and VRB tables as CSV (default) or Parquet (float64, fast for big shows; "
                              "needs vrbopt[parquet])")
    solving.add_argument("--fastest", action="store_true",
                         help="retime to the shortest timing that passes (shrinking where the show has slack), "
                              "pinned keyframes kept")
    s = sub.add_parser("solve", epilog=_epilog("vrbopt solve problems/paper_airshow.yaml --out out/paper_airshow"), formatter_class=argparse.RawDescriptionHelpFormatter, parents=[quiet, outp, run, solving], help="solve a show spec and write setpoints, VRB table, plan and diagnostics")
    s.add_argument("--retime", action="store_true", help="when a check fails, retime the show as vrbopt retime does")
    sub.add_parser("retime", epilog=_epilog("vrbopt retime problems/paper_airshow.yaml --fastest --out out/fastest"),
                   formatter_class=argparse.RawDescriptionHelpFormatter, parents=[quiet, outp, run, solving],
                   help="the smallest stretch of the durations that passes every check (or with --fastest the "
                        "shortest timing): the retimed spec, its solve and a table of old -> new times")
    c = sub.add_parser("compare", epilog=_epilog("vrbopt compare problems/paper_airshow.yaml --out out/compare"), formatter_class=argparse.RawDescriptionHelpFormatter, parents=[quiet, outp], help="plan every transition with each method and compare them")
    c.add_argument("spec", help="show spec (YAML)")
    c.add_argument("--methods", default=",".join(method_names()),
                   help=f"comma-separated methods, of: {', '.join(method_names())} (default: all)")
    c.add_argument("--no-figures", action="store_true", help="write the tables only")
    c.add_argument("--html", action="store_true",
                   help="also write player_METHOD.html: the whole show flown with each method, in the 3-D player")
    w = sub.add_parser("view", epilog=_epilog("vrbopt view out/paper_airshow"), formatter_class=argparse.RawDescriptionHelpFormatter,
                       parents=[quiet], help="a self-contained 3-D player (one HTML file) of a folder of vrbopt solve")
    w.add_argument("folder", help="a result folder of vrbopt solve")
    w.add_argument("--html", default=None, metavar="FILE",
                   help="write the player to FILE (outside the folder; an existing file only if it is a vrbopt "
                        "player, or with --force); default: player.html added to the folder, republished whole")
    w.add_argument("--force", action="store_true", help="overwrite FILE even if vrbopt did not write it")
    m = sub.add_parser("simulate", epilog=_epilog("vrbopt simulate problems/paper_airshow.yaml --out out/flight --disturbances standard"), formatter_class=argparse.RawDescriptionHelpFormatter, parents=[quiet, outp, run], help="fly the planned show in closed loop (SE(3) controller, disturbances)")
    m.add_argument("spec", help="show spec (YAML)")
    _simulation_options(m)
    r = sub.add_parser("report", epilog=_epilog("vrbopt report problems/paper_airshow.yaml --out out/report"), formatter_class=argparse.RawDescriptionHelpFormatter, parents=[quiet, outp, run], help="figures and a summary page for a show (plan and closed-loop flight)")
    r.add_argument("spec", help="show spec (YAML)")
    _simulation_options(r)
    e = sub.add_parser("export", epilog=_epilog("vrbopt export problems/paper_airshow.yaml --format crazyflie --out out/crazyflie"), formatter_class=argparse.RawDescriptionHelpFormatter, parents=[quiet, outp, run], help="export a solved show for real vehicles (Crazyflie or Skybrush)")
    e.add_argument("spec", help="show spec (YAML); the show is solved first")
    e.add_argument("--format", required=True, choices=list(FORMATS),
                   help="; ".join(f"{f.name}: {f.summary}" for f in FORMATS.values()))
    e.add_argument("--html", action="store_true",
                   help="also write player.html, the 3-D player of the exported plan (see vrbopt view)")
    e.add_argument("--tolerance-m", type=float, default=None,
                   help="position fit tolerance of the exported trajectories (default: a quarter of the plan's "
                        "smallest clearance margin, at most 0.01 m)")
    e.add_argument("--yaw-tolerance-deg", type=float, default=1.0,
                   help="yaw fit tolerance of the exported pieces or segments, every format (default 1 deg)")
    e.add_argument("--local-origin", action="store_true",
                   help="export relative to the VRB's start (x, y): float32 keeps its resolution far from the origin")
    seen = {"--tolerance-m", "--yaw-tolerance-deg", "--local-origin"}
    for fmt in FORMATS.values():  # each format's own options, once each
        for option in fmt.options:
            if option.flag not in seen:
                seen.add(option.flag)
                e.add_argument(option.flag, **option.kwargs)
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
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the gusts and sensor noise (0..2^32-1; the same seed flies the same flight)")
    p.add_argument("--no-feedforward", action="store_true", help="no feed-forward of body rates and torques")
    p.add_argument("--control-rate", type=float, default=500.0, metavar="HZ",
                   help="controller and integration rate of the closed loop (default 500 Hz; 10..100000)")


#: Documented ranges of the closed loop's disturbance options: (flag, field, argument, low, high).
SIMULATION_RANGES = (
    ("--gust", "gust_std_mps", "gust", 0.0, 10.0),
    ("--mass-error", "mass_error", "mass_error", -0.5, 1.0),
    ("--inertia-error", "inertia_error", "inertia_error", -0.5, 1.0),
    ("--offset", "initial_offset_m", "offset", 0.0, 1.0),
    ("--position-noise", "position_noise_m", "position_noise", 0.0, 0.5),
    ("--attitude-noise", "attitude_noise_deg", "attitude_noise", 0.0, 10.0),
)
#: Largest wind speed component accepted (m/s).
MAX_WIND_MPS = 30.0


def _wind(text: str) -> tuple[float, float, float] | None:
    """Three finite numbers X,Y,Z, or None."""
    try:
        wind = tuple(float(x) for x in text.split(","))
    except ValueError:
        return None
    ok = len(wind) == 3 and all(np.isfinite(wind)) and max(abs(w) for w in wind) <= MAX_WIND_MPS
    return wind if ok else None  # type: ignore[return-value]


def _simulation_settings(args):
    """SimulationSettings from the flags; every bad flag is a UsageError line naming it."""
    d = Disturbances.standard() if args.disturbances == "standard" else Disturbances()
    problems, changes = [], {}
    if args.wind is not None:
        wind = _wind(args.wind)
        if wind is None:
            problems.append(f"--wind: {args.wind!r} is not three numbers X,Y,Z of at most {MAX_WIND_MPS:g} m/s")
        else:
            changes["wind_mps"] = wind
    for flag, key, value, lo, hi in SIMULATION_RANGES:
        value = getattr(args, value)
        if value is None:
            continue
        if not (np.isfinite(value) and lo <= value <= hi):
            problems.append(f"{flag}: {value:g} must be in {lo:g}..{hi:g}")
        changes[key] = value
    if (args.wind is not None or args.gust) and d.drag_nspm == 0.0:
        changes["drag_nspm"] = None  # wind acts through the vehicle's drag
    if args.seed is not None:
        if not 0 <= args.seed < 2**32:
            problems.append(f"--seed: {args.seed} must be in 0..{2**32 - 1}")
        changes["seed"] = args.seed
    if not (10.0 <= args.control_rate <= 100000.0):
        problems.append(f"--control-rate: {args.control_rate:g} Hz must be between 10 and 100000")
    if problems:
        raise UsageError(problems)
    return SimulationSettings(control_rate_hz=args.control_rate, feedforward=not args.no_feedforward,
                              disturbances=replace(d, **changes))


def _load(args):
    """The show, with the rate flags applied."""
    show = load_show(args.spec)
    rate = getattr(args, "rate", None) if args.command in ("solve", "retime") else None
    check_rate = getattr(args, "check_rate", None)
    problems = [f"{flag}: {value:g} Hz must be in (0, {cap:g}]" for flag, value, cap in
                (("--rate", rate, MAX_RATE_HZ), ("--check-rate", check_rate, 100_000.0))
                if value is not None and not (0 < value <= cap)]
    if problems:
        raise UsageError(problems)
    show = _with_rates(args, show)
    if args.command != "validate":
        check_memory(show)
    if args.command in ("solve", "retime") and args.table_format == "csv":
        # the table, and (a table of several parts) one part twice while the kernel copies it
        # from a worker's file
        rows, part = output_rows(show), part_rows(show.n_vehicles)
        check_free_space("--out", args.out, (rows + (part if rows > part else 0)) * SETPOINT_ROW_BYTES)
        if rows * SETPOINT_ROW_BYTES > BIG_TABLE_BYTES:
            print(big_table_warning(show, rows), file=sys.stderr)
    return show


def _with_rates(args, show):
    """``show`` with the rate flags applied (also every retimed show of a search)."""
    rate = getattr(args, "rate", None) if args.command in ("solve", "retime") else None
    check_rate = getattr(args, "check_rate", None)
    if rate is not None:
        if problems := phase_sampling(show.phases, rate, "--rate"):
            raise UsageError(problems)
        show = replace(show, rate_hz=rate, check_rate_hz=max(show.check_rate_hz, rate))
    if check_rate is not None:
        if check_rate < show.rate_hz:
            raise UsageError([f"--check-rate: {check_rate:g} Hz is below the setpoint rate {show.rate_hz:g} Hz"])
        show = replace(show, check_rate_hz=check_rate)
    if (rows := output_rows(show)) > MAX_OUTPUT_ROWS:
        raise UsageError([f"--rate: {show.rate_hz:g} Hz gives {rows:.3g} setpoint rows, more than the "
                          f"{MAX_OUTPUT_ROWS:g} supported: lower the rate"])
    return show


#: Bytes a solve holds per vehicle besides the slot assignment (plan, checks, certificates, the
#: JSON files), and per entry of the assignment's N x N costs (float64, and its slack).
SOLVE_BYTES_PER_VEHICLE, ASSIGNMENT_BYTES_PER_ENTRY = 250e3, 9.0


def solve_memory(show) -> tuple[float, float]:
    """(bytes a solve of ``show`` needs, of which the slot assignment's), estimated from the
    record-size shows measured (docs/command-line.md, Limits)."""
    n = show.n_vehicles
    optimal = any(p.kind == "transition" and p.assignment in (None, "optimal") for p in show.phases)
    assign = ASSIGNMENT_BYTES_PER_ENTRY * n * n if optimal else 0.0
    return SOLVE_BYTES_PER_VEHICLE * n + assign, assign


def check_memory(show) -> None:
    """Refuse (exit 2) a show whose solve would need more memory than is available here."""
    need, assign = solve_memory(show)
    free = available_memory()
    if free is not None and need > free:
        raise UsageError([f"team: {show.n_vehicles} vehicles need about {need / 1e9:.3g} GB to solve (the slot "
                          f"assignment's costs {assign / 1e9:.3g} GB of it), more than the {free / 1e9:.3g} GB "
                          "available here: a smaller team, or a machine with more memory"])


#: A CSV setpoint table expected past this size (bytes) is announced on stderr before the solve.
BIG_TABLE_BYTES = 1e9


def big_table_warning(show, rows: int) -> str:
    """One line: the CSV table's expected size, Parquet's at most, and a rate that stays under
    :data:`BIG_TABLE_BYTES`."""
    size = rows * SETPOINT_ROW_BYTES
    values = len(SETPOINT_COLUMNS) - 1  # the vehicle's name is a dictionary code
    parquet = rows * values * 8
    rate = show.rate_hz * BIG_TABLE_BYTES / size
    nice = next((r for r in (100, 50, 25, 20, 10, 5, 2, 1, 0.5, 0.2, 0.1) if r <= rate), None)
    lower = f"; --rate {nice:g} Hz keeps it under {BIG_TABLE_BYTES / 1e9:g} GB" if nice else ""
    return (f"warning: setpoints.csv will be about {size / 1e9:.3g} GB ({rows:.3g} rows of about "
            f"{SETPOINT_ROW_BYTES} bytes); --table-format parquet writes the same values in at most "
            f"{parquet / 1e9:.3g} GB (float64, before its zstd compression){lower}")


def _verdict(passed: bool) -> int:
    return EXIT_OK if passed else EXIT_CHECKS_FAILED


def _validate(args, show, t0: float) -> int:
    print(f"OK: {args.spec}: {show.n_vehicles} vehicles, {len(show.formations)} formations, "
          f"{show.keyframe_times_s.size} keyframes, {len(show.phases)} phases")
    for w in show.warnings:
        print("warning: " + w)
    return EXIT_OK


def _solve(args, show, t0: float) -> int:
    if args.table_format == "parquet":
        require_pyarrow()  # before the work, not after it
    if args.command == "retime" or args.retime or args.fastest:
        return _retime(args, t0)
    result = solve_show(show, executor=args.executor)
    with OutputFolder(args.out, args.force) as out:
        write_outputs(result, out.path, timings=not args.no_timings, executor=args.executor,
                      table_format=args.table_format)
        if args.html:  # read back from what was written: the player shows the files
            write_atomic(out.path / PLAYER_FILE, player_html(read_view(out.path)))
    print("\n".join(solve_summary(result, time.perf_counter() - t0)))
    return _verdict(result.diagnostics.passed)


def _retime(args, t0: float) -> int:
    """vrbopt retime (and solve --retime): search, then write the chosen trial like a solve, with
    the retimed spec, retime.csv (old -> new times) and retime.json (the search)."""
    search = Search(read_spec_text(args.spec), args.spec, partial(_with_rates, args), args.executor)
    found = retime(search, fastest=args.fastest)
    result = found.chosen.result
    with OutputFolder(args.out, args.force) as out:
        write_outputs(result, out.path, timings=not args.no_timings, executor=args.executor,
                      table_format=args.table_format)
        write_atomic(out.path / spec_name(args.spec), found.chosen.text)
        text = io.StringIO()
        csv.writer(text, lineterminator="\n").writerows([("field", "old", "new", "factor")] + table_rows(search.data, found))
        write_atomic(out.path / "retime.csv", text.getvalue())
        write_atomic(out.path / "retime.json", json_text(retime_dict(found, args.fastest)))
        if args.html:
            write_atomic(out.path / PLAYER_FILE, player_html(read_view(out.path)))
    lines = retime_summary(found, args.fastest) + solve_summary(result, time.perf_counter() - t0)
    print("\n".join(lines))
    return _verdict(found.passed)


#: Bytes the closed loop holds per control step and vehicle (plan feed-forward and flown states;
#: 1.2 kB measured on the paper show at 1 kHz).
SIMULATION_BYTES_PER_STEP = 1500
#: Most memory a closed-loop run may take (bytes), and most control steps (each a few hundred
#: microseconds of Python: a million is minutes).
MAX_SIMULATION_BYTES, MAX_SIMULATION_STEPS = 8e9, 1_000_000


def _simulate(args, show, t0: float) -> int:
    settings = _simulation_settings(args)
    span = float(show.keyframe_times_s[-1] - show.keyframe_times_s[0])
    steps = span * settings.control_rate_hz + 1
    need = steps * show.n_vehicles * SIMULATION_BYTES_PER_STEP
    if steps > MAX_SIMULATION_STEPS:
        raise UsageError([f"--control-rate: {settings.control_rate_hz:g} Hz x {span:g} s is {steps:.3g} control steps, "
                          f"more than the {MAX_SIMULATION_STEPS:g} allowed: lower the control rate"])
    if need > MAX_SIMULATION_BYTES:
        raise UsageError([f"--control-rate: {settings.control_rate_hz:g} Hz x {span:g} s x {show.n_vehicles} vehicles "
                          f"needs about {need / 1e9:.3g} GB, more than the {MAX_SIMULATION_BYTES / 1e9:g} GB allowed: "
                          "lower the control rate or simulate a part of the show"])
    result = solve_show(show, keep_check_samples=settings.control_rate_hz == show.check_rate_hz, executor=args.executor)
    sim = simulate(result, settings)
    report = summary(sim, show)
    with OutputFolder(args.out, args.force) as folder:
        out = folder.path
        write_atomic(out / "tracking.csv", tracking_csv(sim, show.vehicle_names, show.rate_hz))
        write_atomic(out / "simulation.json", json_text(report))
        if args.command == "report":
            show_report(result, sim, report, out)
    print("\n".join(simulation_summary(show.name, settings, report)))
    return _verdict(report["passed"])


def _export(args, show, t0: float) -> int:
    fmt = FORMATS[args.format]
    problems = [f"{flag}: {value:g} must be in {lo:g}..{hi:g}" for flag, value, lo, hi in
                (("--tolerance-m", args.tolerance_m, 1e-6, 1.0), ("--yaw-tolerance-deg", args.yaw_tolerance_deg, 1e-6, 90.0))
                if value is not None and not (lo <= value <= hi)]
    for option in fmt.options:
        problems += option.problems(getattr(args, option.flag.lstrip("-").replace("-", "_"), None))
    if problems:
        raise UsageError(problems)
    result = solve_show(show, executor=args.executor)
    lines, broken = [], []  # broken: why the export fails, joined into its first line
    if args.local_origin:
        result, offset = in_local_frame(result)
        lines.append(f"local frame: every exported position is relative to ({offset[0]:.3f}, {offset[1]:.3f}, 0) m "
                     "(the VRB's start); add it back to place the show")
    x = fmt.export(result, args.tolerance_m, args.yaw_tolerance_deg, args)
    with OutputFolder(args.out, args.force) as folder:
        for name, data in x.files.items():
            write_atomic(folder.path / name, data)
        write_atomic(folder.path / x.report_name, json_text(x.report))
        if args.html:
            write_atomic(folder.path / PLAYER_FILE, _player_of(result, folder, args.executor))
    if x.flown_violations:
        broken.append(f"the {x.flown} break the plan's checks: "
                      + ", ".join(sorted({v.quantity for v in x.flown_violations})))
    return _export_verdict(show.name, x.what, result, broken, lines + x.lines)


def _export_verdict(name: str, what: str, result, broken: list[str], lines: list[str]) -> int:
    """Print the export's verdict line, then ``lines``; the exit code of the plan and the flown export."""
    if not result.diagnostics.passed:
        broken.append("the show breaks its own checks (see vrbopt solve)")
    head = (f"CHECKS FAILED: {name}: " + "; ".join(broken) + "; exported anyway" if broken
            else f"OK: {name}: the plan and the exported {what} pass every check")
    print("\n".join([head, *lines]))
    return _verdict(not broken)


def _compare(args, show, t0: float) -> int:
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    unknown = [m for m in methods if m not in method_names()]
    if unknown or not methods:
        raise UsageError([f"--methods: unknown method {m!r} (use {', '.join(method_names())})" for m in unknown] or
                         ["--methods: name at least one method"])
    comparisons = compare_show(show, methods)
    rows = [r.as_dict() for c in comparisons for r in c.rows]
    lines = table(comparisons)
    with OutputFolder(args.out, args.force) as folder:
        out = folder.path
        if rows:
            buf = io.StringIO()
            writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
            write_atomic(out / "comparison.csv", buf.getvalue())
        write_atomic(out / "comparison.json", json_text({"show": show.name, "rows": rows}))
        if not args.no_figures:
            for c in comparisons:
                transition_figures(show, c, out)
        write_atomic(out / "comparison.txt", "\n".join(lines) + "\n")
        if args.html:
            for method in methods:  # every transition flown with it, solved and checked like the spec
                flown = replace(show, phases=tuple(replace(p, method=method) if p.kind == "transition" else p
                                                   for p in show.phases))
                write_atomic(out / f"player_{method}.html", _player_of(solve_show(flown), folder))
    # the verdict is the flown method's: the one the spec names for each transition
    flown = [r for c in comparisons for r in c.rows if r.method == show.phases[c.index].method]
    broken = [r for r in flown if not r.feasible or r.outcome in ("failed", "stalled")]
    head = f"{show.name}: {len(comparisons)} transitions x {len(methods)} methods"
    if broken:
        print("CHECKS FAILED: " + head + "; the spec's method breaks a limit or fails on transition(s) "
              + ", ".join(f"{r.transition} ({r.method}: {r.outcome})" for r in broken))
    else:
        print(("OK: " if flown else "") + head)
    print("\n".join(lines))
    return EXIT_CHECKS_FAILED if broken else EXIT_OK


PLAYER_FILE = "player.html"


def _player_of(result, folder: OutputFolder, executor: Serial | None = None) -> str:
    """The player's page of a result that is not published as tables: they are written beside
    the result in the folder's staging area (never published), read back as ``view`` reads a
    folder, and removed."""
    tables = folder.path.parent / "player-tables"
    try:
        write_outputs(result, tables, executor=executor)
        return player_html(read_view(tables))
    finally:
        shutil.rmtree(tables, ignore_errors=True)


def _view(args) -> int:
    folder = Path(os.path.realpath(Path(args.folder).expanduser()))
    if not folder.is_dir():
        raise UsageError([f"{args.folder}: not a folder"])
    if problems := verify_folder(folder):
        raise UsageError([f"{args.folder}: {p} (not an intact result of vrbopt solve)" for p in problems])
    html = player_html(read_view(folder))
    if args.html is not None:
        target = Path(os.path.realpath(Path(args.html).expanduser()))
        if folder == target.parent or folder in target.parents:
            raise UsageError([f"--html: {args.html}: inside the result folder, which its manifest would not list; "
                              "leave --html out to add player.html to the folder"])
        if target.is_dir():
            raise UsageError([f"--html: {args.html}: is a folder"])
        if target.exists() and not args.force and not is_player(target):
            raise UsageError([f"--html: {args.html}: exists and is not a vrbopt player (--force overwrites it)"])
        if not os.access(target.parent, os.W_OK | os.X_OK):
            raise UsageError([f"--html: {args.html}: {target.parent} is not writable"])
        write_atomic(target, html)
    else:
        target = check_output_path("view", args.folder) / PLAYER_FILE
        with OutputFolder(folder) as out:  # the same files (linked, not copied) and the player
            for entry in os.scandir(folder):
                if entry.is_file(follow_symlinks=False) and entry.name not in (MANIFEST, PLAYER_FILE):
                    os.link(entry.path, out.path / entry.name)
            write_atomic(out.path / PLAYER_FILE, html)
    print(f"player: {target} ({len(html) / 1e6:.3g} MB); open it in a browser")
    return EXIT_OK


COMMANDS = {"validate": _validate, "solve": _solve, "retime": _solve, "compare": _compare, "export": _export,
            "simulate": _simulate, "report": _simulate}


def _bad_input(exc: InputError) -> int:
    n = len(exc.problems)
    print(f"{exc.kind}: {n} problem{'s' if n != 1 else ''}", file=sys.stderr)
    for line in exc.problems:
        print(line, file=sys.stderr)
    return EXIT_BAD_INPUT


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)  # argparse reports unknown or malformed flags itself (exit 2)
    t0 = time.perf_counter()
    progress_settings.QUIET = args.quiet
    args.executor, failed = Serial(), True
    try:
        if args.command == "view":
            return _view(args)
        if hasattr(args, "out"):
            args.out = check_output_path("--out", args.out, protect=[Path(args.spec)], force=args.force)
        if hasattr(args, "workers"):
            if args.workers is not None and not 1 <= args.workers <= MAX_WORKERS:
                raise UsageError([f"--workers: {args.workers} must be in 1..{MAX_WORKERS}"])
            if args.workers is not None and args.scheduler:
                raise UsageError(["--workers: not used with --scheduler (the cluster's workers run the work: "
                                  "start as many there); give one of the two"])
            show = _load(args)
            if not args.scheduler:
                args.workers, capped = worker_count(args.workers)
                if capped:
                    print(capped, file=sys.stderr)
            args.executor = make_executor(args.workers, args.scheduler)
            checks = show.n_vehicles * (show.keyframe_times_s[-1] - show.keyframe_times_s[0]) * show.check_rate_hz
            big_csv = args.command in ("solve", "retime") and args.table_format == "csv" and is_big(show)
            if checks > PARALLEL_SAMPLES or big_csv:  # large: the workers load while the spline is solved here
                args.executor.start(partial(warm_worker, printer=big_csv, checks=checks >= COMPILED_CHECK_SAMPLES))
        else:
            show = _load(args)
        with threadpool_limits(1):  # one BLAS thread: the matrices are small and the workers are the parallelism
            code = COMMANDS[args.command](args, show, t0)
        failed = False
        return code
    except InputError as exc:
        return _bad_input(exc)
    except SolverError as exc:
        print(f"SOLVER FAILED: {exc}", file=sys.stderr)
        return EXIT_SOLVER
    except KeyboardInterrupt as exc:  # SIGINT, or SIGTERM (vrbopt.entry): every with block has unwound
        print("interrupted: nothing was published", file=sys.stderr)
        return exit_code(exc)
    except ExecutionError as exc:
        print(f"EXECUTION FAILED: {exc}; nothing was published", file=sys.stderr)
        return EXIT_SOLVER
    except BrokenPipeError:
        # the reader went away (e.g. `| head`): end quietly, and keep Python from complaining at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:
        if getattr(args, "out", None) is None:
            raise
        return _bad_input(UsageError(f"--out: {args.out}: cannot write the result ({exc.strerror or exc}); "
                                     "the folder keeps its previous content"))
    finally:
        args.executor.close(abort=failed)


if __name__ == "__main__":
    sys.exit(main())
