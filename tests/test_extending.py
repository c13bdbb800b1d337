"""Extension points: a transition method and an export format are each one module and one
registration; the spec, the command line and its help take them up with no other edit."""

from __future__ import annotations

import json

import pytest
import yaml
from conftest import PROBLEMS

from vrbopt import load_show, solve_show
from vrbopt.cli import _parser, main
from vrbopt.outputs import format_template, formats
from vrbopt.outputs.format_template import linear_clearance
from vrbopt.transitions import registry, template


@pytest.fixture
def with_template():
    """The template method and format registered for one test, then removed."""
    registry.register(template.ENTRY)
    formats.register(format_template.PositionsCsv())
    yield
    registry.REGISTRY.pop("template")
    registry.VERSION[0] += 1
    formats.FORMATS.pop("template")


def _spec(tmp_path, **transition):
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    data["sequence"][1].update(transition)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path, data


def test_a_registered_method_is_accepted_by_the_spec_and_the_cli(tmp_path, with_template, capsys):
    path, data = _spec(tmp_path, method="template")
    data["transitions"] = {"template": {"lift_m": 0.05}}
    path.write_text(yaml.safe_dump(data))
    result = solve_show(load_show(path))
    (name, outcome), = result.diagnostics.transitions.values()
    assert name == "template" and outcome.ok
    # the lift reached the plan: mid-transition the vehicles are 5 cm above their straight path
    phase = result.phases[1].phase
    mid = 0.5 * (phase.start_s + phase.end_s)
    assert result.local(mid)[:, 2] == pytest.approx([0.05, 0.05], abs=1e-12)
    # its options are validated like any other
    data["transitions"] = {"template": {"lift_m": 99}}
    path.write_text(yaml.safe_dump(data))
    assert main(["validate", str(path)]) == 2
    assert "transitions.template.lift_m" in capsys.readouterr().err
    assert main(["compare", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(tmp_path / "c"), "--methods",
                 "straight,template", "--no-figures"]) == 0
    assert "template" in (tmp_path / "c" / "comparison.txt").read_text()
    assert "template" in _subcommand_help("compare")


def test_an_unregistered_method_is_named(tmp_path, capsys):
    path, _ = _spec(tmp_path, method="template")
    assert main(["validate", str(path)]) == 2
    assert "unknown transition method 'template' (choose from straight, vector_field, optimized, scp)" in capsys.readouterr().err


def _subcommand_help(name):
    parser = _parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices[name].format_help()


def test_a_registered_format_is_accepted_by_the_cli_and_certified(tmp_path, with_template, capsys):
    assert "template" in _subcommand_help("export") and "--template-rate" in _subcommand_help("export")
    out = tmp_path / "t"
    assert main(["export", str(PROBLEMS / "two_vehicle.yaml"), "--format", "template", "--out", str(out),
                 "--template-rate", "20"]) == 0
    assert capsys.readouterr().out.startswith("OK: two_vehicle: the plan and the exported positions pass")
    rows = (out / "positions.csv").read_text().splitlines()
    assert rows[0] == "t_s,vehicle,x_m,y_m,z_m" and len(rows) == 1 + 2 * (12 * 20 + 1)
    assert json.loads((out / "template_report.json").read_text())["passed"] is True
    assert main(["export", str(PROBLEMS / "two_vehicle.yaml"), "--format", "template", "--out", str(out),
                 "--template-rate", "5000"]) == 2
    assert "--template-rate: 5000 must be in 0.1..1000" in capsys.readouterr().err


def test_the_linear_certificate_finds_a_crossing_between_samples():
    """Two vehicles swap through each other between two samples: the samples are 2 m apart, the
    straight segments meet at the midpoint."""
    import numpy as np

    t = np.array([0.0, 1.0])
    pos = np.array([[[-1.0, 0, 0], [1.0, 0, 0]], [[1.0, 0, 0], [-1.0, 0, 0]]])
    (v,) = linear_clearance(t, pos, np.array([0.1, 0.1]), ["a", "b"])
    assert v.time_s == pytest.approx(0.5) and v.value == pytest.approx(0.0) and v.limit == pytest.approx(0.2)
    assert linear_clearance(t, pos + np.array([[[0, 0, 0], [0, 0.3, 0]]]), np.array([0.1, 0.1]), ["a", "b"]) == []


def test_six_rotors_are_refused_with_the_reason(tmp_path, capsys):
    data = yaml.safe_load((PROBLEMS / "two_vehicle.yaml").read_text())
    data["vehicle"]["layout"] = "hex"
    path = tmp_path / "hex.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "vehicle.layout: a 6-rotor layout: vrbopt flies quadrotors only" in err
