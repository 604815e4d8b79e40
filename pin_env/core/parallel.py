"""Worker processes for the core's independent tasks, safe in any host process.

The batched computations of the core (:func:`~pin_env.core.speed.sync_speeds`,
:func:`~pin_env.core.ranking.rank_pinnings`, the sparse path) split their candidates
into chunks; :func:`map_tasks` runs the chunks in worker processes and returns their
results in order. Every chunk is computed by the same function either way, so the
results are bit-identical to a serial run.

Public interface
----------------
* :func:`resolve_n_jobs` ``(n_jobs, work_seconds, tasks) -> int``: how many processes
  (the cost model: ``n_jobs=None`` is serial below :data:`PARALLEL_MIN_SECONDS` of
  estimated single-core work, and below :data:`COLD_START_SECONDS` while no worker is
  running, since starting them costs about half a second).
* :func:`map_tasks` ``(function, args_list, workers) -> list``: ``[function(*a) for a
  in args_list]``, over ``workers`` processes (serially where that is not allowed).
* :func:`shutdown`: stop the workers (they are started again when needed).
* :func:`parallel_allowed`, :func:`available_cores`, :func:`check_n_jobs`.

Safety in the host process
--------------------------
* **Fresh interpreters, not forks.** A worker is ``sys.executable`` started with
  :mod:`subprocess` (fork + exec), which runs :func:`worker_main`. It inherits no
  threads, locks, pools or open files of the host, and it does not re-import the
  host's ``__main__`` (scripts need no ``if __name__ == "__main__"`` guard). Tasks and
  results travel pickled over the worker's stdin and stdout pipes (pin_env's own
  functions and arrays, between pin_env's own processes; nothing from outside is
  unpickled). BLAS is limited to one thread in every worker.
* **Never in a daemonic process** (Gymnasium's ``AsyncVectorEnv`` and SB3's
  ``SubprocVecEnv`` workers, ``multiprocessing.Pool`` workers; the host already runs
  one process per core there) **and never inside a worker**: :func:`map_tasks` runs
  serially.
* **Never inherited across fork.** ``os.register_at_fork`` makes a forked child forget
  its parent's workers (it closes its copies of their pipes); the child starts its own
  if it needs them.
* **Stopped** at interpreter exit (``atexit``) and when the last open environment with
  ``n_jobs != 1`` closes (its ``close()`` calls :func:`shutdown`).
* **No orphans.** Every worker watches its parent (every
  :data:`PARENT_POLL_SECONDS`) and the task pipe, and exits when either goes, even in
  the middle of a task; so a killed host (SIGKILL, ``os._exit`` in a
  ``multiprocessing`` child) leaves nothing behind, and no worker keeps a pipeline's
  stdout open.
* **Interrupts.** Workers ignore SIGINT, so a terminal's Ctrl-C reaches only the host;
  any exception while the host waits (``KeyboardInterrupt`` included) kills the
  workers at once and is re-raised: a Ctrl-C stops a parallel computation within
  milliseconds of the host seeing it.
* A worker that dies raises :class:`~pin_env.errors.PinEnvError` naming its exit
  status; the next call starts new workers.

Not available where ``os.name != "posix"`` (the pipes are waited on with ``select``):
serial there. Forcing serial everywhere: ``n_jobs=1``.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any

from pin_env.checks import check_n_jobs
from pin_env.errors import PinEnvError

__all__ = [
    "COLD_START_SECONDS",
    "PARALLEL_MIN_SECONDS",
    "PARENT_POLL_SECONDS",
    "available_cores",
    "check_n_jobs",
    "map_tasks",
    "parallel_allowed",
    "resolve_n_jobs",
    "running_workers",
    "shutdown",
    "worker_main",
]

#: ``n_jobs=None`` runs serially when the estimated single-core work is below this many seconds ...
PARALLEL_MIN_SECONDS = 0.25
#: ... or below this many while no worker is running (starting one imports numpy, scipy and pin_env).
COLD_START_SECONDS = 1.5
#: How often a worker checks that its parent is alive (seconds).
PARENT_POLL_SECONDS = 0.2
#: How long :func:`shutdown` waits for a worker to finish after closing its pipe, before killing it.
_EXIT_WAIT_SECONDS = 1.0
#: The environment variables that keep BLAS/OpenMP to one thread in a worker.
_ONE_THREAD_ENV = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)
_HEADER = struct.Struct("<Q")
#: A worker's program: SIGINT is ignored before anything is imported (the host handles Ctrl-C).
_WORKER_COMMAND = (
    "import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "from pin_env.core.parallel import worker_main; worker_main()"
)

_in_worker = False


# --- the cost model -----------------------------------------------------------------------------
def available_cores() -> int:
    """CPU cores this process may use (``os.sched_getaffinity`` where available)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def parallel_allowed() -> bool:
    """Whether this process may start workers: not a daemonic process, not a worker, POSIX."""
    return (
        not _in_worker and os.name == "posix" and not multiprocessing.current_process().daemon and bool(sys.executable)
    )


def resolve_n_jobs(n_jobs: int | None, work_seconds: float, tasks: int) -> int:
    """Number of worker processes for ``tasks`` independent tasks.

    ``None``: 1 if ``work_seconds`` (estimated single-core time) is below
    :data:`PARALLEL_MIN_SECONDS` (below :data:`COLD_START_SECONDS` while no worker is
    running), else every available core; ``-1``: every core; ``k >= 1``: k. Never more
    than ``tasks``; 1 where :func:`parallel_allowed` is False (daemonic processes,
    workers).
    """
    n_jobs = check_n_jobs(n_jobs)
    if tasks <= 1 or not parallel_allowed():
        return 1
    if n_jobs is None:
        threshold = PARALLEL_MIN_SECONDS if running_workers() > 1 else COLD_START_SECONDS
        jobs = available_cores() if work_seconds >= threshold else 1
    elif n_jobs == -1:
        jobs = available_cores()
    else:
        jobs = n_jobs
    return max(1, min(jobs, tasks))


# --- the pool ------------------------------------------------------------------------------------
def _write_frame(fd: int, payload: bytes) -> None:
    view = memoryview(_HEADER.pack(len(payload)) + payload)
    while view:
        view = view[os.write(fd, view) :]


def _read_exact(fd: int, size: int) -> bytes | None:
    chunks, left = [], size
    while left:
        chunk = os.read(fd, min(left, 1 << 24))
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _read_frame(fd: int) -> bytes | None:
    """One length-prefixed frame from ``fd``; None at end of file."""
    header = _read_exact(fd, _HEADER.size)
    if header is None:
        return None
    return _read_exact(fd, _HEADER.unpack(header)[0])


class _Worker:
    """One worker process and the parent's ends of its pipes."""

    def __init__(self) -> None:
        env = dict(os.environ)
        env.update(dict.fromkeys(_ONE_THREAD_ENV, "1"))
        package_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = os.pathsep.join([package_root] + [p for p in [env.get("PYTHONPATH")] if p])
        env["PIN_ENV_PARENT_PID"] = str(os.getpid())
        self.process = subprocess.Popen(
            [sys.executable, "-c", _WORKER_COMMAND],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            bufsize=0,
            env=env,
            close_fds=True,
            cwd=package_root,
        )  # so that '' on sys.path finds this pin_env
        self.task_fd = self.process.stdin.fileno()
        self.result_fd = self.process.stdout.fileno()

    def describe_exit(self) -> str:
        code = self.process.poll()
        if code is None:
            return "closed its pipe"
        return f"was killed by signal {-code}" if code < 0 else f"exited with status {code}"

    def close(self, kill: bool) -> None:
        """Stop the worker: close its task pipe (it exits when idle), or kill it; then reap it."""
        proc = self.process
        for stream in (proc.stdin, proc.stdout):
            try:
                stream.close()
            except OSError:
                pass
        if not kill:
            try:
                proc.wait(_EXIT_WAIT_SECONDS)
                return
            except subprocess.TimeoutExpired:
                pass
        if proc.poll() is None:
            proc.kill()
        proc.wait()

    def forget(self) -> None:
        """In a forked child: close the copies of the pipes; the process is the parent's, not ours."""
        for stream in (self.process.stdin, self.process.stdout):
            try:
                stream.close()
            except OSError:
                pass
        self.process.returncode = 0  # never waited for (or warned about) here: it is not this process's child


class _Pool:
    """Worker processes owned by one process (``owner``)."""

    def __init__(self, size: int) -> None:
        self.owner = os.getpid()
        self.workers: list[_Worker] = []
        try:
            for _ in range(size):
                self.workers.append(_Worker())
        except BaseException:
            self.close(kill=True)
            raise

    def run(self, function: Callable, args_list: Sequence[tuple], on_done: Callable[[], Any] | None = None) -> list:
        """Results of ``function(*args)`` for every ``args`` in order; one task in flight per worker."""
        results: list[Any] = [None] * len(args_list)
        todo = iter(range(len(args_list)))
        busy: dict[int, tuple[_Worker, int]] = {}  # result fd -> (worker, task index)

        def assign(worker: _Worker) -> None:
            index = next(todo, None)
            if index is None:
                return
            payload = pickle.dumps((function, args_list[index]), protocol=pickle.HIGHEST_PROTOCOL)
            try:
                _write_frame(worker.task_fd, payload)
            except (BrokenPipeError, OSError):
                raise PinEnvError(f"a worker process of the parallel computation {worker.describe_exit()}") from None
            busy[worker.result_fd] = (worker, index)

        for worker in self.workers:
            assign(worker)
        while busy:
            ready, _, _ = select.select(list(busy), [], [], PARENT_POLL_SECONDS)
            for fd in ready:
                worker, index = busy.pop(fd)
                frame = _read_frame(fd)
                if frame is None:
                    try:
                        worker.process.wait(_EXIT_WAIT_SECONDS)
                    except subprocess.TimeoutExpired:
                        pass
                    raise PinEnvError(f"a worker process of the parallel computation {worker.describe_exit()}")
                ok, value = pickle.loads(frame)
                if not ok:
                    raise value
                results[index] = value
                if on_done is not None:
                    on_done()
                assign(worker)
            for fd, (worker, _) in list(busy.items()):
                if fd not in ready and worker.process.poll() is not None:
                    raise PinEnvError(f"a worker process of the parallel computation {worker.describe_exit()}")
        return results

    def close(self, kill: bool) -> None:
        for worker in self.workers:
            worker.close(kill=kill or os.getpid() != self.owner)
        self.workers = []

    def forget(self) -> None:
        for worker in self.workers:
            worker.forget()
        self.workers = []


_pool: _Pool | None = None
#: Pools a forked child inherited and forgot (kept referenced so that nothing tries to reap them).
_forgotten: list[_Pool] = []
_lock = threading.Lock()


def running_workers() -> int:
    """Number of worker processes this process has running (0 before the first parallel call)."""
    return len(_pool.workers) if _pool is not None and _pool.owner == os.getpid() else 0


def _pool_of(size: int) -> _Pool:
    global _pool
    if _pool is not None and _pool.owner == os.getpid() and len(_pool.workers) == size:
        return _pool
    shutdown()
    _pool = _Pool(size)
    return _pool


def map_tasks(
    function: Callable, args_list: Sequence[tuple], workers: int, on_done: Callable[[], Any] | None = None
) -> list:
    """``[function(*args) for args in args_list]``, over ``workers`` worker processes.

    ``on_done()``, if given, is called in this process after each finished task (progress bars).

    ``function`` must be a module-level function of an importable module (it is pickled
    by name) and its arguments and results picklable. Serial when ``workers <= 1``,
    with one task, or where :func:`parallel_allowed` is False. Any exception while
    waiting (KeyboardInterrupt included) or from a task kills the workers and is
    re-raised; the next call starts new ones.
    """
    if workers <= 1 or len(args_list) <= 1 or not parallel_allowed():
        results = []
        for args in args_list:
            results.append(function(*args))
            if on_done is not None:
                on_done()
        return results
    with _lock:
        try:
            return _pool_of(min(workers, len(args_list))).run(function, args_list, on_done)
        except BaseException:
            _kill()
            raise


def _kill() -> None:
    global _pool
    pool, _pool = _pool, None
    if pool is not None:
        pool.close(kill=True)


def shutdown() -> None:
    """Stop the worker processes (idle ones exit at once; they are started again when needed)."""
    global _pool
    pool, _pool = _pool, None
    if pool is not None:
        if pool.owner == os.getpid():
            pool.close(kill=False)
        else:
            pool.forget()
            _forgotten.append(pool)


def _forget_after_fork() -> None:
    """``os.register_at_fork(after_in_child=...)``: the child does not own its parent's workers."""
    global _pool, _lock
    _lock = threading.Lock()
    pool, _pool = _pool, None
    if pool is not None:
        pool.forget()
        _forgotten.append(pool)


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)
atexit.register(shutdown)


# --- the worker side ------------------------------------------------------------------------------
def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(PARENT_POLL_SECONDS)


def worker_main() -> None:
    """The loop of a worker process: read a task from stdin, write its result to stdout, until EOF.

    Started by the pool (not for direct use). Exits when stdin closes or the parent dies;
    ignores SIGINT (the host handles Ctrl-C and kills its workers).
    """
    global _in_worker
    _in_worker = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = int(os.environ.get("PIN_ENV_PARENT_PID", os.getppid()))
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="pin_env-watch-parent").start()
    task_fd, result_fd = 0, os.dup(1)
    os.dup2(2, 1)  # anything a task prints goes to stderr, not into the result pipe
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    while True:
        frame = _read_frame(task_fd)
        if frame is None:
            return
        try:
            function, args = pickle.loads(frame)
            reply = pickle.dumps((True, function(*args)), protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException as exc:  # noqa: BLE001 - every failure goes back to the parent
            reply = _error_reply(exc)
        _write_frame(result_fd, reply)


def _error_reply(exc: BaseException) -> bytes:
    """The pickled exception, if it survives the round trip; else a PinEnvError with its text."""
    try:
        reply = pickle.dumps((False, exc), protocol=pickle.HIGHEST_PROTOCOL)
        pickle.loads(reply)
        return reply
    except Exception:  # noqa: BLE001
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return pickle.dumps((False, PinEnvError(f"in a worker process: {type(exc).__name__}: {exc}")))
