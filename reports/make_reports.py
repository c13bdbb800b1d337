"""Rebuild reports/ for the shipped problems (run from the repository root).

    python reports/make_reports.py

For every problem: ``vrbopt solve`` (its summary, plan.json and diagnostics.json are kept; the
setpoint tables are not committed, they are rebuilt in a second) and ``vrbopt export --format
crazyflie`` (pieces and worst fit error per vehicle); for the problems with transitions worth
comparing: ``vrbopt compare`` (table and figures); and ``vrbopt report --disturbances standard``
(closed-loop figures and page) for the smaller problems.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import tempfile
from pathlib import Path

from vrbopt.cli import main  # the installed package (pip install -e . for a working tree)

ROOT = Path(__file__).resolve().parents[1]

SOLVE = ["paper_airshow", "fig8_transition", "two_vehicle", "grid_25", "grid_100"]
COMPARE = ["paper_airshow", "fig8_transition", "two_vehicle"]
REPORT = ["paper_airshow", "fig8_transition", "two_vehicle", "grid_25"]


def run(args: list[str]) -> tuple[int, str]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(args)
    return code, buf.getvalue()


def build() -> None:
    for name in SOLVE:
        out = ROOT / "reports" / name
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            code, text = run(["solve", str(ROOT / "problems" / f"{name}.yaml"), "--out", tmp])
            for f in ("plan.json", "diagnostics.json"):
                shutil.copy(Path(tmp) / f, out / f)
        (out / "summary.txt").write_text(f"$ vrbopt solve problems/{name}.yaml --out DIR   (exit {code})\n{text}")
        print(f"{name}: exit {code}")
    for name in SOLVE:
        out = ROOT / "reports" / name
        with tempfile.TemporaryDirectory() as tmp:
            code, text = run(["export", str(ROOT / "problems" / f"{name}.yaml"), "--format", "crazyflie", "--out", tmp])
            shutil.copy(Path(tmp) / "crazyflie_report.json", out / "crazyflie_report.json")
        (out / "crazyflie.txt").write_text(f"$ vrbopt export problems/{name}.yaml --format crazyflie --out DIR   (exit {code})\n{text}")
        print(f"{name} crazyflie export: exit {code}")
    for name in COMPARE:
        out = ROOT / "reports" / name / "compare"
        code, text = run(["compare", str(ROOT / "problems" / f"{name}.yaml"), "--out", str(out)])
        print(f"{name} compare: exit {code}")


def build_reports() -> None:
    for name in REPORT:
        out = ROOT / "reports" / name / "report"
        with tempfile.TemporaryDirectory() as tmp:
            code, text = run(["report", str(ROOT / "problems" / f"{name}.yaml"), "--out", tmp,
                              "--disturbances", "standard"])
            out.mkdir(parents=True, exist_ok=True)
            for f in Path(tmp).iterdir():
                if f.name != "tracking.csv":  # the flown table is rebuilt on demand, not committed
                    shutil.copy(f, out / f.name)
        (out / "summary.txt").write_text(
            f"$ vrbopt report problems/{name}.yaml --out DIR --disturbances standard   (exit {code})\n{text}")
        print(f"{name} report: exit {code}")


if __name__ == "__main__":
    build()
    build_reports()
