"""Everything vrbopt writes.

``files`` (the one atomic writer), ``tables`` (setpoints, VRB table, plan, diagnostics, tracking),
``summary`` (the lines the command line prints), ``crazyflie`` and ``skybrush`` (exports for real
vehicle stacks, with their readers) and ``figures`` (the only matplotlib importer).
"""

from .files import write_atomic
from .tables import SETPOINT_COLUMNS, TRACKING_COLUMNS, vrb_columns, write_outputs

__all__ = ["SETPOINT_COLUMNS", "TRACKING_COLUMNS", "vrb_columns", "write_atomic", "write_outputs"]
