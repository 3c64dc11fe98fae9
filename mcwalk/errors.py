"""The exception hierarchy of mcwalk.

Every error the package raises on purpose derives from :class:`McwalkError`. The command
line turns :class:`InputError` subclasses into exit code 2 with a one-line message, and
:class:`InfeasibleError` into exit code 1; anything else keeps its traceback.
"""

from __future__ import annotations

from typing import Any


class McwalkError(Exception):
    """Base class of every error raised by mcwalk."""


class InputError(McwalkError):
    """Bad user input: a scenario field, a command-line argument, a file (exit code 2)."""


class ScenarioError(InputError):
    """A scenario file is malformed.

    Attributes:
        field: Dotted path of the offending field, e.g. ``contacts[1].phases[0].end``.
        source: The file or built-in name the scenario came from.
    """

    def __init__(self, field: str, message: str, source: str = "") -> None:
        self.field = field
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}field '{field}': {message}")


class UnknownNameError(InputError):
    """A name (scenario, planner, body, ...) that is not one of the valid choices."""

    def __init__(self, kind: str, name: str, choices: list[str] | tuple[str, ...]) -> None:
        self.kind = kind
        self.name = name
        self.choices = tuple(choices)
        super().__init__(
            f"unknown {kind} '{name}'. Available {kind}s: {', '.join(self.choices)}"
        )


class LogError(InputError):
    """A log file that cannot be read (not MCAP, empty, missing attachments)."""


class SolverError(McwalkError):
    """A convex solver did not return a usable solution.

    Attributes:
        solver: Name of the solver (``osqp``, ``clarabel``, ...).
        status: The solver's own status string.
        problem: The problem that was being solved, for post-mortem (may be ``None``).
        result: The solver's raw result object, for post-mortem (may be ``None``).
    """

    def __init__(
        self, solver: str, status: str, message: str = "", problem: Any = None, result: Any = None
    ) -> None:
        self.solver = solver
        self.status = status
        self.problem = problem
        self.result = result
        text = f"{solver} failed with status '{status}'"
        super().__init__(f"{text}: {message}" if message else text)


class InfeasibleError(McwalkError):
    """The planner found no balanced solution (exit code 1).

    Attributes:
        steps: Indices of the time steps that stay infeasible.
        violations: The violation at each of those steps (planner-specific units).
    """

    def __init__(self, message: str, steps: list[int] | None = None,
                 violations: list[float] | None = None) -> None:
        self.steps = list(steps or [])
        self.violations = list(violations or [])
        super().__init__(message)


class ModelError(McwalkError):
    """The robot model cannot be built or loaded."""
