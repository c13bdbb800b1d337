"""The human-readable summaries the command line prints (first line: the verdict)."""

from __future__ import annotations

import numpy as np

from ..checks import TOLERANCE, Margin, distinct, limit_side, shown, tagged
from ..pipeline import ShowResult
from ..sim.closed_loop import SimulationSettings
from .crazyflie import MEMORY_BYTES, PIECE_BYTES, FitReport
from .crazyflie_export import CrazyflieExport
from .tables import margin_dict

#: Violations listed in a summary; diagnostics.json lists them all.
LISTED_VIOLATIONS = 20


def solve_summary(result: ShowResult, elapsed_s: float) -> list[str]:
    """The summary of ``vrbopt solve``: verdict, size, separation, transitions, worst margins."""
    d = result.diagnostics
    c = d.clearance
    show = result.show
    violations = d.all_violations
    lines = [verdict_line(result)]
    lines.append(
        f"{show.n_vehicles} vehicles, {len(result.phases)} phases, {result.vrb.end - result.vrb.start:g} s, "
        f"{result.output_grid.count} samples at {show.rate_hz:g} Hz; checks at {show.check_rate_hz:g} Hz"
    )
    if show.n_vehicles > 1:
        apart, limit = distinct(c.certified_m, c.limit_m, 4)
        lines.append(
            f"smallest clearance margin {c.margin_m:.4g} m: {c.pair[0]} and {c.pair[1]} {apart} m apart "
            f"(certified) at t = {c.time_s:.3f} s, limit {limit} m"
            + (f" (clearance ellipsoid: offsets {c.offsets_m[0]:.4g} m horizontal, {c.offsets_m[1]:.4g} m vertical, "
               f"the {c.binds} radius binds)" if c.offsets_m else "")
        )
    if d.transitions:
        kinds = sorted({f"{name}: {o.name}" for name, o in d.transitions.values()})
        lines.append(f"{len(d.transitions)} transitions: {'; '.join(kinds)}")
    for i, (name, o) in d.failed_transitions.items():
        lines.append(f"transition {i} ({name}): {o}")
    worst: dict[str, Margin] = {}
    for qs in d.margins.values():
        for q, m in qs.items():
            if q not in worst or m.margin < worst[q].margin:
                worst[q] = m
    extremes = d.extremes
    for q, m in worst.items():
        lines.append(f"worst {q}: {margin_text(m)} on the check grid"
                     + (f"; between samples (certified) {margin_text(extremes[q])}" if q in extremes else ""))
    if "height_m" in extremes:
        h = extremes["height_m"]
        lines.append(f"lowest vehicle: {shown(h.value, h.limit)} m at t = {h.time_s:.3f} s (certified; floor {h.limit:g} m)")
    for v in violations[:LISTED_VIOLATIONS]:
        lines.append("violation: " + v.message())
    extra = len(violations) - LISTED_VIOLATIONS
    if extra > 0:
        lines.append(f"... and {extra} more violations (diagnostics.json lists them all)")
    for w in d.warnings:
        lines.append("warning: " + w)
    lines.append(f"solved in {sum(d.timings_s.values()):.3f} s ({elapsed_s:.3f} s with loading and writing)")
    return lines


def margin_text(m: Margin) -> str:
    """A worst value, when, and the side of its limit: "1.109 at t = 3.000 s (1.059 above the lower
    limit 0.05)", "18.85 at t = 9.310 s (1.28 above the upper limit 17.57: BROKEN)"; figures are
    never rounded onto their limit."""
    side = limit_side(m.margin, m.value, m.limit)
    value, limit = distinct(m.value, m.limit, 4)
    if abs(m.margin) <= TOLERANCE:
        return f"{value} at t = {m.time_s:.3f} s (at its {side} limit)"
    inside = m.margin > 0
    where = "below" if (side == "upper") == inside else "above"
    return (f"{value} at t = {m.time_s:.3f} s ({abs(m.margin):.4g} {where} the {side} limit {limit}"
            f"{'' if inside else ': BROKEN'})")


def verdict_line(result: ShowResult) -> str:
    """The first line: OK, or CHECKS FAILED with what broke, naming every failed, stalled or
    fallen-back transition."""
    d, name = result.diagnostics, result.show.name
    notes = [f"transition {i} ({m}) {o.kind.value}" for i, (m, o) in {**d.failed_transitions, **d.fallback_transitions}.items()]
    if d.passed:
        extra = f" ({'; '.join(notes)}: see the warnings)" if notes else ""
        return f"OK: {name}: every check passed{extra}"
    kinds = sorted({v.quantity for v in d.all_violations})
    parts = [f"{len(d.all_violations)} violation(s) of {', '.join(kinds)}"] if kinds else []
    return f"CHECKS FAILED: {name}: " + "; ".join(parts + notes)


def simulation_summary(name: str, settings: SimulationSettings, report: dict) -> list[str]:
    """The summary of ``vrbopt simulate``: verdict, flown separation, per-vehicle tracking."""
    sep = report["closed_loop_min_separation"]
    verdict = "OK" if report["passed"] else "CLOSED LOOP FAILED (" + "; ".join(report["failures"]) + ")"
    lines = [f"{verdict}: {name}: closed loop at {settings.control_rate_hz:g} Hz, feed-forward "
             f"{'on' if settings.feedforward else 'off'}, simulated in {report['wall_time_s']:.2f} s"]
    if sep["distance_m"] is not None:
        lines.append(f"closed-loop min separation {sep['distance_m']:.4f} m between {sep['pair'][0]} and {sep['pair'][1]} "
                     f"at t = {sep['time_s']:.3f} s (limit {sep['limit_m']:.3f} m)")
    for vname, v in report["vehicles"].items():
        if v["max_position_error_m"] is None:
            lines.append(f"{vname}: diverged")
            continue
        lines.append(f"{vname}: position error rms {v['rms_position_error_m'] * 1e3:.3f} mm, max "
                     f"{v['max_position_error_m'] * 1e3:.3f} mm at {v['max_position_error_time_s']:.2f} s; "
                     f"attitude error max {v['max_attitude_error_deg']:.3f} deg; saturated {v['saturated_s']:.3f} s")
    for b in sep["breaches"]:
        lines.append(f"breach: {b['pair'][0]}-{b['pair'][1]} came to {b['distance_m']:.4f} m at t = {b['time_s']:.3f} s "
                     f"(limit {b['limit_m']:.3f} m)")
    return lines


def crazyflie_table(reports: list[FitReport], memory_bytes: int) -> list[str]:
    """One line per vehicle: pieces, worst fit errors, bytes and its pieces per upload part."""
    lines = [f"{'vehicle':12} {'pieces':>6} {'pos err mm':>10} {'yaw err deg':>11} {'bytes':>6}  memory"]
    for r in reports:
        memory = f"fits in {memory_bytes} bytes" if len(r.part_pieces) == 1 else (
            f"needs {r.bytes} bytes: {len(r.part_pieces)} parts of {', '.join(map(str, r.part_pieces))} pieces")
        lines.append(f"{r.vehicle:12} {r.pieces:6d} {r.max_position_error_m * 1e3:10.3f} "
                     f"{np.degrees(r.max_yaw_error_rad):11.4f} {r.bytes:6d}  {memory}")
    return lines


def crazyflie_flown_lines(result: ShowResult, x: CrazyflieExport) -> list[str]:
    """What the uploaded pieces fly, certified: separation, parts, violations."""
    c = x.certificate
    lines = [f"fit tolerance {x.tolerance_m * 1e3:.3f} mm per vehicle; flown pieces (float32, as the firmware "
             f"evaluates them) certified for the {c.target} preset, on the float32 clock up to "
             f"{x.max_uptime_s:g} s after power-on (power-cycle before the show when the vehicles have been on longer)"]
    if result.show.n_vehicles > 1:
        # the separation the pieces keep with the start skew; the placement spends the rest of the margin
        apart, limit = distinct(c.separation_m + 2.0 * x.placement_m, c.clearance.limit_m, 4)
        lines.append(f"flown separation {apart} m (certified, start skew included) between {c.clearance.pair[0]} and "
                     f"{c.clearance.pair[1]} at t = {c.clearance.time_s:.3f} s, limit {limit} m")
    how = {"broadcast": " (Crazyswarm2 repeats a broadcast 15 times 1 ms apart; each repeat restarts the show, "
                        "and under relative=true re-anchors it: up to "
                        f"{max(x.start_drift_m.values(), default=0.0) * 1e3:.3g} mm more, in the allowance)",
           "unicast": " (every part started vehicle by vehicle with a unicast, relative=False reaching every back-end)",
           "cflib": " (cflib starts one link after another)"}[x.start]
    lines.append(f"start: certified for starts up to {x.start_skew_s * 1e3:g} ms apart" + how
                 + f" and vehicles within {x.placement_m * 1e3:.2f} mm of their initial positions (fly_show.py "
                 "checks it; a start that keeps where a vehicle stands shifts its show that far)")
    if c.violations and x.start_skew_s > 0 and x.synchronous_separation_m is not None:
        lines.append(f"with a synchronous start the flown separation would be {x.synchronous_separation_m:.4f} m: "
                     f"lower --start-skew-ms to what the start guarantees (Crazyswarm2's broadcast: "
                     "broadcasts.num_repeats - 1 times delay_between_repeats_ms) or widen the show's clearance margin")
    if x.storage == "compressed":
        lines.append(f"compressed format (pptraj_compressed.c): one upload per vehicle, "
                     f"{max(ct.nbytes() for ct in x.compressed.values())} bytes at most of {MEMORY_BYTES}; "
                     f"fly_show.py uses cflib; certified for a start skew of {x.start_skew_s * 1e3:g} ms")
    if len(x.parts) > 1:
        lines.append(f"{len(x.parts)} upload parts, common to every vehicle, starting at "
                     + ", ".join(f"{p.start_s - result.vrb.start:.2f} s" for p in x.parts)
                     + " (trajectory ids 1 and 2 alternate, pieces at offsets 0 and 15); see fly_show.py")
    lines += ["violation: " + v.message() for v in c.violations[:LISTED_VIOLATIONS]]
    return lines


def crazyflie_report(result: ShowResult, x: CrazyflieExport) -> dict:
    """crazyflie_report.json: fit, parts, upload plan and the certificate of the flown pieces."""
    c = x.certificate
    return {
        "show": result.show.name, "tolerance_m": x.tolerance_m, "memory_bytes": MEMORY_BYTES, "piece_bytes": PIECE_BYTES,
        "target_vehicle": c.target, "passed": c.passed and result.diagnostics.passed,
        "plan": result.diagnostics.verdict(),
        "flown_separation": {"certified_m": c.separation_m if np.isfinite(c.separation_m) else None,
                             "pair": list(c.clearance.pair), "time_s": c.clearance.time_s, "limit_m": c.clearance.limit_m},
        "allowance_m": c.allowance_m, "max_uptime_s": x.max_uptime_s,
        "storage": x.storage, "start": x.start, "start_skew_s": x.start_skew_s, "placement_m": x.placement_m,
        "start_drift_m": x.start_drift_m,
        "synchronous_separation_m": x.synchronous_separation_m,
        "certified_between_samples": {q: margin_dict(m) for q, m in c.limits.extremes.items()},
        "violations": tagged(result.diagnostics.all_violations, c.violations),
        "parts": [{"part": p.index + 1, "start_s": p.start_s - result.vrb.start, "end_s": p.end_s - result.vrb.start,
                   "trajectory_id": p.trajectory_id, "piece_offset": p.piece_offset} for p in x.parts],
        "vehicles": [r.as_dict() for r in x.reports],
        "warnings": x.warnings,
    }
