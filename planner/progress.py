"""Progress of the iterative solvers: one report per iteration, to logging and to a callback.

Every solver loop calls :func:`report` once per iteration with an :class:`Iteration`
(solver label, iteration number, J, residual, step, line-search α) and the line it used
to print. The report goes

* to the ``"planner"`` logger (``logging.getLogger("planner")``) at INFO: silent unless
  the application configures logging, e.g. ``logging.basicConfig(level=logging.INFO)``;
* with ``verbose=True``, also to stdout as the bare line (the solvers' visible
  per-iteration output): the record is handled by :data:`VERBOSE_HANDLER`, a
  ``logging.Handler`` writing ``%(message)s`` to the current ``sys.stdout``. It is
  attached to the record only when verbose, so the logger's level and handlers are never
  changed;
* to the callback given to ``planner.solve(problem, callback=f)``: ``f(info)`` is called
  with the :class:`Iteration` in the thread that solves. The callback is held in a
  context variable for the duration of the solve (:func:`callback_scope`), so concurrent
  solves in other threads or Dask tasks each see their own, and nested solves (explore,
  time optimisation, guesses) report to the same callback.

A callback that raises aborts the solve with its exception (e.g. to stop early).
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from .errors import ProblemError

#: the package's logger; per-iteration reports are INFO records of it
logger = logging.getLogger("planner")


@dataclass(frozen=True)
class Iteration:
    """One iteration of a solver, as reported to a callback.

    Attributes:
        solver: the reporting loop (``"direct"``, ``"shooting"``, ``"paper"``,
            ``"unicycle shooting"``, ``"explore"``, or the label of a ladder level such as
            ``"direct dt=0.04"``).
        iteration: the iteration number within that loop (from 0 or 1, as printed).
        cost: the discrete cost J, or None if the loop does not compute it.
        residual: the loop's convergence measure: the max constraint defect |c| (SQP),
            the max shooting defect, the max end-point error (paper), or None.
        step: the norm of the Newton step, or None.
        alpha: the line-search step length accepted, or None.
        message: the line printed when ``verbose=True``.
    """

    solver: str
    iteration: int
    cost: float | None = None
    residual: float | None = None
    step: float | None = None
    alpha: float | None = None
    message: str = ""


class _StdoutHandler(logging.Handler):
    """Writes ``%(message)s`` to the ``sys.stdout`` of the moment (so pytest's capsys and
    ``contextlib.redirect_stdout`` see it)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            stream = sys.stdout
            stream.write(self.format(record) + "\n")
            stream.flush()
        except Exception:  # noqa: BLE001  (logging's own contract: never raise from emit)
            self.handleError(record)


#: the handler of ``verbose=True`` output (stdout, the bare message)
VERBOSE_HANDLER: logging.Handler = _StdoutHandler(logging.INFO)
VERBOSE_HANDLER.setFormatter(logging.Formatter("%(message)s"))

_CALLBACK: contextvars.ContextVar[Callable[[Iteration], object] | None] = contextvars.ContextVar(
    "planner_progress_callback", default=None)


@contextlib.contextmanager
def callback_scope(callback: Callable[[Iteration], object] | None) -> Iterator[None]:
    """Within the block, :func:`report` also calls ``callback(info)`` (None: keep the
    enclosing scope's callback, if any).

    Raises:
        ProblemError: ``callback`` is neither None nor callable.
    """
    if callback is None:
        yield
        return
    if not callable(callback):
        raise ProblemError(f"callback: expected a callable f(info) or None, got {callback!r}")
    token = _CALLBACK.set(callback)
    try:
        yield
    finally:
        _CALLBACK.reset(token)


def report(solver: str, iteration: int, message: str, *, cost: float | None = None,
           residual: float | None = None, step: float | None = None,
           alpha: float | None = None, verbose: bool = False) -> None:
    """Report one iteration: an INFO record of the ``"planner"`` logger, the line on stdout
    if ``verbose``, and the current callback's call (see the module docstring)."""
    to_log = logger.isEnabledFor(logging.INFO)
    if to_log or verbose:
        record = logger.makeRecord(logger.name, logging.INFO, __file__, 0, message, (), None,
                                   func=solver)
        if to_log:
            logger.handle(record)
        if verbose:
            VERBOSE_HANDLER.handle(record)
    callback = _CALLBACK.get()
    if callback is not None:
        callback(Iteration(solver, int(iteration), _num(cost), _num(residual), _num(step),
                           _num(alpha), message))


def _num(x) -> float | None:
    return None if x is None else float(x)
