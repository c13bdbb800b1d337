"""Closed-loop flight of a planned show.

``plant`` (the true vehicles' rigid-body dynamics), ``controller`` (the geometric SE(3)
controller with feed-forward), ``disturbances`` (wind, gusts, model errors, noise),
``closed_loop`` (:func:`simulate`) and ``metrics`` (tracking errors, flown separation).
"""

from .closed_loop import SimulationResult, SimulationSettings, simulate
from .disturbances import Disturbances
from .metrics import SeparationReport, closed_loop_separation, summary
from .plant import Plant

__all__ = ["Disturbances", "Plant", "SeparationReport", "SimulationResult", "SimulationSettings",
           "closed_loop_separation", "simulate", "summary"]
