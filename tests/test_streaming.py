"""Streaming evaluation: the show is sampled, checked and written in chunks, and the result does
not depend on the chunk size beyond rounding (a sample's numbers agree to ulps whichever
samples share its matrix products)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PROBLEMS, assert_same_numbers, assert_ulp_close

from vrbopt import load_show, pipeline, solve_show
from vrbopt.outputs.tables import write_outputs
from vrbopt.sampling import Grid, evaluate, evaluate_chunks, sample_times


@pytest.fixture(scope="module")
def paper(paper_result):
    return paper_result


def test_grid_parts_are_the_whole_grids_numbers():
    whole = sample_times(1.25, 71.0, 500.0)
    grid = Grid.uniform(1.25, 71.0, 500.0)
    assert grid.count == whole.size
    assert np.array_equal(np.concatenate(list(grid.chunks(333))), whole)
    every_fifth = Grid(1.25, 500.0, -(-whole.size // 5), 5)
    assert np.array_equal(every_fifth.times(), whole[::5])


@pytest.mark.parametrize("chunk", [1, 2, 7, 640])
def test_chunked_evaluation_agrees_to_ulps(paper, chunk):
    """Every chunk size, down to one sample per call (a piece with a single sample in its call went
    to BLAS's matrix-vector kernel, which rounds far differently), gives the same numbers to a few
    ulps (conftest.ULPS: different row counts take different SIMD paths on some CPUs)."""
    grid = Grid(paper.vrb.start, 500.0, 3000, 7)  # crosses the first two transitions
    whole = evaluate(paper.vrb, paper.local, grid.times(), paper.show.vehicle)
    parts = list(evaluate_chunks(paper.vrb, paper.local, grid, paper.show.vehicle, chunk))
    assert sum(p.t.size for p in parts) == grid.count
    for name in ("position", "yaw"):
        assert_ulp_close(np.concatenate([getattr(p, name) for p in parts], axis=1), getattr(whole, name), name)
    for name in ("rotation", "body_rate_radps", "thrust_n", "torque_nm", "rotor_force_n", "tilt_rad"):
        got = np.concatenate([getattr(p.state, name) for p in parts])
        assert_ulp_close(got, getattr(whole.state, name), name)


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("problem", ["paper_airshow", pytest.param("grid_25", marks=pytest.mark.slow)])
def test_outputs_do_not_depend_on_the_chunk(tmp_path, monkeypatch, problem):
    """Solving and writing in chunks of 60 vehicle-samples gives the files of one chunk per stage,
    to the ulp-level promise (a table's 10th digit may flip where a value lies on a rounding edge)."""
    show = load_show(PROBLEMS / f"{problem}.yaml")
    outputs = {}
    for chunk in (60, 10**9):
        monkeypatch.setattr(pipeline, "CHUNK_SAMPLES", chunk)
        result = solve_show(show)
        write_outputs(result, tmp_path / str(chunk), timings=False)
        outputs[chunk] = _files(tmp_path / str(chunk))
    assert outputs[60].keys() == outputs[10**9].keys()
    for name in outputs[60]:
        assert_same_numbers(outputs[60][name], outputs[10**9][name], name)
    rows = outputs[60]["setpoints.csv"].count(b"\n") - 1
    assert rows == result.output_grid.count * show.n_vehicles


def test_certificate_does_not_depend_on_its_parts(tmp_path, monkeypatch):
    """A failing show (a 0.3 s transition) certified in parts of 30 interval-vehicles (10
    intervals) and in one part: the same violations, worst bounds and work."""
    from vrbopt import certificate
    from vrbopt.outputs.tables import diagnostics_dict, json_text

    text = (PROBLEMS / "paper_airshow.yaml").read_text()
    text = text.replace("{transition: tri_xy, duration_s: 3}", "{transition: tri_xy, duration_s: 0.3}")
    text = text.replace("{hold: line_y, duration_s: 8}", "{hold: line_y, duration_s: 10.7}")
    (tmp_path / "fail.yaml").write_text(text)
    show = load_show(tmp_path / "fail.yaml")
    got = []
    for chunk in (30, 10**9):
        monkeypatch.setattr(certificate, "CERTIFY_CHUNK", chunk)
        result = solve_show(show)
        got.append((json_text(diagnostics_dict(result, timings=False)), result.diagnostics.limits.intervals))
    assert not result.diagnostics.passed and result.diagnostics.limits.violations
    assert got[0] == got[1]


def test_the_manifest_reads_big_files_in_blocks(tmp_path):
    """Publishing a folder hashes every file; a table of gigabytes must not be read whole."""
    import hashlib
    import tracemalloc

    from vrbopt.outputs.files import manifest

    data = np.random.default_rng(0).bytes(40 << 20)  # 40 MB
    (tmp_path / "big.csv").write_bytes(data)
    tracemalloc.start()
    got = manifest(tmp_path)["files"]["big.csv"]
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert got == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    assert peak < 4 << 20, peak  # bytes: a block, not the file
