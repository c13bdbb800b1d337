"""Exception types of vrbopt: bad input (a spec or an option), and solvers that fail.

``VrbOptError`` is the base of every error raised on purpose. ``InputError`` and its two kinds
(``SpecError`` for a show spec or a problem's data, ``UsageError`` for command-line options)
carry one line per problem, each naming its place; they subclass ``ValueError`` so that library
callers that catch ``ValueError`` keep working. ``SolverError`` says a solver did not return a
valid solution, with its status. ``ExecutionError`` says the workers running the work were
lost during a run.
"""

from __future__ import annotations


class VrbOptError(Exception):
    """Base class of every error vrbopt raises on purpose."""


class InputError(VrbOptError, ValueError):
    """Bad input. ``problems`` holds one line per problem, each naming its place."""

    #: What the command line prints before the problems ("invalid spec: 2 problems").
    kind = "invalid input"

    def __init__(self, problems: list[str] | str):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class SpecError(InputError):
    """A show spec, or the data of a problem built from it, is invalid."""

    kind = "invalid spec"


class UsageError(InputError):
    """A command-line option is invalid (the problem names the flag)."""

    kind = "invalid options"


class SolverError(VrbOptError):
    """A solver did not return a valid solution (status read and reported)."""


class ExecutionError(VrbOptError):
    """The machinery that runs the work failed during a run: a local worker process died, or a
    Dask cluster was lost or stopped answering. One line says what happened; nothing is published."""
