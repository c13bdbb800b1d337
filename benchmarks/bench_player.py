"""The 3-D player in headless Chromium (Debian's ``chromium``, driven by Playwright): page size,
load time and frames drawn per second while playing, for the paper show (solved here) and
rotating lattices of 1000 and 10,000 vehicles (3 and 10 minutes).

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_player.py [--repeat N]

Frames per second are counted by the page (``vrbPlayer.measureFps``, 3 s of playing each), in a
1400 x 850 window; the browser draws at most 60 (its frame clock). No GPU here: WebGL runs on
SwiftShader, on the CPU, which is what a laptop without a usable GPU driver does too.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from vrbopt.cli import main
from vrbopt.outputs.player import PALETTE, ViewData, frame_indices, frame_stride, player_html

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"


def lattice(n_side: int, duration_s: float, rate_hz: float = 25.0) -> ViewData:
    """n_side^3 vehicles 1 m apart turning about z once a minute (0.35 m clearance: neighbours
    are drawn as close pairs), at the frames ``vrbopt view`` would keep."""
    n = n_side ** 3
    t = np.arange(0, duration_s * rate_hz + 1) / rate_hz
    t = t[frame_indices(t.size, frame_stride(t.size, rate_hz, n))]
    g = np.stack(np.meshgrid(*[np.arange(n_side) - (n_side - 1) / 2] * 3, indexing="ij"), -1).reshape(-1, 3)
    a = 2 * np.pi * t / 60.0
    c, s = np.cos(a)[:, None], np.sin(a)[:, None]
    p = np.stack([c * g[:, 0] - s * g[:, 1], s * g[:, 0] + c * g[:, 1], np.broadcast_to(g[:, 2] + 12, (t.size, len(g)))], -1)
    vrb = np.zeros((t.size, 12))
    vrb[:, 3] = vrb[:, 7] = vrb[:, 11] = 1
    meta = {"show": f"lattice_{n}", "names": [f"v{i}" for i in range(n)], "colors": [PALETTE[i % 10] for i in range(n)],
            "clearance_m": [0.35] * n, "clearance_vertical_m": [0.35] * n, "passed": True,
            "table_rate_hz": rate_hz, "display_rate_hz": (t.size - 1) / duration_s,
            "decimated": (t.size - 1) / duration_s < rate_hz,
            "phases": [{"kind": "hold", "start_s": 0.0, "end_s": duration_s, "formation": "lattice", "method": None}],
            "violations": [], "transitions": []}
    return ViewData(t, p, vrb, np.full(t.size, 0.4), np.full(t.size, 0.5), meta)


def measure(browser, path: Path, repeat: int) -> tuple[float, float]:
    """(median load s, median frames/s)."""
    loads, fps = [], []
    for _ in range(repeat):
        page = browser.new_page(viewport={"width": 1400, "height": 850})
        t0 = time.perf_counter()
        page.goto(path.as_uri())
        page.wait_for_function("window.vrbPlayer !== undefined", timeout=300_000)
        loads.append(time.perf_counter() - t0)
        fps.append(page.evaluate("vrbPlayer.measureFps(3000)"))
        page.close()
    return statistics.median(loads), statistics.median(fps)


def run(repeat: int) -> None:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "paper"
        assert main(["solve", str(ROOT / "problems" / "paper_airshow.yaml"), "--out", str(out), "--quiet", "--html"]) == 0
        pages = {"paper show (3 vehicles, 71 s)": out / "player.html"}
        for n_side, duration in ((10, 180.0), (22, 600.0)):
            path = Path(tmp) / f"lattice_{n_side ** 3}.html"
            path.write_text(player_html(lattice(n_side, duration)))
            pages[f"lattice of {n_side ** 3} vehicles ({duration:g} s)"] = path
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--enable-unsafe-swiftshader"])
            for name, path in pages.items():
                load, fps = measure(browser, path, repeat)
                print(f"{name}: {path.stat().st_size / 1e6:.1f} MB, load {load:.2f} s, {fps:.1f} frames/s "
                      f"(medians of {repeat})")
            browser.close()


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    run(ap.parse_args().repeat)
