"""Where the cells of a sweep run: a local process pool, or Ray tasks on a cluster.

Both backends run the same picklable task function on the same arguments, so a cell gives the
same numbers on either (each task is one process with one torch thread). A backend only moves
tasks; the scheduler in :mod:`riskmarl.experiments.sweep` decides what to run.

- :class:`LocalBackend`: a ``concurrent.futures.ProcessPoolExecutor`` with ``workers`` processes
  (started with ``spawn``, so no worker inherits the parent's threads), each calling
  ``torch.set_num_threads(1)`` once. A worker ends when the sweep's process dies, even by
  ``kill -9``: on Linux the kernel signals it (``prctl(PR_SET_PDEATHSIG)``), elsewhere a watchdog
  thread notices that its parent is gone (:func:`watch_parent`).
- :class:`RayBackend`: each task is a Ray task with ``num_cpus=1`` on the cluster at ``address``;
  without an address a local Ray is started for the sweep (``include_dashboard=False``,
  ``num_cpus=workers``) and stopped at the end; every process of that local Ray listens on the
  loopback address 127.0.0.1 only (:func:`loopback_ray`), and ends with the sweep's process even
  after ``kill -9`` (its agents included: a watcher process, :mod:`riskmarl.experiments.ray_reaper`).
  Ray is imported only here and only when
  chosen; install it with ``pip install riskmarl[ray]``. On a multi-machine cluster the sweep
  folder must be on a file system that every node sees, and every node needs riskmarl installed.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Literal, Protocol

from riskmarl.errors import ConfigError
from riskmarl.experiments.ray_reaper import Reaper, ray_session_name, start_reaper
from riskmarl.validation import check_int

BackendName = Literal["local", "ray"]
BACKENDS: tuple[str, ...] = ("local", "ray")


class WorkerLost(RuntimeError):
    """A task's process died (killed, out of memory, crashed) before it returned."""


#: Seconds between two checks of the watchdog thread of :func:`watch_parent`.
PARENT_POLL_S = 1.0
_PR_SET_PDEATHSIG = 1


def _set_parent_death_signal(sig: int) -> bool:
    """Linux: ask the kernel to send ``sig`` to this process when its parent dies. False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def watch_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """Make this process end when the process ``parent_pid`` (its parent) dies, however it dies.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``. Everywhere (also as the fallback): a daemon
    thread that polls :func:`os.getppid` and ends the process once it differs from ``parent_pid``
    (the orphan was re-parented). A parent that died before this call is noticed at once.
    (The kernel's signal follows the parent *thread* that started the process: the pool starts its
    workers from the thread that submits, the sweep's.)
    """
    _set_parent_death_signal(signal.SIGKILL)
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)

    def watchdog() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watchdog, name="riskmarl-parent-watchdog", daemon=True).start()


def init_local_worker(parent_pid: int) -> None:
    """The initializer of every local pool worker: end with the sweep's process, one thread each."""
    watch_parent(parent_pid)
    init_worker()


def init_worker() -> None:
    """Run once in every worker process: one thread for torch and for the BLAS / OpenMP pools."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    # lazy: import cost: torch only in the workers
    import torch

    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # the inter-op pool can only be sized once per process
        torch.set_num_interop_threads(1)


def _run_task(fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    init_worker()
    return fn(*args)


class Backend(Protocol):
    """What the scheduler needs from a backend."""

    name: str
    capacity: int
    """Tasks that can run at once (the scheduler keeps at most this many in flight)."""

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any: ...

    def wait(self, handles: Sequence[Any], timeout: float | None) -> list[Any]:
        """The handles among ``handles`` that have finished (at least one unless the timeout passed)."""
        ...

    def result(self, handle: Any) -> Any:
        """The task's return value; its exception re-raised; :class:`WorkerLost` if its process died."""
        ...

    def close(self, cancel: bool = False) -> None: ...


class LocalBackend:
    """A pool of ``workers`` processes on this machine."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.capacity = check_workers(workers)
        self._context = multiprocessing.get_context("spawn")
        self._pool = self._new_pool()

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            max_workers=self.capacity,
            mp_context=self._context,
            initializer=init_local_worker,
            initargs=(os.getpid(),),
        )

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future[Any]:
        try:
            return self._pool.submit(fn, *args)
        except cf.process.BrokenProcessPool:  # a worker died earlier: start a fresh pool
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            return self._pool.submit(fn, *args)

    def wait(self, handles: Sequence[Any], timeout: float | None) -> list[Any]:
        done, _ = cf.wait(list(handles), timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return [h for h in handles if h in done]

    def result(self, handle: cf.Future[Any]) -> Any:
        try:
            return handle.result()
        except cf.process.BrokenProcessPool as exc:
            raise WorkerLost(f"the worker process died ({exc})") from None

    def close(self, cancel: bool = False) -> None:
        if cancel:
            # Stop running cells too (an interrupted sweep must not leave training processes behind).
            processes = list(getattr(self._pool, "_processes", {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for proc in processes:
                if proc.is_alive():
                    proc.terminate()
            for proc in processes:
                proc.join(timeout=10)
        else:
            self._pool.shutdown(wait=True)


def import_ray() -> Any:
    """``import ray`` with a clear error when the optional extra is missing."""
    try:
        # lazy: optional dependency (the ray extra)
        import ray
    except ImportError:
        raise ConfigError(
            "--backend: 'ray' needs the ray package, which is not installed; "
            "allowed: install it with `pip install riskmarl[ray]`, or use --backend local"
        ) from None
    return ray


LOOPBACK = "127.0.0.1"
#: Ray's switch for a single-machine Ray: "0" makes the node's address the loopback one, and Ray's
#: servers (GCS, raylet, workers, agents) then listen on 127.0.0.1 instead of every address.
RAY_CLUSTER_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


@contextlib.contextmanager
def loopback_ray() -> Iterator[None]:
    """While a local Ray starts: a single-machine Ray whose processes listen on 127.0.0.1 only.

    ``ray.init(_node_ip_address="127.0.0.1")`` alone is not enough: Ray replaces a loopback node
    address by the machine's own, and its gRPC servers bind every address unless the node's address
    is the loopback one. Ray keeps the node on the loopback address where multi-machine clusters
    are switched off (its ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``); this sets that switch for the
    start (the environment, inherited by Ray's processes, and Ray's constant read at import) and
    restores both afterwards.
    """
    saved_env = os.environ.get(RAY_CLUSTER_ENV)
    constants: Any = None
    with contextlib.suppress(ImportError):
        # lazy: optional dependency (the ray extra)
        from ray._private import ray_constants as constants
    saved_flag = getattr(constants, "ENABLE_RAY_CLUSTER", None)
    os.environ[RAY_CLUSTER_ENV] = "0"
    if saved_flag is not None:
        constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        if saved_env is None:
            os.environ.pop(RAY_CLUSTER_ENV, None)
        else:
            os.environ[RAY_CLUSTER_ENV] = saved_env
        if saved_flag is not None:
            constants.ENABLE_RAY_CLUSTER = saved_flag


class RayBackend:
    """Each task a Ray task (``num_cpus=1``, no retries) on the cluster at ``address``."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None) -> None:
        ray = import_ray()
        self._ray = ray
        self._owns_cluster = False
        self._reaper: Reaper | None = None
        if not ray.is_initialized():
            if address:
                try:
                    ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
                except Exception as exc:  # ConnectionError, RuntimeError, ... depending on the version
                    raise ConfigError(
                        f"--address: no Ray cluster could be reached at {address!r} ({type(exc).__name__}: "
                        f"{str(exc)[:160]}); allowed: the address of a running cluster (ray start --head)"
                    ) from None
            else:
                num_cpus = check_workers(workers)
                with loopback_ray():
                    ray.init(
                        num_cpus=num_cpus,
                        include_dashboard=False,
                        logging_level=logging.WARNING,
                        log_to_driver=False,
                        _node_ip_address=LOOPBACK,
                    )
                self._owns_cluster = True
                self._reaper = start_reaper(ray_session_name(ray))  # its processes end with this one
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.capacity = max(1, min(cpus, check_workers(workers))) if workers and address else max(1, cpus)
        self._task = ray.remote(num_cpus=1, max_retries=0)(_run_task)

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self._task.remote(fn, args)

    def wait(self, handles: Sequence[Any], timeout: float | None) -> list[Any]:
        ready, _ = self._ray.wait(list(handles), num_returns=1, timeout=timeout)
        return list(ready)

    def result(self, handle: Any) -> Any:
        ray = self._ray
        try:
            return ray.get(handle)
        except ray.exceptions.RayTaskError as exc:  # the task raised: re-raise its own exception
            cause = exc.as_instanceof_cause()
            raise cause from None
        except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayError) as exc:
            raise WorkerLost(f"the Ray worker died ({type(exc).__name__}: {str(exc)[:200]})") from None

    def close(self, cancel: bool = False) -> None:
        if self._owns_cluster:
            self._ray.shutdown()
        if self._reaper is not None:
            self._reaper.stop()
            self._reaper = None


def check_workers(workers: int | None) -> int:
    """``workers`` validated; None means ``os.cpu_count()``."""
    if workers is None:
        return os.cpu_count() or 1
    check_int("--workers", workers, 1)
    return workers


def make_backend(name: str = "local", workers: int | None = None, address: str | None = None) -> Backend:
    """The backend called ``name`` (``local`` or ``ray``)."""
    if name == "local":
        if address:
            raise ConfigError(f"--address: {address!r} is only used with --backend ray; allowed: --backend ray")
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(workers, address)
    raise ConfigError(f"--backend: {name!r} is not allowed; allowed: {', '.join(BACKENDS)}")


__all__ = [
    "BACKENDS",
    "Backend",
    "BackendName",
    "LocalBackend",
    "RayBackend",
    "WorkerLost",
    "check_workers",
    "import_ray",
    "init_local_worker",
    "init_worker",
    "loopback_ray",
    "make_backend",
    "watch_parent",
]
