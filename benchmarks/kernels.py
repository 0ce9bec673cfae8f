"""The control interval's kernels, compiled against their numpy formulations (``gaitpredict.kernels``).

A 15-cycle walk of C0-1 with the shipped policy, timed in fresh processes that alternate between
the compiled kernels and ``GAITPREDICT_NO_NATIVE=1`` (same bits, tested in tests/test_kernels.py),
and per-call times of the MLP and the observation in one process. Medians; the machine is shared,
so compare the ratios.

Writes benchmarks/results/kernels.json. Run: .venv/bin/python benchmarks/kernels.py
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import timeit
from pathlib import Path

OUT = Path(__file__).parent / "results" / "kernels.json"
ROUNDS = 5
WALK = """
import time
from gaitpredict.curves.curveset import default_library
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.sim.simulator import Simulator
sim, curves, policy = Simulator(), default_library()[0], shipped_policy()
sim.run(curves, cycles=1, policy=policy)  # warm up
t0 = time.perf_counter()
r = sim.run(curves, cycles=15, policy=policy)
print(time.perf_counter() - t0, r.cycles_completed)
"""


def walk_s(numpy: bool) -> float:
    env = os.environ | ({"GAITPREDICT_NO_NATIVE": "1"} if numpy else {})
    out = subprocess.run([sys.executable, "-c", WALK], env=env, capture_output=True, text=True, check=True).stdout
    seconds, cycles = out.split()
    assert int(cycles) == 15, out
    return float(seconds)


def per_call_us() -> dict:
    import numpy as np

    from gaitpredict import kernels
    from gaitpredict.policy.mlp import shipped_policy

    if kernels.compiled is None:
        return {}
    p = shipped_policy()
    obs, out = np.random.default_rng(0).normal(size=p._sizes[0]), np.empty(p._sizes[-1])
    qpos, qvel, xmat = np.zeros(30), np.zeros(29), np.eye(3).ravel()
    qpos[3] = 1.0
    ref, oo, refp = np.zeros(23), np.empty(85), np.zeros(4)
    calls = {"mlp": lambda k: k.mlp(obs, p._mean, p._std, p._packed, p._sizes, out),
             "observation": lambda k: k.observation(qpos, qvel, xmat, ref, 0.3, refp, oo)}
    result = {}
    for name, call in calls.items():
        for label, k in (("compiled", kernels.compiled), ("numpy", kernels.numpy_kernels)):
            n = 2000 if label == "compiled" else 200
            result[f"{name}_{label}_us"] = round(min(timeit.repeat(lambda k=k, call=call: call(k), number=n,
                                                                   repeat=5)) / n * 1e6, 1)
    return result


def main() -> None:
    times = {"compiled": [], "numpy": []}
    for _ in range(ROUNDS):  # alternate, so both see the same machine
        times["compiled"].append(walk_s(False))
        times["numpy"].append(walk_s(True))
    med = {k: statistics.median(v) for k, v in times.items()}
    result = {"what": "15-cycle walk of C0-1 with the shipped policy, fresh process each, alternating",
              "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
              "walk_s": {k: [round(x, 3) for x in v] for k, v in times.items()},
              "walk_median_s": {k: round(v, 3) for k, v in med.items()},
              "numpy_over_compiled": round(med["numpy"] / med["compiled"], 2),
              "per_call": per_call_us()}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
