"""Closed loop: perfect tracking, what the feed-forward buys, disturbances, physics, seeds."""

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import PROBLEMS

from vrbopt.cli import main
from vrbopt.sim import Disturbances, Plant, SimulationSettings, closed_loop_separation, simulate, summary
from vrbopt.vehicle import preset


@pytest.fixture(scope="module")
def runs(paper_result):
    return {
        "perfect": simulate(paper_result),
        "no_ff": simulate(paper_result, SimulationSettings(feedforward=False)),
        "disturbed": simulate(paper_result, SimulationSettings(disturbances=Disturbances.standard())),
    }


@pytest.mark.slow  # three closed-loop flights of the paper show at 500 Hz
def test_perfect_model_tracks_under_a_millimetre(runs):
    sim = runs["perfect"]
    assert sim.position_error_m.max() < 1e-3
    assert np.degrees(sim.attitude_error_rad.max()) < 0.05
    assert not sim.saturated.any()


@pytest.mark.slow  # three closed-loop flights of the paper show at 500 Hz
def test_feedforward_of_rates_and_torques_matters(runs):
    perfect, no_ff = runs["perfect"].position_error_m.max(), runs["no_ff"].position_error_m.max()
    assert no_ff > 10 * perfect and no_ff > 1e-3


@pytest.mark.slow  # three closed-loop flights of the paper show at 500 Hz
def test_standard_disturbances_hold_clearance_within_the_stated_bound(runs, paper_result):
    sim = runs["disturbed"]
    rep = summary(sim, paper_result.show)
    assert rep["clearance_held"] and rep["closed_loop_min_separation"]["distance_m"] >= 0.6
    assert sim.position_error_m.max() < 0.10  # the stated bound: 10 cm under the standard set
    assert all(v["saturated_s"] < 0.1 for v in rep["vehicles"].values())


def test_same_seed_same_flight(paper_result):
    short = SimulationSettings(control_rate_hz=100.0, disturbances=Disturbances.standard())
    a, b = simulate(paper_result, short), simulate(paper_result, short)
    assert np.array_equal(a.position, b.position)
    c = simulate(paper_result, SimulationSettings(control_rate_hz=100.0,
                                                  disturbances=Disturbances(**{**Disturbances.standard().__dict__, "seed": 7})))
    assert not np.array_equal(a.position, c.position)


def test_free_rigid_body_conserves_energy_and_momentum():
    veh = preset("hummingbird")
    plant = Plant(veh.mass_kg, veh.inertia_kgm2, veh.mixer)
    rng = np.random.default_rng(0)
    y = np.zeros((2, 22))
    y[:, 3:6] = rng.normal(size=(2, 3))
    y[:, 6:15] = np.eye(3).ravel()
    y[:, 15:18] = rng.normal(size=(2, 3)) * 3.0  # tumbling, with rotor forces zero: free fall

    def invariants(y):
        r = y[:, 6:15].reshape(-1, 3, 3)
        w = y[:, 15:18]
        jw = w @ veh.inertia_kgm2.T
        energy = 0.5 * veh.mass_kg * (y[:, 3:6] ** 2).sum(1) + veh.mass_kg * 9.81 * y[:, 2] + 0.5 * (w * jw).sum(1)
        momentum = np.einsum("nij,nj->ni", r, jw)  # angular momentum in the world frame
        return energy, momentum, r

    e0, h0, _ = invariants(y)
    for _ in range(5000):  # 10 s at 2 ms
        y = plant.step(y, np.zeros((2, 4)), np.zeros(3), 0.002)
    e1, h1, r = invariants(y)
    assert np.max(np.abs(e1 - e0) / np.abs(e0)) < 1e-8
    assert np.max(np.abs(h1 - h0)) < 1e-8 * np.max(np.abs(h0))
    assert np.max(np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3))) < 1e-12


def test_separation_report_names_the_breach():
    class Fake:
        t = np.array([0.0, 1.0, 2.0])
        position = np.array([[[0, 0, 0], [1, 0, 0]], [[0, 0, 0], [0.3, 0, 0]], [[0, 0, 0], [1, 0, 0]]], float)

    rep = closed_loop_separation(Fake(), np.array([0.3, 0.3]), ["a", "b"])
    assert rep.min_m == pytest.approx(0.3) and rep.time_s == 1.0 and rep.pair == ("a", "b")
    assert rep.breaches == [{"pair": ["a", "b"], "distance_m": pytest.approx(0.3), "time_s": 1.0, "limit_m": 0.6}]


def test_simulate_cli_writes_tracking_and_exits_by_clearance(tmp_path, capsys):
    out = tmp_path / "sim"
    code = main(["simulate", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(out), "--control-rate", "200",
                 "--wind", "1,0,0", "--seed", "3"])
    assert code == 0
    rep = json.loads((out / "simulation.json").read_text())
    assert rep["disturbances"]["wind_mps"] == [1.0, 0.0, 0.0] and rep["clearance_held"]
    head = (out / "tracking.csv").read_text().splitlines()[0].split(",")
    assert head[:8] == ["t_s", "vehicle", "x_plan_m", "y_plan_m", "z_plan_m", "x_m", "y_m", "z_m"]
    assert main(["simulate", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(tmp_path / "bad"), "--wind", "1,2"]) == 2
    assert not (tmp_path / "bad").exists()


def test_report_cli_renders_figures(tmp_path):
    out = tmp_path / "rep"
    assert main(["report", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(out), "--control-rate", "200"]) == 0
    for name in ("paths.png", "separation.png", "actuators.png", "tracking.png", "report.md"):
        assert (out / name).stat().st_size > 1000 or name == "report.md"
    assert "[paths.png](paths.png)" in (out / "report.md").read_text()


@pytest.mark.parametrize("n", [6, 45])  # every pair densely (<= 40) and the k-d tree per step
def test_flown_separation_against_brute_force(n):
    rng = np.random.default_rng(n)

    class Fake:
        t = np.linspace(0.0, 1.0, 30)
        position = rng.uniform(0, 0.5 * n ** (1 / 3), size=(30, n, 3))

    radii = rng.uniform(0.05, 0.2, size=n)
    names = [f"v{i}" for i in range(n)]
    rep = closed_loop_separation(Fake(), radii, names)
    d = np.linalg.norm(Fake.position[:, :, None] - Fake.position[:, None, :], axis=-1) + np.eye(n) * 1e9
    k, i, j = np.unravel_index(np.argmin(d), d.shape)
    assert rep.min_m == pytest.approx(d[k, i, j], rel=1e-12) and rep.time_s == Fake.t[k]
    assert set(rep.pair) == {names[i], names[j]}
    limits = radii[:, None] + radii[None, :]
    breached = {(a, b) for a in range(n) for b in range(a + 1, n) if d[:, a, b].min() < limits[a, b]}
    assert breached  # the case has breaches to find
    assert {(names.index(b["pair"][0]), names.index(b["pair"][1])) for b in rep.breaches} == breached
    for b in rep.breaches:
        a, c = names.index(b["pair"][0]), names.index(b["pair"][1])
        assert b["distance_m"] == pytest.approx(d[:, a, c].min(), rel=1e-12)


def test_a_flight_that_diverges_or_leaves_its_plan_fails(paper_result):
    sim = simulate(paper_result, SimulationSettings(control_rate_hz=100.0))
    assert summary(sim, paper_result.show)["passed"]
    far = replace(sim, position=sim.position + np.array([0.0, 0.0, 0.8]))  # every vehicle 0.8 m off its plan
    rep = summary(far, paper_result.show)
    assert not rep["passed"] and "left its plan by 0.8 m" in rep["failures"][0]
    bad = sim.position.copy()
    bad[-1, 0] = np.nan
    rep = summary(replace(sim, position=bad), paper_result.show)
    assert not rep["passed"] and "diverged" in rep["failures"][0]
    assert rep["vehicles"]["uav1"]["max_position_error_m"] is None  # never NaN in the JSON


def test_the_compiled_loop_flies_what_the_numpy_loop_flies(paper_result):
    """The Numba loop against the NumPy loop, the same disturbances drawn in the same order
    (standard: wind, gusts, mass and inertia errors, offsets, noise; 100 Hz for speed): positions
    to 1e-12 m, rotor forces to 1e-10 N, the same saturated steps."""
    pytest.importorskip("numba")
    base = SimulationSettings(control_rate_hz=100.0, disturbances=Disturbances.standard())
    a = simulate(paper_result, replace(base, compiled=False))
    b = simulate(paper_result, replace(base, compiled=True))
    assert np.abs(a.position - b.position).max() < 1e-12
    assert np.abs(a.rotor_force_n - b.rotor_force_n).max() < 1e-10
    assert np.array_equal(a.saturated, b.saturated) and np.abs(a.attitude_error_rad - b.attitude_error_rad).max() < 1e-9
