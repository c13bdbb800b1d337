import os
from pathlib import Path

# One BLAS thread, as the command line itself runs (and before numpy loads): a threaded BLAS
# sums in another order from one run to the next, and two threads spin against the workers.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import pytest  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

threadpool_limits(1)  # in case a plugin loaded numpy before this file

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


@pytest.fixture(scope="session")
def paper_result():
    """The paper show solved once for the whole test session."""
    from vrbopt import load_show, solve_show

    return solve_show(load_show(PROBLEMS / "paper_airshow.yaml"))


#: The promise across chunkings and vehicle orders: equal to within this many ulps (9.1e-13) of
#: each quantity's largest magnitude. Matrix products of different row counts take different
#: SIMD paths and blockings on different CPUs (AVX2, AVX-512), so bit-identity holds only for the
#: same chunking; the monomial sums that evaluate a piece cancel (terms up to ~100x the value), so
#: what differs is up to ~100 ulps of the value (1.1e-13 m on 6 m seen, one sample per call).
ULPS = 4096


def assert_ulp_close(got, want, name: str = "", ulps: int = ULPS) -> None:
    """``got`` equals ``want`` to ``ulps`` ulps of ``want``'s largest magnitude (exactly where
    that is zero), with the same shape and the same non-finite entries."""
    import numpy as np

    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape, (name, got.shape, want.shape)
    finite = np.isfinite(want)
    assert np.array_equal(np.isfinite(got), finite) and np.array_equal(got[~finite], want[~finite]), name
    scale = float(np.max(np.abs(want[finite]), initial=0.0))
    worst = float(np.max(np.abs(got[finite] - want[finite]), initial=0.0))
    assert worst <= ulps * np.finfo(float).eps * scale, f"{name}: {worst:.3g} apart, scale {scale:.3g}"


def assert_same_numbers(a: bytes, b: bytes, name: str = "", rel: float = 1e-9) -> None:
    """Two text files (CSV, JSON) with the same text between their numbers and numbers that agree
    to ``rel`` of max(1, |x|): a file printed from values a few ulps apart (10 significant digits
    in the tables, so a last digit may flip) is the same file."""
    import re

    number = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
    ta, tb = number.split(a), number.split(b)
    assert ta == tb, f"{name}: the text between the numbers differs"
    na = [float(x) for x in number.findall(a)]
    nb = [float(x) for x in number.findall(b)]
    assert len(na) == len(nb), name
    bad = [(x, y) for x, y in zip(na, nb) if abs(x - y) > rel * max(1.0, abs(x), abs(y))]
    assert not bad, f"{name}: {len(bad)} numbers differ, e.g. {bad[:3]}"


def worst_ellipsoid(flown, horizontal_m, vertical_m) -> tuple[float, tuple[int, int]]:
    """An independent oracle of the clearance ellipsoids on sampled world positions ``flown``
    (N, T, 3): the smallest over pairs and samples of ``(dx^2 + dy^2)/(a_i + a_j)^2 + dz^2/(c_i +
    c_j)^2`` (>= 1 keeps every ellipsoid; spheres when the radii are equal), and its pair."""
    import numpy as np

    worst, pair = np.inf, (-1, -1)
    for i in range(len(flown)):
        for j in range(i + 1, len(flown)):
            d = flown[i] - flown[j]
            a, c = horizontal_m[i] + horizontal_m[j], vertical_m[i] + vertical_m[j]
            q = float(((d[:, 0] ** 2 + d[:, 1] ** 2) / a**2 + d[:, 2] ** 2 / c**2).min())
            if q < worst:
                worst, pair = q, (i, j)
    return worst, pair


def solved_variant(tmp_path, change, name: str, base=PROBLEMS / "two_vehicle.yaml", *extra) -> tuple[int, Path]:
    """(exit code, folder) of ``vrbopt solve --html`` on a shipped spec changed by ``change(data)``."""
    import yaml

    from vrbopt.cli import main

    data = yaml.safe_load(Path(base).read_text())
    change(data)
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(yaml.safe_dump(data))
    out = tmp_path / name
    return main(["solve", str(spec), "--out", str(out), "--quiet", "--html", *extra]), out


def failing_show(tmp_path) -> Path:
    """The two-vehicle show with a hop too far and too fast for a Crazyflie: solved (exit 3) with
    its player; it breaks speed, acceleration, thrust and tilt limits."""
    code, out = solved_variant(tmp_path, lambda d: d["keyframes"][2].update(position_m=[60.0, 40.0, 1.2]), "failing")
    assert code == 3
    return out


def stalled_show(tmp_path) -> Path:
    """The two-vehicle show with a head-on swap through the vector field: it stalls (a stall
    fails the show by itself; this one breaks limits too), exit 3."""
    def swap(d):  # the two trade places along the line between them
        d["sequence"][1] = {"transition": "side_by_side", "duration_s": 3, "method": "vector_field", "assignment": [1, 0]}
        d["sequence"][2] = {"hold": "side_by_side", "duration_s": 5}
    code, out = solved_variant(tmp_path, swap, "stalled")
    assert code == 3
    return out
