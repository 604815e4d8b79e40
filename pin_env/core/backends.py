"""Where independent tasks run: in this process, in the local worker pool, or on Ray.

One interface for every command that shards work (``pin-env rank``, ``sweep``,
``label``, ``evaluate``): a :class:`Backend` maps a module-level function over a list
of argument tuples and returns the results in order. The shards are computed by the
same function whichever backend runs them, so the results are bit-for-bit those of
the serial backend whatever the shard count. One exception: a ranking sharded over
candidates that reach the general-Λ Arnoldi kernel (:mod:`pin_env.core.pinned_krylov`)
agrees to rounding (≤ 1e-13 relative), since that kernel plans per batch of candidates.

Public interface
----------------
* :data:`BACKENDS`: ``("serial", "processes", "ray")``.
* :func:`make_backend` ``(name, workers=None, address=None) -> Backend``.
* :meth:`Backend.map` ``(function, args_list, on_done=None) -> list``: ``[function(*a)
  for a in args_list]``; ``on_done()`` is called once per finished task (progress bars).
* :meth:`Backend.close` (also a context manager): a Ray this backend started is shut down.
* :func:`shard_ranges` ``(count, shards) -> list of (start, stop)``; :func:`map_shards`
  ``(backend, function, count, shard_args, shards=None, on_done=None)``: one task per
  contiguous shard (default :func:`default_shards`: 4 per parallel slot).
* :func:`using_backend`: the context every sharded call uses (a name is opened and closed
  around the call; an open :class:`Backend` is borrowed, not closed).

Ray (``pip install 'pin-env[ray]'``) is imported only when a :class:`RayBackend` is made.
``address``: None starts a local Ray (``include_dashboard=False``) unless ``RAY_ADDRESS``
names a cluster to join or this process is already connected; ``"host:port"`` joins a
running cluster (``ray start --head``). An unreachable address fails within
:data:`CONNECT_TIMEOUT_SECONDS` with a :class:`~pin_env.errors.PinEnvError` naming it.
A task that raises is retried once (``max_retries=1, retry_exceptions=True``); a second
failure raises :class:`~pin_env.errors.PinEnvError` naming the task. Any exception while
waiting (``KeyboardInterrupt`` included) cancels the pending tasks (``ray.cancel(...,
force=True)``); a ``KeyboardInterrupt`` also shuts down a Ray this backend started before
it is re-raised (the commands close their backend on every exit).
Ray workers get one BLAS thread each and the checkout on ``PYTHONPATH`` (so that the
``training`` and ``agents`` packages of a checkout import there); on a multi-machine
cluster pin_env must be installed on every node (see docs/scale-out.md).
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from pin_env.core.parallel import available_cores, map_tasks
from pin_env.errors import PinEnvError, ValidationError

__all__ = [
    "BACKENDS",
    "CONNECT_TIMEOUT_SECONDS",
    "RAY_EXTRA",
    "Backend",
    "ProcessBackend",
    "RayBackend",
    "SerialBackend",
    "check_backend",
    "default_shards",
    "make_backend",
    "map_shards",
    "run_task",
    "shard_ranges",
    "task_bar",
    "using_backend",
]

#: The backend names of ``--backend``.
BACKENDS = ("serial", "processes", "ray")
#: The extra that installs Ray core.
RAY_EXTRA = "pin-env[ray]"
#: How long joining a cluster may take to find its address reachable (seconds).
CONNECT_TIMEOUT_SECONDS = 3.0
#: How often the Ray backend wakes while waiting (seconds), so that Ctrl-C is seen promptly.
_WAIT_SECONDS = 0.2
_ONE_THREAD = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}


def check_backend(name: object, field: str = "backend") -> str:
    """Validate a backend name (one of :data:`BACKENDS`).

    Parameters
    ----------
    name : str or Backend or None
        A backend name, an open Backend, or None.
    field : str
        The field named in error messages.
    """
    if name not in BACKENDS:
        raise ValidationError(field, repr(name), "one of " + ", ".join(BACKENDS))
    return str(name)


def shard_ranges(count: int, shards: int) -> list[tuple[int, int]]:
    """``shards`` contiguous (start, stop) ranges covering ``range(count)`` (fewer if count is smaller).

    Parameters
    ----------
    count : int
        Number of items.
    shards : int, optional
        Number of tasks (default: 4 per parallel slot of the backend).

    Examples
    --------
    >>> shard_ranges(10, 3)
    [(0, 4), (4, 7), (7, 10)]
    """
    shards = max(1, min(int(shards), int(count)))
    size, extra = divmod(int(count), shards)
    out, start = [], 0
    for k in range(shards):
        stop = start + size + (k < extra)
        out.append((start, stop))
        start = stop
    return out


def run_task(function: Callable, args: tuple) -> Any:
    """``function(*args)`` with one BLAS thread (the body of every Ray task).

    Parameters
    ----------
    function : callable
        A module-level function (picklable by reference).
    args : tuple
        ``function``'s arguments.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return function(*args)


class Backend:
    """Runs independent tasks; :meth:`map` returns their results in order."""

    name = "serial"

    def map(self, function: Callable, args_list: Sequence[tuple], on_done: Callable[[], Any] | None = None) -> list:
        """``[function(*args) for args in args_list]``; ``on_done()`` after each finished task.

        Parameters
        ----------
        function : callable
            What each task runs: a module-level function, so that worker processes and Ray
            can pickle it by reference.
        args_list : sequence of tuple
            The tasks: ``function(*args)`` for each ``args``, results in this order.
        on_done : callable, optional
            Called with no arguments as each task finishes (progress bars).

        Returns
        -------
        list
        """
        return self._map(function, list(args_list), on_done)

    def _map(self, function: Callable, args_list: list, on_done: Callable[[], Any] | None) -> list:
        raise NotImplementedError

    @property
    def parallelism(self) -> int:
        """How many tasks run at once (a hint for the shard count)."""
        return 1

    def close(self) -> None:
        """Release what this backend started."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialBackend(Backend):
    """Every task in this process, in order."""

    name = "serial"

    def _map(self, function, args_list, on_done):
        # runs ``function(*args)`` for each ``args`` of ``args_list`` in this process, in order.
        return map_tasks(function, args_list, 1, on_done=on_done)  # workers=1: in this process, in order


class ProcessBackend(Backend):
    """The local worker pool of :mod:`pin_env.core.parallel` (serial where that is not allowed).

    Parameters
    ----------
    workers : int, optional
        Worker processes (None or -1: every core).
    """

    name = "processes"

    def __init__(self, workers: int | None = None):
        self.workers = available_cores() if workers in (None, -1) else int(workers)

    @property
    def parallelism(self) -> int:
        """The number of worker processes."""
        return self.workers

    def _map(self, function, args_list, on_done):
        # runs ``function(*args)`` for each ``args`` of ``args_list`` over the worker processes.
        return map_tasks(function, args_list, self.workers, on_done=on_done)


def _ray_module():
    try:
        import ray
    except ImportError:
        raise PinEnvError(f"--backend ray needs Ray: pip install '{RAY_EXTRA}' (or 'ray[default]')") from None
    return ray


def _check_reachable(address: str) -> None:
    """Fail fast (PinEnvError naming it) unless ``host:port`` accepts a TCP connection."""
    target = address.split("://", 1)[-1]
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit():
        raise PinEnvError(
            f"--ray-address {address!r}: expected HOST:PORT of a running Ray cluster "
            "(the address 'ray start --head' prints)"
        )
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=CONNECT_TIMEOUT_SECONDS):
            pass
    except OSError as exc:
        raise PinEnvError(
            f"--ray-address {address!r}: no Ray cluster reachable there ({exc.strerror or exc})"
        ) from None


class RayBackend(Backend):
    """Tasks on a Ray cluster: a local one started here, ``RAY_ADDRESS``'s, or ``address``'s.

    Parameters
    ----------
    address : str, optional
        A cluster's address ("local", "auto" or None: ``RAY_ADDRESS`` or a local Ray).
    num_cpus : int, optional
        CPUs of a local Ray started here (default: the cores available).
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        ray = _ray_module()
        self._ray = ray
        self.started = False  # this backend started a local Ray (and shuts it down)
        self.connected = False  # this backend called ray.init (and disconnects)
        if address not in (None, "local", "auto"):
            _check_reachable(address)
        if ray.is_initialized():  # this process is connected already: that Ray runs the tasks
            return
        address = address or os.environ.get("RAY_ADDRESS") or None
        package_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        path = os.pathsep.join([package_root] + [p for p in [os.environ.get("PYTHONPATH")] if p])
        runtime_env = {"env_vars": {**_ONE_THREAD, "PYTHONPATH": path}}
        options = {
            "runtime_env": runtime_env,
            "logging_level": "ERROR",
            "log_to_driver": False,
            "configure_logging": True,
        }
        if address not in (None, "local"):
            if address != "auto":
                _check_reachable(address)  # RAY_ADDRESS's (ray.init would retry for a minute)
            try:
                ray.init(address=address, **options)
            except (ConnectionError, RuntimeError) as exc:
                raise PinEnvError(f"--ray-address {address!r}: cannot join the Ray cluster there ({exc})") from None
        else:
            ray.init(num_cpus=num_cpus or available_cores(), include_dashboard=False, **options)
            self.started = True
        self.connected = True

    @property
    def parallelism(self) -> int:
        """The CPUs of the cluster."""
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def _map(self, function, args_list, on_done):
        # runs ``function(*args)`` for each ``args`` of ``args_list`` as Ray tasks (one CPU each).
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=1, retry_exceptions=True)(run_task)
        refs = [remote.remote(function, tuple(args)) for args in args_list]
        position = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=_WAIT_SECONDS)
                for ref in ready:
                    i = position[ref]
                    try:
                        results[i] = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        cause = exc.cause if getattr(exc, "cause", None) is not None else exc
                        raise PinEnvError(
                            f"Ray task {i} of {len(refs)} ({function.__name__}) failed twice: "
                            f"{type(cause).__name__}: {cause}"
                        ) from None
                    except ray.exceptions.RayError as exc:
                        raise PinEnvError(
                            f"Ray task {i} of {len(refs)} ({function.__name__}) failed twice: "
                            f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                        ) from None
                    if on_done is not None:
                        on_done()
        except BaseException as exc:
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            if self.started and isinstance(exc, KeyboardInterrupt):  # Ctrl-C: stop the Ray started here
                self.close()
            raise
        return results

    def close(self) -> None:
        """Disconnect from Ray (and shut down a local Ray this backend started)."""
        if self.connected:
            self.connected = self.started = False
            self._ray.shutdown()


def make_backend(name: str | Backend | None, workers: int | None = None, address: str | None = None) -> Backend:
    """Return a backend by name (``None``: serial); an open :class:`Backend` is returned as it is.

    Parameters
    ----------
    name : str or Backend or None
        A backend name, an open Backend, or None.
    workers : int, optional
        Worker processes (None or -1: every core).
    address : str, optional
        A Ray cluster's address (default: a local Ray).
    """
    if isinstance(name, Backend):
        return name
    name = check_backend("serial" if name is None else name)
    if name == "serial":
        return SerialBackend()
    if name == "processes":
        return ProcessBackend(workers)
    return RayBackend(address=address, num_cpus=workers)


@contextlib.contextmanager
def using_backend(
    backend: str | Backend | None, workers: int | None = None, address: str | None = None
) -> Iterator[Backend]:
    """Return the backend for one call: made and closed here if named, borrowed if already open.

    Parameters
    ----------
    backend : str or Backend or None
        A backend name (serial, processes, ray), an open Backend, or None (serial).
    workers : int, optional
        Worker processes of a backend made here.
    address : str, optional
        A Ray cluster's address, for a Ray backend made here.

    Yields
    ------
    Backend
    """
    made = make_backend(backend, workers=workers, address=address)
    try:
        yield made
    finally:
        if made is not backend:
            made.close()


def default_shards(backend: Backend, count: int) -> int:
    """Shards of ``count`` independent items: 1 serially, else 4 per parallel slot (load balance), ≤ count.

    Parameters
    ----------
    backend : str or Backend or None
        A backend name (serial, processes, ray), an open Backend, or None (serial).
    count : int
        Number of items.
    """
    if isinstance(backend, SerialBackend):
        return 1
    return max(1, min(int(count), 4 * backend.parallelism))


def map_shards(
    backend: Backend,
    function: Callable,
    count: int,
    shard_args: Callable[[int, int], tuple],
    shards: int | None = None,
    on_done: Callable[[], Any] | None = None,
) -> list:
    """``function(*shard_args(start, stop))`` for contiguous shards of ``range(count)``, results in order.

    Parameters
    ----------
    backend : str or Backend or None
        A backend name (serial, processes, ray), an open Backend, or None (serial).
    function : callable
        A module-level function (picklable by reference).
    count : int
        Number of items.
    shard_args : callable
        ``shard_args(start, stop)`` gives the arguments of the task of items [start, stop).
    shards : int, optional
        Number of tasks (default: 4 per parallel slot of the backend).
    on_done : callable, optional
        Called with no arguments after each task.
    """
    if shards is not None and (isinstance(shards, bool) or not isinstance(shards, int) or shards < 1):
        raise ValidationError("shards", repr(shards), "None (automatic) or an integer ≥ 1")
    ranges = shard_ranges(count, shards or default_shards(backend, count))
    return backend.map(function, [shard_args(a, b) for a, b in ranges], on_done=on_done)


def task_bar(total: int, desc: str, enabled: bool = True):
    """(bar or None, on_done) of a tqdm bar over ``total`` tasks on stderr (no bar without tqdm).

    Parameters
    ----------
    total : int
        Number of tasks.
    desc : str
        The label of the bar.
    enabled : bool
        Show the bar (False: a no-op).
    """
    if not enabled:
        return None, None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is optional (the "train" extra)
        return None, None
    bar = tqdm(total=total, desc=desc, unit="task", leave=False)
    return bar, lambda: bar.update(1)
