"""Error tree of the planner.

``PlannerError`` is the base class. ``ProblemError`` (a ``ValueError``) is raised for
inadmissible or malformed input and names the offending field and value.
``SolverError`` is raised when a solver cannot produce a valid trajectory; it carries
the diagnostics (iterations, residual, cost history) as attributes.
"""

from __future__ import annotations

from dataclasses import dataclass, field


class PlannerError(Exception):
    """Base class of every error raised by planner."""


class ProblemError(PlannerError, ValueError):
    """Inadmissible or malformed input. The message names the offending item."""


@dataclass
class SolverDiagnostics:
    """What a solver did before it gave up.

    Attributes:
        method: solver name.
        iterations: iterations performed.
        residual: last stationarity / defect norm.
        cost_history: J after each accepted iteration.
        message: human-readable reason.
    """

    method: str = ""
    iterations: int = 0
    residual: float = float("nan")
    cost_history: list[float] = field(default_factory=list)
    message: str = ""


class SolverError(PlannerError, RuntimeError):
    """The solver could not produce a valid trajectory.

    Attributes:
        diagnostics: a :class:`SolverDiagnostics` with iterations, residual and cost
            history.
    """

    def __init__(self, message: str, diagnostics: SolverDiagnostics | None = None):
        self.diagnostics = diagnostics or SolverDiagnostics(message=message)
        d = self.diagnostics
        full = (
            f"{message} [method={d.method}, iterations={d.iterations}, "
            f"residual={d.residual:.3e}, last costs={[round(c, 6) for c in d.cost_history[-3:]]}]"
        )
        super().__init__(full)
