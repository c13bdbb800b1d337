"""Progress of long stages (transitions, sampling and checks, fits, the closed loop) on stderr.

Shown only when stderr is a terminal (tqdm decides, ``disable=None``), never with ``--quiet``;
bars are cleared when a stage ends, so what is printed afterwards is unchanged.
"""

from __future__ import annotations

import sys

from tqdm import tqdm

#: Set by the command line's ``--quiet``: no progress at all.
QUIET = False


def progress(iterable=None, *, total: int | None = None, desc: str = "") -> tqdm:
    """A progress bar over ``iterable`` (or ``total`` steps updated by hand)."""
    return tqdm(iterable, total=total, desc=desc, leave=False, file=sys.stderr, disable=True if QUIET else None)
