"""Exception types of vrbopt: one for bad input, one for solvers that fail."""

from __future__ import annotations


class VrbOptError(Exception):
    """Base class of every error vrbopt raises on purpose."""


class SpecError(VrbOptError):
    """A show spec is invalid. ``problems`` holds one line per problem, each naming its place."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


class SolverError(VrbOptError):
    """A solver did not return a valid solution (status read and reported)."""
