"""Executors map a picklable function over tasks and return results in task order.

``map(fn, tasks, setup=...)``: every worker builds its state once by calling ``setup`` (a
picklable, comparable callable: the prediction's simulator, reference and policy) and then calls
``fn(state, task)`` for each task it gets; a later map with an equal setup reuses the workers'
state, one with another setup rebuilds it (the pool's processes through their initialiser, Ray's
actors anew). Tasks are parameter vectors and start phases; results are plain dicts. The same
tasks give the same results on every backend, because each simulation is deterministic and
results keep task order.
"""

from __future__ import annotations

import atexit
import multiprocessing as mp
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Sequence

from gaitpredict.errors import ConfigError, GaitError

#: How long a Ray cluster address may take to answer (s).
RAY_CONNECT_TIMEOUT_S = 10.0


def local_workers(workers: int) -> int:
    """Workers for a pool on this machine: ``workers`` (0: one per core), capped at the cores with
    a note (more processes than cores only add start-up time and memory)."""
    cores = os.cpu_count() or 1
    if workers > cores:
        print(f"note: {workers} workers asked for, {cores} cores here: using {cores}", file=sys.stderr)
        return cores
    return workers or cores


class SerialExecutor:
    """Everything in this process."""

    name = "serial"
    workers = 1

    def __init__(self):
        self._setup, self._state = None, None

    def map(self, fn: Callable, tasks: Sequence, *, setup: Callable | None = None) -> list:
        if setup is None:
            return [fn(t) for t in tasks]
        if setup != self._setup:
            self._setup, self._state = setup, setup()
        return [fn(self._state, t) for t in tasks]

    def close(self) -> None:
        self._setup = self._state = None


#: A pool worker's state, built by its initialiser (``_init_worker``) from the pool's setup.
_worker_state = None


def _init_worker(setup: Callable | None) -> None:
    global _worker_state
    _worker_state = setup() if setup is not None else None


def _call_with_state(job: tuple) -> object:
    fn, task = job
    return fn(_worker_state, task)


class PoolExecutor:
    """A local process pool (default: one worker per core); a new setup starts new processes."""

    name = "pool"

    def __init__(self, workers: int = 0):
        self.workers = local_workers(workers)
        self._setup = None
        self._pool = self._start(None)

    def _start(self, setup: Callable | None):
        return mp.get_context("spawn").Pool(self.workers, initializer=_init_worker, initargs=(setup,))

    def map(self, fn: Callable, tasks: Sequence, *, setup: Callable | None = None) -> list:
        if setup is None:
            return self._pool.map(fn, tasks, chunksize=1)
        if setup != self._setup:
            self.close()
            self._setup, self._pool = setup, self._start(setup)
        return self._pool.map(_call_with_state, [(fn, t) for t in tasks], chunksize=1)

    def close(self) -> None:
        self._pool.close()
        self._pool.join()


class RayExecutor:
    """A Ray cluster (``address``: "" starts a local instance, "auto" or host:port joins one).

    Joining fails fast: a host:port that does not accept a connection within
    ``RAY_CONNECT_TIMEOUT_S`` is an error, as is "auto" with no cluster running. A local instance
    started here is shut down on every exit of this process: normal, an exception, SIGTERM or
    SIGHUP (``atexit`` and signal handlers), and SIGKILL (a reaper process, which notices this
    process is gone when its pipe closes, kills what is left of the instance's processes)."""

    name = "ray"

    def __init__(self, address: str = "", workers: int = 0):
        try:
            import ray
        except ImportError:
            raise GaitError("the ray executor needs Ray: pip install 'gaitpredict[cluster]'") from None
        self.ray, self._reaper = ray, None
        if not ray.is_initialized():
            if address and address != "auto":
                _probe(address)
            kw = {"address": address} if address else {"num_cpus": local_workers(workers), "include_dashboard": False}
            if not address:  # on a loaded machine the agents of a new instance take longer than Ray's 15 s
                os.environ.setdefault("RAY_agent_register_timeout_ms", "120000")
            try:
                ray.init(ignore_reinit_error=True, log_to_driver=False, logging_level="ERROR", **kw)
            except Exception as exc:  # ray raises bare Exceptions too (a node that does not start)
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise GaitError(f"ray: cannot join the cluster at {address or 'a new local instance'!r}: {first}") from None
            if not address:
                self._reaper = _start_reaper(ray)
                _on_exit(self.close)
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self._remote = {}
        self._setup, self._actors = None, []

    def map(self, fn: Callable, tasks: Sequence, *, setup: Callable | None = None) -> list:
        if setup is None:
            remote = self._remote.get(fn)
            if remote is None:
                remote = self._remote[fn] = self.ray.remote(fn)
            return self.ray.get([remote.remote(t) for t in tasks])
        if setup != self._setup:  # one actor per CPU holds the state; tasks spread over them
            for actor in self._actors:
                self.ray.kill(actor)
            worker = self.ray.remote(_StatefulWorker)
            self._setup, self._actors = setup, [worker.remote(setup) for _ in range(max(self.workers, 1))]
        from ray.util import ActorPool

        return list(ActorPool(self._actors).map(lambda actor, t: actor.run.remote(fn, t), list(tasks)))

    def close(self) -> None:
        self._setup, self._actors = None, []
        if self.ray.is_initialized():
            self.ray.shutdown()
        if self._reaper is not None:  # it sweeps what the shutdown left, then ends
            reaper, self._reaper = self._reaper, None
            reaper.stdin.close()
            try:
                reaper.wait(timeout=15)
            except subprocess.TimeoutExpired:
                pass


class _StatefulWorker:
    """A Ray actor holding one setup's state (``RayExecutor.map`` with a setup)."""

    def __init__(self, setup: Callable):
        self.state = setup()

    def run(self, fn: Callable, task) -> object:
        return fn(self.state, task)


def _probe(address: str) -> None:
    """A one-line GaitError unless host:port accepts a TCP connection within the timeout."""
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise GaitError(f"ray: address {address!r}: expected host:port, auto, or '' (a local instance)")
    try:
        with socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        why = "timed out" if isinstance(exc, TimeoutError | socket.timeout) else (exc.strerror or str(exc))
        raise GaitError(f"ray: no cluster answers at {address} ({why} within {RAY_CONNECT_TIMEOUT_S:.0f} s)") from None


_EXIT_HOOKS: list[Callable[[], None]] = []


def _on_exit(hook: Callable[[], None]) -> None:
    """Run ``hook`` at interpreter exit, also when SIGTERM or SIGHUP ends the process."""
    if not _EXIT_HOOKS:
        atexit.register(lambda: [h() for h in reversed(_EXIT_HOOKS)])
        for sig in (signal.SIGTERM, signal.SIGHUP):
            if signal.getsignal(sig) is signal.SIG_DFL:
                signal.signal(sig, lambda signum, frame: sys.exit(128 + signum))
    _EXIT_HOOKS.append(hook)


def _ray_session(ray) -> tuple[str, list[int]]:
    """The session name of the local instance and the pids of the processes it started."""
    node = ray._private.worker._global_node
    pids = [info.process.pid for infos in node.all_processes.values() for info in infos if info.process]
    return os.path.basename(node.get_session_dir_path()), pids


_REAPER = """
import os, select, signal, sys, time
session, known = sys.argv[1].encode(), {int(p) for p in sys.argv[2:]}
def table():
    out = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", "rb") as f:
                    ppid = int(f.read().rsplit(b")", 1)[1].split()[1])
                with open(f"/proc/{d}/cmdline", "rb") as f:
                    out[int(d)] = (ppid, f.read())
            except (OSError, ValueError, IndexError):
                pass
    return out
def grow():  # every process the instance ever started, as long as it lives (agents are raylet's children)
    t = table()
    changed = True
    while changed:
        changed = False
        for pid, (ppid, cmd) in t.items():
            if pid not in known and (ppid in known or session in cmd):
                known.add(pid)
                changed = True
    return t
while True:  # until the driver closes the pipe or dies
    if select.select([0], [], [], 1.0)[0] and not os.read(0, 4096):
        break
    grow()
def alive():
    t = grow()
    return {p for p in known if p in t and b"ray" in t[p][1] and p != os.getpid()}
for sig, wait in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 2.0)):
    left = alive()
    for p in left:
        try:
            os.kill(p, sig)
        except OSError:
            pass
    end = time.time() + wait
    while left and time.time() < end:
        time.sleep(0.1)
        left = alive()
"""


def _start_reaper(ray) -> subprocess.Popen | None:
    """A process, in its own session, that kills the local Ray instance's processes once this
    process is gone (its stdin pipe closes even on SIGKILL)."""
    try:
        session, pids = _ray_session(ray)
    except (AttributeError, TypeError):  # another Ray layout: atexit and the signal handlers remain
        return None
    return subprocess.Popen([sys.executable, "-c", _REAPER, session, *map(str, pids)], stdin=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def make_executor(name: str, *, workers: int = 0, address: str = ""):
    """Executor by name: ``serial``, ``pool`` or ``ray``."""
    if name == "serial":
        return SerialExecutor()
    if name == "pool":
        return PoolExecutor(workers)
    if name == "ray":
        return RayExecutor(address, workers)
    raise ConfigError(f"unknown executor {name!r}; expected serial, pool or ray")
