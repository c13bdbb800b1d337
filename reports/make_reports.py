"""Rebuild reports/ for the shipped problems (run from the repository root).

    python reports/make_reports.py

For every problem: ``vrbopt solve`` (its summary, plan.json and diagnostics.json are kept; the
setpoint tables are not committed, they are rebuilt in a second) and ``vrbopt export --format
crazyflie`` (pieces and worst fit error per vehicle); for the problems with transitions worth
comparing: ``vrbopt compare`` (table and figures); and ``vrbopt report --disturbances standard``
(closed-loop figures and page) for the smaller problems.

    python reports/make_reports.py --player

Screenshots of the 3-D player (``vrbopt solve --html``) in headless Chromium (Debian's, driven by
Playwright) into ``reports/player/``: the paper show, the 100-vehicle grid, and a failing variant of
the two-vehicle show at its first violation, one click from the summary.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import sys
import tempfile
from pathlib import Path

import yaml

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


def player_screenshots(chromium: str = "/usr/bin/chromium") -> None:
    from playwright.sync_api import sync_playwright

    out = ROOT / "reports" / "player"
    out.mkdir(parents=True, exist_ok=True)
    failing = yaml.safe_load((ROOT / "problems" / "two_vehicle.yaml").read_text())
    failing["keyframes"][2]["position_m"] = [60.0, 40.0, 1.2]  # too far, too fast for a Crazyflie
    # (name, spec, script run on the page before the screenshot)
    shots = [("paper_airshow", ROOT / "problems" / "paper_airshow.yaml",
              "vrbPlayer.seek(9.5); vrbPlayer.select([0, 1])"),
             ("grid_100", ROOT / "problems" / "grid_100.yaml", "vrbPlayer.seek(vrbPlayer.times().at(-1) * 0.45)"),
             ("failing_two_vehicle", None, "document.getElementById('first-violation').click()")]
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--enable-unsafe-swiftshader"])
        for name, spec, script in shots:
            if spec is None:
                spec = Path(tmp) / f"{name}.yaml"
                spec.write_text(yaml.safe_dump(failing))
            folder = Path(tmp) / name
            code, _ = run(["solve", str(spec), "--out", str(folder), "--html", "--quiet"])
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.goto((folder / "player.html").as_uri())
            page.wait_for_function("window.vrbPlayer !== undefined")
            page.evaluate(script)
            page.screenshot(path=str(out / f"{name}.png"))
            page.close()
            print(f"{name} player: solve exit {code}, reports/player/{name}.png")
        browser.close()


if __name__ == "__main__":
    if sys.argv[1:] == ["--player"]:
        player_screenshots()
    else:
        build()
        build_reports()
        player_screenshots()
