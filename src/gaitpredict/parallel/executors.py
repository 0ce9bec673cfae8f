"""Executors map a picklable function over tasks and return results in task order.

Workers receive configs and parameter vectors (the tasks), build their simulator once (the task
function caches it per process), and return plain dicts. The same tasks give the same results on
every backend, because each simulation is deterministic and results keep task order.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence

from gaitpredict.errors import ConfigError, GaitError


class SerialExecutor:
    """Everything in this process."""

    name = "serial"
    workers = 1

    def map(self, fn: Callable, tasks: Sequence) -> list:
        return [fn(t) for t in tasks]

    def close(self) -> None:
        pass


class PoolExecutor:
    """A local process pool (default: one worker per core)."""

    name = "pool"

    def __init__(self, workers: int = 0):
        self.workers = workers or os.cpu_count() or 1
        self._pool = mp.get_context("spawn").Pool(self.workers)

    def map(self, fn: Callable, tasks: Sequence) -> list:
        return self._pool.map(fn, tasks, chunksize=1)

    def close(self) -> None:
        self._pool.close()
        self._pool.join()


class RayExecutor:
    """A Ray cluster (``address``: "" starts a local instance, "auto" or host:port joins one)."""

    name = "ray"

    def __init__(self, address: str = "", workers: int = 0):
        try:
            import ray
        except ImportError:
            raise GaitError("the ray executor needs Ray: pip install 'gaitpredict[cluster]'") from None
        self.ray = ray
        if not ray.is_initialized():
            kw = {"address": address} if address else {"num_cpus": workers or os.cpu_count(),
                                                       "include_dashboard": False}
            ray.init(ignore_reinit_error=True, log_to_driver=False, logging_level="ERROR", **kw)
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self._remote = {}

    def map(self, fn: Callable, tasks: Sequence) -> list:
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self.ray.remote(fn)
        return self.ray.get([remote.remote(t) for t in tasks])

    def close(self) -> None:
        self.ray.shutdown()


def make_executor(name: str, *, workers: int = 0, address: str = ""):
    """Executor by name: ``serial``, ``pool`` or ``ray``."""
    if name == "serial":
        return SerialExecutor()
    if name == "pool":
        return PoolExecutor(workers)
    if name == "ray":
        return RayExecutor(address, workers)
    raise ConfigError(f"unknown executor {name!r}; expected serial, pool or ray")
