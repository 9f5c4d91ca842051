"""Many plans at once: :func:`solve_many` on Dask (``dask.distributed``).

``solve_many(items)`` solves Problems or scenario files on an embedded
:class:`~distributed.LocalCluster` (one worker process per core, one thread each), or on
any Dask cluster through a :class:`~distributed.Client` (``dask scheduler`` +
``dask worker``), and returns one :class:`BatchResult` per item, in input order::

    results = planner.solve_many(["models/se3_two_spheres.toml", problem], dt=0.02)
    [r.trajectory.cost for r in results if r.ok]

* A failing item (ProblemError, ScenarioError, SolverError, any exception, a task lost
  for good) becomes ``ok=False`` with its message; the batch goes on.
* A worker that dies mid-task: the scheduler re-runs its tasks on the other workers
  (up to ``distributed.scheduler.allowed-failures`` deaths, default 3); an exception that
  escapes the task (e.g. a worker out of memory while unpickling) is retried ``RETRIES``
  times (``Client.submit(retries=...)``).
* Threads: one worker process per core, one thread each, and the kernels on one thread
  (the embedded cluster sets ``NUMBA_NUM_THREADS=1`` and ``PLANNER_THREADS=1`` in its
  workers' environment; elsewhere a task runs the kernels on one thread unless one of
  those variables is set). A worker process runs one solve at a time even if it has
  several threads: the solvers' Python code holds the GIL, so threads in one process add
  no throughput (processes do).
* Each worker loads (or compiles, on a cold cache) the kernels once, with a tiny solve per
  group the batch's Problems use (SE(3) for scenario files) when it joins (:class:`WarmUp`,
  a worker plugin), not in its first task.
* Small items travel in chunks (one task solves several, ``CHUNK_SECONDS`` of work each),
  and about two tasks per worker thread are in flight at a time (a long batch does not
  flood the scheduler).
* Scenario files are read on the workers: give paths the workers can read (the embedded
  cluster shares this machine's files; relative paths are made absolute here).

The command line's ``planner batch`` (:mod:`planner.cli`) is built on :func:`iter_results`,
which yields the results as they arrive.
"""

from __future__ import annotations

import collections
import contextlib
import io
import logging
import os
import pathlib
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator

#: Client.submit(retries=...) of every task: re-runs of a task whose exception escaped it
RETRIES = 2
#: Seconds a worker that is closing waits for its running tasks, and the client for the scheduler
CLOSE_TIMEOUT = 20
#: Items are sent in chunks of about this many seconds of work (sized from the items done so
#: far; single items until the first result): Dask's cost per task (~1-3 ms of scheduler,
#: client and transfer time) would otherwise eat a 10 ms solve's gain
CHUNK_SECONDS = 0.25
#: at most this many items per task, and never more than 1/(2 x threads) of those left, so
#: that the last tasks end together
MAX_CHUNK = 64

_SOLVE_LOCK = threading.Lock()  # one solve at a time per worker process (see the module docstring)


@dataclass
class BatchResult:
    """One item's outcome.

    Attributes:
        ok: solved.
        trajectory: the :class:`~planner.trajectory.Trajectory` (None if not ok).
        error: the error message (None if ok), e.g. ``"SolverError: ..."``.
        seconds: wall time on the worker (reading the scenario file and solving) [s].
        name: the scenario's name, or ``problem-<index>`` for a Problem.
        worker: address of the worker that produced the result (None if none did).
    """

    ok: bool
    trajectory: Any | None
    error: str | None
    seconds: float
    name: str
    worker: str | None = None


@dataclass(frozen=True)
class Settings:
    """How the workers solve (and, for the command line, write) each item.

    ``method``/``dt`` None: the scenario file's ``[solver]`` value (``"direct"``/0.01 for a
    Problem); ``fast``: the file's ``[solver] fast_dt`` (default max(dt, 0.05 s)) before the
    ``dt`` override (as ``planner solve --fast``, :meth:`planner.Scenario.settings`);
    ``options``: keywords of :func:`planner.solve` (over the file's); ``render``: None, or the
    output switches of :func:`planner.app.write_outputs` (``html``, ``plots``, ``body``) to
    render each solved item's output folder on the worker and return its files' bytes.
    """

    method: str | None = "direct"
    dt: float | None = 0.01
    fast: bool = False
    options: dict = field(default_factory=dict)
    render: dict | None = None


# ------------------------------------------------------------------ worker side
def _message(exc: BaseException) -> str:
    from .errors import PlannerError

    text = str(exc) or repr(exc)
    if isinstance(exc, PlannerError):
        return f"{type(exc).__name__}: {text}"
    return f"{type(exc).__module__}.{type(exc).__name__}: {text}".removeprefix("builtins.")


def item_name(index: int, item: Any) -> str:
    """The name of an item before it is read: a scenario file's stem, ``problem-<index>``."""
    if isinstance(item, (str, os.PathLike)):
        return pathlib.Path(item).stem
    return f"problem-{index}"


@contextlib.contextmanager
def _one_thread():
    """This thread's kernels on one thread, unless PLANNER_THREADS or NUMBA_NUM_THREADS says
    otherwise (one worker process per core: helper threads would compete for the cores)."""
    if "PLANNER_THREADS" in os.environ or "NUMBA_NUM_THREADS" in os.environ:
        yield
        return
    from . import kernels

    use = getattr(kernels, "use_threads", None)
    if use is None:  # kernels without their own thread control: numba's threads
        import numba

        numba.set_num_threads(1)
        yield
        return
    with use(1):
        yield


def _worker_address() -> str | None:
    try:
        from distributed import get_worker

        return get_worker().address
    except Exception:  # not on a worker (called directly)
        return None


def _prepare(index: int, item: Any, s: Settings):
    """(problem, method, dt, options, name, view) of one item."""
    from .problem import Problem

    if isinstance(item, Problem):
        return (item, s.method or "direct", 0.01 if s.dt is None else s.dt, dict(s.options),
                item_name(index, item), {})
    if isinstance(item, (str, os.PathLike)):
        from .app import scenario_settings
        from .scenario import load_scenario

        sc = load_scenario(item)
        method, dt, options = scenario_settings(sc, s.method, s.dt, s.fast, s.options)
        return sc.problem, method, dt, options, sc.name, dict(sc.view)
    from .errors import ProblemError

    raise ProblemError(f"items[{index}]: expected a planner.Problem or a scenario file path, "
                       f"got {type(item).__name__}")


def _render(problem, traj, name: str, seconds: float, view: dict, render: dict) -> dict[str, bytes]:
    """The output folder of ``planner solve`` (:func:`planner.app.write_outputs`), rendered in
    a temporary folder here and returned as {file name: bytes}."""
    import tempfile

    from .app import write_outputs

    body = render.get("body") or view.get("body", "auto")
    with tempfile.TemporaryDirectory(prefix="planner-batch-") as tmp:
        _, files, _ = write_outputs(problem, traj, tmp, name, seconds, body=body,
                                    html=render.get("html", True), plots=render.get("plots", True),
                                    fps=float(view.get("fps", 30.0)), stream=io.StringIO())
        return {pathlib.Path(f).name: pathlib.Path(f).read_bytes() for f in files}


def run_item(index: int, item: Any, settings: Settings) -> tuple[BatchResult, dict | None]:
    """Solve one item (the task run on a worker): (result, rendered files or None).

    Never raises for a bad item: the error is the result."""
    name = item_name(index, item)
    worker = _worker_address()
    with _SOLVE_LOCK, _one_thread():
        t0 = time.perf_counter()
        try:
            problem, method, dt, options, name, view = _prepare(index, item, settings)
            from .solve import solve

            traj = solve(problem, method=method, dt=dt, **options)
        except Exception as exc:
            return BatchResult(False, None, _message(exc), time.perf_counter() - t0, name, worker), None
        seconds = time.perf_counter() - t0
        files = None
        if settings.render is not None:
            try:
                files = _render(problem, traj, name, seconds, view, settings.render)
            except Exception as exc:
                return BatchResult(False, None, f"writing the outputs: {_message(exc)}", seconds, name,
                                   worker), None
    return BatchResult(True, traj, None, seconds, name, worker), files


def run_chunk(indices: list[int], items: list, settings: Settings) -> list[tuple]:
    """Solve several items in one task: ``[(index, result, files, seconds in the task)]``."""
    out = []
    for i, item in zip(indices, items):
        t0 = time.perf_counter()
        res, files = run_item(i, item, settings)
        out.append((i, res, files, time.perf_counter() - t0))
    return out


def _tiny_problem(kernel_id: int):
    """A small problem on the group of the compiled kernels ``kernel_id`` (0 Euclidean,
    1 SO(3), 2 SE(2), 3 SE(3)), with an obstacle."""
    import numpy as np

    from .groups import SE2, SE3, SO3, Euclidean
    from .obstacles import ForbiddenOrientation, Sphere
    from .problem import Problem

    z3, z6 = np.zeros(3), np.zeros(6)
    if kernel_id == 0:
        return Problem(Euclidean(3), [0.0, 1.0], [z3, np.array([1.0, 0.0, 0.0])], z3, z3, sigma=0.5,
                       obstacles=[Sphere([0.5, 2.0, 0.0], 0.5, 0.1)])
    if kernel_id == 1:
        c, s = np.cos(0.5), np.sin(0.5)
        R1 = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        Q = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # a half turn about x
        return Problem(SO3(), [0.0, 1.0], [np.eye(3), R1], z3, z3, sigma=0.5,
                       obstacles=[ForbiddenOrientation(Q, 0.1, 0.2)])
    if kernel_id == 2:
        return Problem(SE2(), [0.0, 1.0], [z3, np.array([1.0, 0.0, 0.3])], z3, z3, sigma=0.5,
                       obstacles=[Sphere([0.5, 2.0], 0.5, 0.1)])
    g = np.eye(4)
    g[:3, 3] = [1.0, 0.0, 0.0]
    sp = SE3()
    return Problem(sp, [0.0, 1.0], [sp.to_user_point(np.eye(4)), sp.to_user_point(g)], z6, z6,
                   sigma=0.5, obstacles=[Sphere([0.5, 2.0, 0.0], 0.5, 0.1)])


def kernel_groups(items) -> tuple[int, ...]:
    """The compiled kernels' groups (``Space.kernel_id``) the Problems among ``items`` use;
    SE(3) when there are none (scenario files are read on the workers)."""
    from .problem import Problem

    ids = {it.space.kernel_id for it in items if isinstance(it, Problem)}
    ids = tuple(sorted(i for i in ids if i in (0, 1, 2, 3)))
    return ids or (3,)


def warm_up(groups=(3,)) -> float:
    """Load the direct method's kernels of ``groups`` (see :func:`kernel_groups`) in this
    process with a tiny solve each; returns the time [s]. On a cold cache the solve starts
    the background build instead (:mod:`planner.compiled`: one per installation, so
    workers sharing it start one between them) and the worker solves with the numpy
    reference until it is done (``PLANNER_COMPILE=wait``: compile here first)."""
    from .solve import solve

    t0 = time.perf_counter()
    with _SOLVE_LOCK, _one_thread():
        for gid in groups:
            solve(_tiny_problem(gid), dt=0.1)
    return time.perf_counter() - t0


def _make_warm_up():
    from distributed import WorkerPlugin

    class WarmUp(WorkerPlugin):
        """Worker plugin: :func:`warm_up` of ``groups`` once when a worker joins (off its
        event loop, so it keeps answering the scheduler while the kernels load).
        Idempotent: registering it again for the same groups does nothing."""

        idempotent = True

        def __init__(self, groups=(3,)):
            self.groups = tuple(groups)
            self.name = "planner-warm-up-" + "-".join(map(str, self.groups))

        async def setup(self, worker) -> None:
            import asyncio

            if worker.state.nthreads > 1:
                logging.getLogger("planner.batch").warning(
                    "worker %s has %d threads: its solves run one at a time (the GIL); start "
                    "workers with --nthreads 1 and one process per core (--nworkers -1)",
                    worker.address, worker.state.nthreads)
            try:
                await asyncio.get_running_loop().run_in_executor(None, warm_up, self.groups)
            except Exception:  # a broken install shows up in the tasks' results
                logging.getLogger("planner.batch").exception("planner warm-up failed")

    WarmUp.__module__ = __name__
    WarmUp.__qualname__ = "WarmUp"
    return WarmUp


def __getattr__(name: str):
    # ``WarmUp`` subclasses distributed.WorkerPlugin: built on first use, so that ``import
    # planner`` does not import dask (pickled by reference as planner.batch.WarmUp)
    if name == "WarmUp":
        cls = globals()["WarmUp"] = _make_warm_up()
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ------------------------------------------------------------------ client side
def local_cluster(n_workers: int | None = None):
    """The embedded cluster: ``n_workers`` (default: the cores) worker processes with one
    thread each and the kernels on one thread (``NUMBA_NUM_THREADS=1``,
    ``PLANNER_THREADS=1``), on 127.0.0.1, no dashboard."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1,
                        processes=True, host="127.0.0.1", dashboard_address=None,
                        worker_dashboard_address=None, env={"NUMBA_NUM_THREADS": "1", "PLANNER_THREADS": "1"},
                        silence_logs=logging.CRITICAL,
                        # no dashboard reads the workers' statistical profiler: spare its 10 ms samples
                        config={"distributed.worker.profile.enabled": False})


class _Progress:
    """tqdm bar on stderr: done / failed / running, rate, ETA."""

    def __init__(self, total: int, enabled: bool | None, client):
        from tqdm.auto import tqdm

        if enabled is None:
            enabled = sys.stderr.isatty()
        self.client = client
        self.failed = 0
        self._last = 0.0
        self._running: int | None = None
        self.bar = tqdm(total=total, file=sys.stderr, disable=not enabled, unit="plan",
                        dynamic_ncols=True, desc="batch")

    def running(self) -> int | None:
        try:
            return sum(len(v) for v in self.client.processing().values())
        except Exception:
            return None

    def update(self, res: BatchResult) -> None:
        if self.bar.disable:
            return
        self.failed += not res.ok
        now = time.monotonic()
        if now - self._last > 0.5 or self.bar.n + 1 >= self.bar.total:
            self._last = now
            self._running = self.running() if self.bar.n + 1 < self.bar.total else 0
        run = "" if self._running is None else f", running={self._running}"
        self.bar.set_postfix_str(f"failed={self.failed}{run}", refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def echo(msg: str, file=None) -> None:
    """Print a line without breaking the progress bar."""
    from tqdm.auto import tqdm

    tqdm.write(msg, file=file or sys.stdout)


def _absolute(item):
    if isinstance(item, (str, os.PathLike)):
        return pathlib.Path(item).expanduser().absolute()
    return item


def _threads(client, default: int = 1) -> int:
    """The cluster's worker threads (``default`` if the scheduler does not answer)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:
        return default


def iter_results(items: Iterable, settings: Settings | None = None, client=None,
                 n_workers: int | None = None, progress: bool | None = False,
                 warm: bool = True) -> Iterator[tuple[int, BatchResult, dict | None]]:
    """Submit every item and yield ``(index, result, files)`` as each one completes.

    Args:
        items: Problems or scenario-file paths.
        settings: :class:`Settings` (default: direct, dt = 0.01).
        client: a ``dask.distributed.Client``; None starts :func:`local_cluster` with
            ``n_workers`` (default one per core, no more than the items), closed when the
            iteration ends (also on an exception, Ctrl-C, or a consumer that stops early).
        progress: True: a progress bar on stderr; None: only on a terminal; False: none.
        warm: register :class:`WarmUp` on the workers first.

    Each index is yielded exactly once; the tasks still pending when the iteration stops
    are cancelled.
    """
    from distributed import Client, as_completed
    from distributed.protocol import pickle as dask_pickle

    settings = settings or Settings()
    items = [_absolute(it) for it in items]
    if not items:
        return
    cluster = None
    own = client is None
    futures: dict[str, Any] = {}
    bar = None
    try:
        if own:
            cluster = local_cluster(n_workers or min(os.cpu_count() or 1, len(items)))
            client = Client(cluster, set_as_default=False)
        if warm:
            plugin = sys.modules[__name__].WarmUp(kernel_groups(items))
            client.register_plugin(plugin, name=plugin.name)
        threads, asked = _threads(client), time.monotonic()
        pending = collections.deque(range(len(items)))
        rejected: list[tuple[int, BatchResult]] = []  # items that cannot be sent
        bar = _Progress(len(items), progress, client)
        done, busy = 0, 0.0  # items finished and their seconds in the tasks (chunk sizing)
        ac = as_completed(loop=client.loop)

        def submit() -> None:
            mean = busy / done if done else None
            size = 1 if mean is None else int(CHUNK_SECONDS / max(mean, 1e-4))
            size = max(1, min(size, MAX_CHUNK, -(-len(pending) // (2 * threads))))
            idx = [pending.popleft() for _ in range(min(size, len(pending)))]
            try:
                fut = client.submit(run_chunk, idx, [items[i] for i in idx], settings, pure=False,
                                    retries=RETRIES)
            except Exception:  # an item that cannot be pickled fails alone, with the plain reason
                good = []
                for i in idx:
                    try:
                        dask_pickle.dumps(items[i])
                        good.append(i)
                    except Exception as exc:
                        rejected.append((i, BatchResult(
                            False, None, f"cannot send to the workers: {_message(exc)}",
                            float("nan"), item_name(i, items[i]))))
                if len(good) == len(idx):  # not the items' fault
                    raise
                pending.extendleft(reversed(good))
                return
            futures[fut.key] = (fut, idx)
            ac.add(fut)

        def fill():
            while pending and len(futures) < 2 * threads:
                submit()
            while rejected:
                i, res = rejected.pop(0)
                bar.update(res)
                yield i, res, None

        yield from fill()
        for fut in ac:
            _, idx = futures.pop(fut.key)
            try:
                rows = fut.result()
            except Exception as exc:  # KilledWorker (lost too often), an escaped exception
                rows = [(i, BatchResult(False, None, _message(exc), float("nan"),
                                        item_name(i, items[i])), None, 0.0) for i in idx]
            fut.release()
            for i, res, files, sec in rows:
                done += 1
                busy += sec
            if pending and time.monotonic() - asked > 2.0:  # workers may join or leave
                threads, asked = _threads(client, threads), time.monotonic()
            rejects = list(fill())
            for i, res, files, _ in rows:
                bar.update(res)
                yield i, res, files
            yield from rejects
    finally:
        if bar is not None:
            bar.close()
        if futures and client is not None:
            try:
                client.cancel([f for f, _ in futures.values()])
            except Exception:
                pass
        if own:
            if client is not None:
                client.close(timeout=CLOSE_TIMEOUT)
            if cluster is not None:
                cluster.close(timeout=CLOSE_TIMEOUT)


def solve_many(items: Iterable, method: str | None = "direct", dt: float | None = 0.01, client=None,
               progress: bool | None = False, **options) -> list[BatchResult]:
    """Solve many problems on Dask; one :class:`BatchResult` per item, in input order.

    Args:
        items: :class:`planner.Problem` objects or scenario-file paths (str or Path; read on
            the workers by :func:`planner.load_scenario`, so they must be readable there).
        method, dt, **options: as :func:`planner.solve`. For a scenario file they override
            its ``[solver]`` table; ``method=None``/``dt=None`` keep the file's values.
        client: a ``dask.distributed.Client``, or None for an embedded ``LocalCluster``
            (one worker process per core, one thread each, 127.0.0.1, no dashboard),
            started here and closed afterwards.
        progress: True: a progress bar on stderr (done, failed, running, rate, ETA); None:
            only when stderr is a terminal; False: none.

    Returns:
        ``list[BatchResult]``: ``.ok``, ``.trajectory`` (or None), ``.error`` (or None),
        ``.seconds`` (on the worker), ``.name``. A failing item never raises.
    """
    items = list(items)
    out: list[BatchResult | None] = [None] * len(items)
    settings = Settings(method=method, dt=dt, options=dict(options))
    for i, res, _ in iter_results(items, settings, client=client, progress=progress):
        out[i] = res
    return out  # type: ignore[return-value]


__all__ = ["BatchResult", "Settings", "solve_many", "iter_results", "run_item", "run_chunk", "local_cluster",
           "warm_up", "kernel_groups", "item_name", "echo", "RETRIES"]  # and WarmUp (built on first use)
