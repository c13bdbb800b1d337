"""The ``vrbopt`` command's entry point: signal handlers first, then the heavy imports.

Loading numpy, SciPy and CasADi takes a second or two. A Ctrl-C or a SIGTERM in that time must
end the command like one during the work: exit 130 (SIGINT) or 143 (SIGTERM), one line on stderr,
nothing published, no traceback. So the handlers are installed here, before :mod:`vrbopt.cli` is
imported; ``import vrbopt`` itself is light (its names load on first use).
"""

from __future__ import annotations

import signal
import sys

from .signals import Interrupted, install_handlers

__all__ = ["Interrupted", "exit_code", "install_handlers", "main", "run"]


def exit_code(exc: KeyboardInterrupt) -> int:
    """128 + the signal's number, as shells report it (SIGINT when not told)."""
    return 128 + getattr(exc, "signum", signal.SIGINT)


def main(argv: list[str] | None = None) -> int:
    install_handlers()
    try:
        from .cli import main as cli_main

        return cli_main(argv)
    except KeyboardInterrupt as exc:  # during the imports, or between the CLI's own handlers
        print("interrupted: nothing was published", file=sys.stderr)
        return exit_code(exc)


def run() -> None:
    """Console-script entry: exit with :func:`main`'s code."""
    sys.exit(main())
