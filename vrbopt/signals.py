"""SIGINT and SIGTERM as exceptions, and sections they may not interrupt half-way.

The command line (:mod:`vrbopt.entry`) turns both signals into :class:`Interrupted`, raised in the
main thread, so every ``with`` block unwinds (staging folders removed, workers stopped). A few
steps must not be cut in the middle: spawning a worker process writes its start-up message down a
pipe, and a child whose message was cut prints a traceback (``EOFError``) on the command's stderr.
Inside :func:`deferred` a signal is remembered and raised when the section ends. (Blocking the
signal with ``pthread_sigmask`` is not enough: a native thread that does not block it receives it,
and Python runs the handler in the main thread anyway.)
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; ``signum`` says which. A KeyboardInterrupt, so every ``with``
    block unwinds as for Ctrl-C."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


_state = {"depth": 0, "pending": 0}


def _raise(signum: int, frame) -> None:
    if _state["depth"]:
        _state["pending"] = _state["pending"] or signum
        return
    raise Interrupted(signum)


def install_handlers() -> None:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the main thread (deferred inside
    :func:`deferred`)."""
    signal.signal(signal.SIGINT, _raise)
    signal.signal(signal.SIGTERM, _raise)


@contextmanager
def deferred() -> Iterator[None]:
    """A section a signal may not cut: one that arrives in it is raised when it ends."""
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
        if not _state["depth"] and _state["pending"]:
            signum, _state["pending"] = _state["pending"], 0
            raise Interrupted(signum)


def interruptible(fn, *args):
    """``fn(*args)`` in a helper thread, waited for in short slices, so that a signal is handled
    at once in the main thread: for long native calls that release the GIL (SciPy's assignment
    of 10,000 vehicles runs for minutes, and Python runs signal handlers only between bytecodes
    of the main thread). The helper is a daemon: an interrupted command does not wait for it."""
    out: dict = {}

    def run() -> None:
        try:
            out["value"] = fn(*args)
        except BaseException as exc:  # handed to the caller
            out["error"] = exc

    helper = threading.Thread(target=run, daemon=True, name="vrbopt-native")
    helper.start()
    while helper.is_alive():
        helper.join(0.1)
    if "error" in out:
        raise out["error"]
    return out["value"]
