"""Export formats: one interface, registered by name (``vrbopt export --format NAME``).

A format takes a solved show and returns an :class:`Exported`: the files it writes, its report
(JSON, with ``passed`` carrying the plan's verdict too), the violations of its **flown**
trajectories (each format certifies what its consumer will fly, evaluated as the consumer
evaluates it: the Crazyflie's float32 polynomials, Skybrush's cubic Beziers in mm and ms), and the
summary lines. The command line writes the files into ``--out`` whole or not at all, prints the
verdict (exit 3 when the plan or the flown trajectories break a check) and builds ``--format``'s
choices and the formats' own options from this registry. A new format is one module implementing
:class:`ExportFormat` and one :func:`register` line (``format_template.py``, ``docs/extending.md``).

Options every format shares: ``--tolerance-m`` (the fit tolerance), ``--yaw-tolerance-deg`` and
``--local-origin`` (handled before the format runs).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from ..checks import Violation, distinct
from ..pipeline import ShowResult
from . import crazyflie
from .crazyflie_export import (
    BROADCAST_SKEW_MS,
    MAX_PLACEMENT_M,
    MAX_UPTIME_S,
    START_SKEW_MS,
    bundle,
    default_tolerance,
    export_crazyflie,
)
from .skyc import export_skybrush
from .summary import crazyflie_flown_lines, crazyflie_report, crazyflie_table


@dataclass(frozen=True)
class Option:
    """A command-line option of a format: ``flag`` and argparse's keyword arguments, and the
    range ``low..high`` a number given must lie in (checked before solving)."""

    flag: str
    kwargs: dict[str, Any]
    low: float | None = None
    high: float | None = None

    def problems(self, value: Any) -> list[str]:
        """One line naming the flag when ``value`` is out of range."""
        if value is None or self.low is None or self.high is None or self.low <= value <= self.high:
            return []
        return [f"{self.flag}: {value:g} must be in {self.low:g}..{self.high:g}"]


@dataclass
class Exported:
    """What a format produced.

    files : file name -> text or bytes, written into the output folder.
    report_name, report : the JSON report (``report["passed"]`` false whenever the command exits 3).
    what : what was exported, for the verdict line ("Crazyflie pieces").
    flown : what the consumer flies, for a failure ("flown Crazyflie pieces").
    flown_violations : the certificate's violations of the flown trajectories.
    lines : the summary the command prints after the verdict.
    """

    files: dict[str, str | bytes]
    report_name: str
    report: dict[str, Any]
    what: str
    flown: str
    flown_violations: list[Violation] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)


class ExportFormat(Protocol):
    """A file format real vehicles fly."""

    @property
    def name(self) -> str: ...

    @property
    def summary(self) -> str: ...

    @property
    def options(self) -> tuple[Option, ...]: ...

    def export(self, result: ShowResult, tolerance_m: float | None, yaw_tolerance_deg: float, args: Any) -> Exported:
        """The files, report and certificate for ``result`` (``args``: the parsed command line, for
        the format's own options)."""
        ...


#: Name -> format, in registration order.
FORMATS: dict[str, ExportFormat] = {}


def register(fmt: ExportFormat) -> ExportFormat:
    FORMATS[fmt.name] = fmt
    return fmt


class CrazyfliePieces:
    """Crazyflie (Crazyswarm2 / Crazyswarm): the firmware's polynomial pieces per vehicle, an
    upload plan within trajectory memory, crazyflies.yaml and fly_show.py; certified as the
    firmware evaluates them (float32)."""

    name = "crazyflie"
    summary = "pieces for the firmware's high-level commander, upload plan and fly_show.py"
    options: tuple[Option, ...] = (
        Option("--max-uptime-s", {"type": float, "default": MAX_UPTIME_S, "metavar": "S",
                                  "help": "crazyflie: the vehicles' longest time since power-on at the show's start the "
                                          "flown pieces are certified for (the firmware's float32 clock coarsens with "
                                          f"it; default {MAX_UPTIME_S:g} s: power-cycle before a show when longer)"},
               0.0, 30.0 * 86400.0),
        Option("--crazyflie-storage", {"choices": ["auto", "pieces", "compressed"], "default": "auto",
                                       "help": "crazyflie: uncompressed pieces (Crazyswarm2; parts when longer than the "
                                               "memory) or the firmware's compressed format (one upload, cflib); auto: "
                                               "pieces when they fit one upload, else compressed when it fits, else parts"}),
        Option("--start-skew-ms", {"type": float, "default": None, "metavar": "MS",
                                   "help": "crazyflie: the start-time skew between the first and the last vehicle the "
                                           f"flown pieces are certified for (default {BROADCAST_SKEW_MS:g} ms for "
                                           "Crazyswarm2's repeated broadcast, "
                                           f"{START_SKEW_MS:g} ms for starts vehicle by vehicle: a show in parts, "
                                           "the compressed format's cflib script)"},
               0.0, 1000.0),
        Option("--placement-m", {"type": float, "default": None, "metavar": "M",
                                 "help": "crazyflie: how far from its initial position a vehicle may stand at the start "
                                         "(fly_show.py checks it); default: the largest the clearance margin covers, "
                                         f"up to {MAX_PLACEMENT_M:g} m"}, 0.0, 1.0),
    )

    def export(self, result: ShowResult, tolerance_m: float | None, yaw_tolerance_deg: float, args: Any) -> Exported:
        x = export_crazyflie(result, tolerance_m, yaw_tolerance_deg,
                             max_uptime_s=float(getattr(args, "max_uptime_s", MAX_UPTIME_S)),
                             storage=str(getattr(args, "crazyflie_storage", "auto")),
                             start_skew_ms=getattr(args, "start_skew_ms", None),
                             placement_m=getattr(args, "placement_m", None))
        lines = (crazyflie_flown_lines(result, x) + crazyflie_table(x.reports, crazyflie.MEMORY_BYTES)
                 + ["warning: " + w for w in x.warnings])
        return Exported(dict(bundle(result, x, result.show.uris)), "crazyflie_report.json", crazyflie_report(result, x),
                        "Crazyflie pieces", "flown Crazyflie pieces", list(x.certificate.violations), lines)


class SkybrushShow:
    """Skybrush: ``show.skyc`` for Skybrush Live (cubic Beziers in mm and ms, certified as its
    player evaluates them) and a CSV zip for Skybrush Studio."""

    name = "skybrush"
    summary = "show.skyc for Skybrush Live and a CSV zip for Skybrush Studio"
    options = (Option("--rate", {"type": float, "default": None, "metavar": "HZ",
                                 "help": "skybrush: Studio CSV sample rate (default: the lowest of 1..100 Hz whose "
                                         "linear interpolation stays within the tolerance)"}, 0.1, 1000.0),)

    def export(self, result: ShowResult, tolerance_m: float | None, yaw_tolerance_deg: float, args: Any) -> Exported:
        show = result.show
        tol = default_tolerance(result) if tolerance_m is None else tolerance_m
        sx = export_skybrush(result, tol, yaw_tolerance_deg, getattr(args, "rate", None))
        sky, csv_ = sx.report["skyc"], sx.report["csv"]
        lines = []
        if show.n_vehicles > 1:
            apart, limit = distinct(sky["flown_separation_m"], sky["limit_m"], 4)
            lines.append(f"show.skyc (Skybrush Live): cubic Bezier segments, mm and ms; flown separation "
                         f"{apart} m (certified) between {sky['pair'][0]} and {sky['pair'][1]}, limit {limit} m")
        lines.append(f"skybrush.zip (Skybrush Studio): {csv_['samples']} samples at {csv_['rate_hz']:g} Hz, linear "
                     f"interpolation within {csv_['interpolation_error_m'] * 1e3:.2f} mm of the plan; colours "
                     f"{csv_['colour_space']}")
        lines += ["violation: " + v.message() for v in sx.violations[:20]]
        lines += ["warning: " + w for w in sx.report["warnings"]]
        return Exported({"show.skyc": sx.skyc, "skybrush.zip": sx.csv_zip}, "skybrush_report.json",
                        {"show": show.name, **sx.report}, "Skybrush files", ".skyc trajectories", list(sx.violations),
                        lines)


register(CrazyfliePieces())
register(SkybrushShow())
