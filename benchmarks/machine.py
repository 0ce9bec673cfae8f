"""What a benchmark ran on: cores, versions, and how fast the machine was at the time.

Searches with a time budget (``search.max_minutes``) do more generations on a faster machine, so
their results carry a speed probe: the wall time of the shipped policy walking C0-1 for 15 gait
cycles in one process (median of 5 runs, after one warm-up run).
"""

from __future__ import annotations

import os
import platform
import statistics
import time

import mujoco


def walk_15_cycles_s(repeats: int = 5) -> float:
    """Median wall time (s) of the shipped policy walking C0-1 for 15 cycles, one process."""
    from gaitpredict.predict import evaluate as E
    from gaitpredict.sim.simulator import Simulator

    sim, ref, policy = Simulator(), E.load_reference("C0-1"), E.load_policy("shipped")
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        sim.run(ref, cycles=15, policy=policy)
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times[1:]), 4)


def machine(**extra) -> dict:
    """Cores, Python and MuJoCo versions, and anything in ``extra`` (e.g. probes)."""
    return {"cpus": os.cpu_count(), "python": platform.python_version(), "mujoco": mujoco.__version__, **extra}
