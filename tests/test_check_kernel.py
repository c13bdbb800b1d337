"""The compiled check grid against the array code it stands in for: the same quantities, values,
limits and flags to 1e-12 of each quantity's scale, over random plans, drag, a ceiling and a
geofence, free fall and a heading singularity; and a show large enough to use it gives the
array code's verdict and margins."""

from dataclasses import replace

import numpy as np
import pytest

from vrbopt import _check_kernel, pipeline
from vrbopt.checks import actuator_quantities
from vrbopt.flatness import GRAVITY_MPS2
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.sampling import Grid, evaluate_chunks, jet_chunks
from vrbopt.vehicle import MotionLimits, preset
from vrbopt.vrb import VrbTrajectory

pytestmark = pytest.mark.skipif(_check_kernel.compiled() is None, reason="needs numba (the fast extra)")


def compare(vrb, local, vehicle, n_t=97):
    grid = Grid.uniform(vrb.start, vrb.end, (n_t - 1) / (vrb.end - vrb.start))
    chunk = 13  # chunks of a few samples, as the pipeline cuts a big team's grid
    arrays = list(evaluate_chunks(vrb, local, grid, vehicle, chunk))
    compiled = list(jet_chunks(vrb, local, grid, chunk))
    assert len(arrays) == len(compiled)
    flags = np.zeros(2, dtype=int)
    for s, (t, jets) in zip(arrays, compiled):
        assert np.array_equal(s.t, t)
        want = actuator_quantities(s.flat, vehicle, s.position)
        names, margin, value, limit, free_fall, heading = _check_kernel.check_chunk(*jets, vehicle)
        assert list(names) == list(want)
        for i, q in enumerate(names):
            scale = max(1.0, float(np.max(np.abs(want[q][1]))))
            for got, exp in zip((margin[i], value[i], limit[i]), want[q]):
                np.testing.assert_allclose(got, exp, rtol=0, atol=1e-12 * scale, err_msg=q)
        assert np.array_equal(free_fall, s.flat.free_fall) and np.array_equal(heading, s.flat.heading_singular)
        flags += free_fall.sum(), heading.sum()
    return flags


def random_plan(rng, n_vehicles=7, pieces=3, degree=9):
    breaks = np.cumsum(np.concatenate([[0.0], rng.uniform(0.5, 2.0, pieces)]))
    coords = rng.normal(0, 1.0, (pieces, degree + 1, 6))
    coords[:, :, 3:] *= 0.4  # angles, rad
    coords[:, 0, 2] += 5.0  # well above the ground
    local = rng.normal(0, 0.5, (pieces, degree + 1, n_vehicles, 3))
    return VrbTrajectory(PiecewisePolynomial(breaks, coords)), PiecewisePolynomial(breaks, local)


@pytest.mark.parametrize("seed", range(4))
def test_random_plans_with_drag_ceiling_and_geofence(seed):
    rng = np.random.default_rng(seed)
    vrb, local = random_plan(rng)
    fence = ((-3.0, -2.0, 0.0), (3.0, 2.5, 9.0))
    for vehicle in (preset("hummingbird"), replace(preset("crazyflie"), drag_nspm=0.0),
                    replace(preset("crazyflie"), motion=MotionLimits(1.0, 0.5, 0.7, 2.0, ceiling_m=6.0, geofence_m=fence))):
        compare(vrb, local, vehicle)


def test_free_fall_and_a_heading_singularity_are_flagged_alike():
    # z'' = -g: free fall throughout; then thrust along +x with zero yaw: z_B is the heading
    t = np.array([0.0, 1.0, 2.0])
    fall = np.zeros((2, 3, 6))
    fall[0, 2, 2] = -0.5 * GRAVITY_MPS2  # z = -g/2 tau^2 on a 1 s piece
    fall[1, 0, 2], fall[1, 1, 2], fall[1, 2, 2] = -0.5 * GRAVITY_MPS2, -GRAVITY_MPS2, -0.5 * GRAVITY_MPS2
    fall[1, 2, 0] = 2.0  # x'' = 4 m/s^2 on the second piece
    fall[:, 0, 2] += 50.0
    vrb = VrbTrajectory(PiecewisePolynomial(t, fall))
    local = PiecewisePolynomial(t, np.zeros((2, 3, 2, 3)))
    vehicle = replace(preset("crazyflie"), drag_nspm=0.0)
    free_fall, heading = compare(vrb, local, vehicle, n_t=41)
    assert free_fall > 0 and heading > 0


def test_a_show_large_enough_to_run_compiled_gives_the_array_codes_margins(monkeypatch):
    from conftest import PROBLEMS

    from vrbopt.spec import load_show

    show = load_show(PROBLEMS / "paper_airshow.yaml")
    vrb, _ = pipeline.solve_vrb(show)
    _, local = pipeline.plan_phases(show, vrb)
    monkeypatch.setattr(pipeline, "COMPILED_CHECK_SAMPLES", 0)
    compiled = pipeline._sample_and_check(show, vrb, local, False)
    monkeypatch.setattr(pipeline, "COMPILED_CHECK_SAMPLES", np.inf)
    arrays = pipeline._sample_and_check(show, vrb, local, False)
    assert compiled[1] == arrays[1]  # the same violations (none)
    for name, quantities in arrays[0].items():
        for q, m in quantities.items():
            got = compiled[0][name][q]
            assert got.time_s == m.time_s and abs(got.margin - m.margin) <= 1e-12 * max(1.0, abs(m.value)), (name, q)
