from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


@pytest.fixture(scope="session")
def paper_result():
    """The paper show solved once for the whole test session."""
    from vrbopt import load_show, solve_show

    return solve_show(load_show(PROBLEMS / "paper_airshow.yaml"))
