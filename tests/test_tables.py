"""The tables at the I/O edge: every column read back and compared, by name, with the arrays it
claims to hold (an independent mapping written here, so a swapped or mislabelled column fails)."""

import csv

import numpy as np
import pytest
from conftest import PROBLEMS
from scipy.spatial.transform import Rotation

from vrbopt import load_show, solve_show
from vrbopt.outputs import write_outputs
from vrbopt.outputs.tables import tracking_csv
from vrbopt.sim import Disturbances, SimulationSettings, simulate


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    result = solve_show(load_show(PROBLEMS / "two_vehicle.yaml"))
    out = tmp_path_factory.mktemp("tables")
    write_outputs(result, out)
    return result, out


def read(path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def column(header, body, name) -> np.ndarray:
    i = header.index(name)
    return np.array([float(r[i]) for r in body])


def close(written: np.ndarray, expected: np.ndarray) -> bool:
    """Written with 10 significant digits: equal to rounding, and the column is not constant."""
    return bool(np.allclose(written, expected, rtol=1e-9, atol=1e-12 * (1 + np.abs(expected).max())))


def test_every_setpoint_column_holds_its_quantity(small):
    result, out = small
    header, body = read(out / "setpoints.csv")
    s, names = result.samples, list(result.show.vehicle_names)
    n_t, n_v = s.t.size, len(names)
    assert len(body) == n_t * n_v
    st = s.state
    quat = Rotation.from_matrix(st.rotation.reshape(-1, 3, 3)).as_quat()  # scalar-last
    quat[quat[:, 3] < 0] *= -1.0  # w >= 0
    expected = {"t_s": np.repeat(s.t, n_v)}
    for k, (prefix, unit) in enumerate([("", "m"), ("v", "mps"), ("a", "mps2"), ("j", "mps3"), ("s", "mps4")]):
        for a, axis in enumerate("xyz"):
            expected[f"{prefix}{axis}_{unit}"] = s.position[k][..., a].ravel()
    expected.update({"yaw_rad": s.yaw[0].ravel(), "yaw_rate_radps": s.yaw[1].ravel(), "yaw_acc_radps2": s.yaw[2].ravel()})
    for a, c in enumerate(("qx", "qy", "qz", "qw")):
        expected[c] = quat[:, a]
    for a, axis in enumerate("xyz"):
        expected[f"w{axis}_radps"] = st.body_rate_radps[..., a].ravel()
        expected[f"tau_{axis}_nm"] = st.torque_nm[..., a].ravel()
    expected["thrust_n"] = st.thrust_n.ravel()
    for i in range(4):
        expected[f"f{i + 1}_n"] = st.rotor_force_n[..., i].ravel()
    assert set(header) == set(expected) | {"vehicle"}
    assert [r[header.index("vehicle")] for r in body] == names * n_t
    for name, values in expected.items():
        assert close(column(header, body, name), values), name
    # the mapping is discriminating: the columns it could be confused with differ on this show
    for a, b in [("wx_radps", "wy_radps"), ("yaw_rate_radps", "yaw_acc_radps2"), ("f1_n", "f2_n"), ("x_m", "y_m"),
                 ("tau_x_nm", "tau_y_nm"), ("qx", "qy"), ("vx_mps", "vy_mps")]:
        assert not close(expected[a], expected[b]), (a, b)


def test_every_vrb_column_holds_its_quantity(small):
    result, out = small
    header, body = read(out / "vrb.csv")
    s = result.samples
    expected = {"t_s": s.t}
    coords = [("x", "m", s.vrb.position, 0), ("y", "m", s.vrb.position, 1), ("z", "m", s.vrb.position, 2),
              ("roll", "rad", s.vrb.angles, 0), ("pitch", "rad", s.vrb.angles, 1), ("yaw", "rad", s.vrb.angles, 2)]
    for coord, unit, src, a in coords:
        expected[f"{coord}_{unit}"] = src[0][:, a]
        for k in range(1, 5):
            expected[f"{coord}_d{k}_{unit}ps{'' if k == 1 else k}"] = src[k][:, a]
    assert header == ["t_s"] + [f"{c}_{u}" for c, u, _, _ in coords] + header[7:] and set(header) == set(expected)
    assert len(body) == s.t.size
    for name, values in expected.items():
        assert close(column(header, body, name), values), name


def test_every_tracking_column_holds_its_quantity(small, tmp_path):
    result, _ = small
    sim = simulate(result, SimulationSettings(control_rate_hz=200.0, disturbances=Disturbances.standard()))
    text = tracking_csv(sim, result.show.vehicle_names, 100.0)
    path = tmp_path / "tracking.csv"
    path.write_text(text)
    header, body = read(path)
    sel = np.arange(0, sim.t.size, 2)  # 200 Hz flown, 100 Hz written
    n_v = result.show.n_vehicles
    expected = {"t_s": np.repeat(sim.t[sel], n_v),
                "position_error_m": np.linalg.norm(sim.position[sel] - sim.planned[sel], axis=-1).ravel(),
                "attitude_error_deg": np.degrees(sim.attitude_error_rad[sel]).ravel()}
    for a, axis in enumerate("xyz"):
        expected[f"{axis}_plan_m"] = sim.planned[sel][..., a].ravel()
        expected[f"{axis}_m"] = sim.position[sel][..., a].ravel()
    for i in range(4):
        expected[f"f{i + 1}_n"] = sim.rotor_force_n[sel][..., i].ravel()
    assert set(header) == set(expected) | {"vehicle"}
    assert len(body) == sel.size * n_v
    for name, values in expected.items():
        assert close(column(header, body, name), values), name
    assert not close(expected["x_plan_m"], expected["x_m"])  # disturbed: the flight is not the plan
