"""The player in a real browser: Debian's Chromium, headless, driven by Playwright.

Skipped where Chromium is not installed (``apt-get install chromium``), unless
``VRBOPT_BROWSER_TESTS=required`` (CI sets it): then a missing browser fails.
"""

import csv
import io
import json
import math
import os
import shutil
import time

import numpy as np
import pytest
from conftest import PROBLEMS, failing_show, stalled_show

from vrbopt.cli import main
from vrbopt.outputs.player import PALETTE, ViewData, player_html

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
REQUIRED = os.environ.get("VRBOPT_BROWSER_TESTS") == "required"
#: No GPU here: Chromium renders WebGL with SwiftShader, on the CPU.
ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking", "--no-first-run",
        "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser():
    if not os.path.exists(CHROMIUM):
        if REQUIRED:
            pytest.fail(f"Chromium not found at {CHROMIUM} (apt-get install chromium)")
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api") if not REQUIRED else __import__(
        "playwright.sync_api", fromlist=["sync_playwright"])
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


class Page:
    """A player page, with every console error and page error it raised."""

    def __init__(self, browser, path, size=(1280, 800)):
        self.page = browser.new_page(viewport={"width": size[0], "height": size[1]})
        self.errors = []
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(path.as_uri())
        self.page.wait_for_function("window.vrbPlayer !== undefined || window.vrbPlayerError !== undefined",
                                    timeout=120_000)
        assert self.page.evaluate("window.vrbPlayerError") is None, self.page.evaluate("window.vrbPlayerError")

    def js(self, code):
        return self.page.evaluate(code)

    def pixels(self):
        """The 3-D view as an (H, W, 3) uint8 array."""
        from matplotlib.image import imread

        png = self.page.locator("#gl").screenshot()
        img = imread(io.BytesIO(png), format="png")
        return np.rint(img[..., :3] * 255).astype(int)


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("browser") / "paper"
    assert main(["solve", str(PROBLEMS / "paper_airshow.yaml"), "--out", str(out), "--quiet", "--html"]) == 0
    return out


def table_positions(folder, t):
    """{vehicle: (x, y, z)} of the setpoint table at time t, read with the csv module."""
    with open(folder / "setpoints.csv", newline="") as f:
        return {r["vehicle"]: tuple(float(r[c]) for c in ("x_m", "y_m", "z_m"))
                for r in csv.DictReader(f) if abs(float(r["t_s"]) - t) < 1e-9}


def project(mvp, size, p):
    """CSS pixels of a world point under the page's column-major view-projection matrix."""
    m = np.array(mvp).reshape(4, 4).T
    c = m @ np.array([*p, 1.0])
    return ((c[0] / c[3] + 1) / 2 * size[0], (1 - c[1] / c[3]) / 2 * size[1])


def count_dots(img, colours, tol=40, least=9):
    """Blobs of at least ``least`` pixels in one of ``colours`` (8-connected; a stray edge pixel
    of a dot, blended with the background, is not a dot)."""
    from scipy.ndimage import label

    mask = np.zeros(img.shape[:2], bool)
    for c in colours:
        mask |= np.all(np.abs(img - np.array(c)) <= tol, axis=-1)
    labels, n = label(mask, structure=np.ones((3, 3)))
    return int(np.sum(np.bincount(labels.ravel())[1:] >= least))


def test_paper_show_dots_are_where_the_table_puts_them(browser, paper):
    page = Page(browser, paper / "player.html")
    names = [v["name"] for v in json.loads((paper / "plan.json").read_text())["vehicles"]]
    page.page.click("#pairs")  # only the dots in colour: no pair lines, no axes
    page.page.click("#axes")
    for t in (5.0, 30.0, 62.52):
        page.js(f"vrbPlayer.seek({t})")
        mvp, size, dot = page.js("vrbPlayer.mvp"), page.js("vrbPlayer.size"), page.js("vrbPlayer.dotSize")
        table = table_positions(paper, t)
        want = [project(mvp, size, table[n]) for n in names]
        got = page.js("vrbPlayer.project()")
        for (x, y), (gx, gy, visible) in zip(want, got):
            assert visible and abs(x - gx) < 0.05 and abs(y - gy) < 0.05
        apart = min(math.dist(a, b) for i, a in enumerate(want) for b in want[i + 1:])
        assert apart > 2 * dot, "the camera shows the dots apart"
        img = page.pixels()
        for k, (x, y) in enumerate(want):
            assert np.all(np.abs(img[int(y), int(x)] - np.array(PALETTE[k])) <= 40), (t, names[k], img[int(y), int(x)])
        assert count_dots(img, PALETTE[:3]) == 3, t
    assert page.errors == []


def test_a_violation_is_one_click_away(browser, tmp_path):
    out = failing_show(tmp_path)
    diag = json.loads((out / "diagnostics.json").read_text())
    names = [v["name"] for v in json.loads((out / "plan.json").read_text())["vehicles"]]
    first = diag["violations"][0]
    page = Page(browser, out / "player.html")
    assert "FAILED" in page.page.inner_text("#verdict")
    page.page.click("#first-violation")  # from the summary
    assert page.js("vrbPlayer.time") == first["time_s"]
    assert [names[i] for i in page.js("vrbPlayer.selected")] == [first["vehicle"]]
    # the timeline's marker of the last violation
    last = diag["violations"][-1]
    times = page.js("vrbPlayer.times()")
    box = page.page.locator("#timeline").bounding_box()
    x = box["x"] + (last["time_s"] - times[0]) / (times[-1] - times[0]) * box["width"]
    page.js("vrbPlayer.seek(0)")
    page.page.mouse.click(x, box["y"] + 6)
    picked = page.js("vrbPlayer.time")
    near = [v for v in diag["violations"] if abs(v["time_s"] - last["time_s"]) / (times[-1] - times[0]) * box["width"] <= 6]
    assert picked in [v["time_s"] for v in near] and abs(picked - last["time_s"]) / (times[-1] - times[0]) * box["width"] <= 6
    # the list in the panel: every violation, each a button to its time
    assert page.page.locator("#violations button").count() == min(len(diag["violations"]), 1000)
    page.page.locator("#violations button").nth(0).click()
    assert page.js("vrbPlayer.time") == first["time_s"]
    assert page.errors == []


def test_a_stalled_transition_is_named_in_the_summary(browser, tmp_path):
    page = Page(browser, stalled_show(tmp_path) / "player.html")
    panel = page.page.inner_text("#panel")
    assert "FAILED" in panel and "transition 1 (vector_field) stalled: cf1 held back" in panel
    assert page.errors == []


def lattice_view(n_side=10, duration_s=180.0, rate_hz=25.0) -> ViewData:
    """n_side^3 vehicles in a lattice (1 m) turning about z once a minute: a 1000-vehicle page."""
    t = np.arange(0, duration_s * rate_hz + 1) / rate_hz
    g = np.stack(np.meshgrid(*[np.arange(n_side) - (n_side - 1) / 2] * 3, indexing="ij"), -1).reshape(-1, 3)
    a = 2 * np.pi * t / 60.0
    c, s = np.cos(a)[:, None], np.sin(a)[:, None]
    p = np.stack([c * g[:, 0] - s * g[:, 1], s * g[:, 0] + c * g[:, 1], np.broadcast_to(g[:, 2] + 10, (t.size, g.shape[0]))], -1)
    n = g.shape[0]
    vrb = np.zeros((t.size, 12))
    vrb[:, 3], vrb[:, 7], vrb[:, 11] = 1, 1, 1
    meta = {"show": "lattice", "names": [f"v{i}" for i in range(n)], "colors": [PALETTE[i % 10] for i in range(n)],
            "clearance_m": [0.35] * n, "clearance_vertical_m": [0.35] * n, "passed": True,
            "table_rate_hz": rate_hz, "display_rate_hz": rate_hz, "decimated": False,
            "phases": [{"kind": "hold", "start_s": 0.0, "end_s": duration_s, "formation": "lattice", "method": None}],
            "violations": [], "transitions": []}
    return ViewData(t, p, vrb, np.full(t.size, 0.4), np.full(t.size, 0.5), meta)


def test_thousand_vehicles_play(browser, tmp_path):
    page_file = tmp_path / "lattice.html"
    page_file.write_text(player_html(lattice_view()))
    size_mb = page_file.stat().st_size / 1e6
    assert size_mb < 60
    t0 = time.perf_counter()
    page = Page(browser, page_file)
    load_s = time.perf_counter() - t0
    fps = page.js("vrbPlayer.measureFps(4000)")
    print(f"1000 vehicles x 180 s: {size_mb:.1f} MB, loaded in {load_s:.1f} s, {fps:.1f} frames/s in headless Chromium")
    # measured and reported (reports/benchmarks.md); here only that it plays: a timer-free floor
    assert fps > 2 and page.js("vrbPlayer.renders") > 8
    assert page.js("vrbPlayer.closePairs") > 0  # 1 m apart, 0.7 m pair clearance: neighbours under 1.5x
    assert page.errors == []
