"""Simulation speed: a 15-cycle simulation with a policy in the loop vs bare mj_step.

Writes benchmarks/results/simulate.json. Run: .venv/bin/python benchmarks/simulate.py
Figures are medians of repeated runs measured in one process, simulation and bare replays
interleaved; a ratio to bare is the median of the ratios of each simulation to its own replay
(the machine is shared: compare the ratios, not the absolute times). Two replays of the same
servo targets: one ``mujoco.mj_step`` call per physics step from Python, and the whole run stepped
in C by ``mujoco.rollout`` (recording every step's state, as the simulator does): the second is the
floor, physics and nothing else.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import platform
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from gaitpredict.curves.curveset import default_library
from gaitpredict.curves.modification import stiff_knee
from gaitpredict.policy.mlp import NumpyPolicy
from gaitpredict.rundir import write_json
from gaitpredict.sim.simulator import Simulator

OUT = Path(__file__).parent / "results" / "simulate.json"
REPEATS = 15
BATCH_REPEATS = 5


def random_policy(seed: int = 0) -> NumpyPolicy:
    """An MLP of the shipped size (85-256-256-23) with random weights."""
    rng = np.random.default_rng(seed)
    n = Simulator().obs_size
    sizes = (n, 256, 256, 23)
    ws = tuple(rng.normal(0, 1 / np.sqrt(a), (a, b)) for a, b in zip(sizes[:-1], sizes[1:]))
    return NumpyPolicy(np.zeros(n), np.ones(n), ws, tuple(np.zeros(b) for b in sizes[1:]), {})


_BASE = default_library()[0]
_SIM = Simulator()
# The shipped policy keeps the skeleton walking, as in a prediction; a random MLP of the same size
# is the fallback (its skeleton falls and lies on the floor, which steps at a different cost).
try:
    from gaitpredict.policy.mlp import shipped_policy

    _POLICY, _POLICY_NAME = shipped_policy(), "shipped policy (85-256-256-23 MLP)"
except Exception:
    _POLICY, _POLICY_NAME = random_policy(), "random-weight 85-256-256-23 MLP"
_SPACE = stiff_knee()


def one_simulation(seed: int = 0, record: list | None = None, replay: list | None = None) -> tuple[float, int, float]:
    """Wall time, physics steps and simulated seconds of one 15-cycle run of a stiff-knee candidate
    (modified curves, as in prediction; kept going after falls so every run covers 15 cycles).
    ``record`` collects the run's actions (for the bare replay); ``replay`` plays recorded actions
    back instead of calling the MLP (same run, observation still computed: the MLP's share)."""
    lo, hi = _SPACE.bounds()
    vec = np.random.default_rng(seed).uniform(-1, 1, lo.shape) * 0.5  # near-C0 candidate (deg / cm scale)
    policy = _POLICY
    if record is not None:
        def policy(obs):
            a = _POLICY(obs)
            record.append(a.copy())
            return a
    elif replay is not None:
        played = iter(replay)
        policy = lambda obs: next(played)  # noqa: E731
    t0 = time.perf_counter()
    horizon = 15 * _BASE.stride_time_s
    r = _SIM.run(_SPACE.apply(_BASE, vec), cycles=10**6, max_seconds=horizon, policy=policy, stop_on_failure=False)
    return time.perf_counter() - t0, r.steps, r.steps * r.dt_s


def bare_stepping(seed: int) -> tuple[float, float]:
    """The same run replayed as bare mj_step calls (same model, start and controls, so the same
    trajectory and contacts; no policy, events or logging): the wall time of one ``mj_step`` call
    per physics step from Python, and of the whole run stepped in C by ``mujoco.rollout``."""
    actions: list = []
    one_simulation(seed, record=actions)
    lo, _ = _SPACE.bounds()
    vec = np.random.default_rng(seed).uniform(-1, 1, lo.shape) * 0.5
    sim = Simulator()
    sim.start(_SPACE.apply(_BASE, vec), start_phase=0.0, max_seconds=15 * _BASE.stride_time_s)
    sim._extend_targets(sim.targets.shape[0])
    sub = sim.cfg.control_substeps
    corrections = np.clip(np.array(actions), -1, 1) * sim.cfg.max_correction_rad
    ctrl = np.empty((len(corrections) * sub, sim.model.nu))
    for k, c in enumerate(corrections):  # the simulator's own servo targets (ramped corrections)
        sim.steps = k * sub
        sim.controls(c, ctrl[k * sub:(k + 1) * sub])
    m, d = sim.model, sim.data
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    start = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, start, spec)
    warm = d.qacc_warmstart.copy()
    t0 = time.perf_counter()
    for row in ctrl:
        d.ctrl[:] = row
        mujoco.mj_step(m, d)
    python_s = time.perf_counter() - t0
    end = np.empty_like(start)
    mujoco.mj_getState(m, d, end, spec)
    states = np.empty((1, len(ctrl), start.size))
    sensors = np.empty((1, len(ctrl), m.nsensordata))
    scratch = mujoco.MjData(m)
    t0 = time.perf_counter()
    rollout.rollout(m, scratch, start[None], ctrl[None], initial_warmstart=warm[None], state=states, sensordata=sensors)
    c_s = time.perf_counter() - t0
    if not np.array_equal(states[0, -1], end):
        raise SystemExit("the replay stepped in C does not reproduce the Python replay")
    return python_s, c_s


def main() -> None:
    one_simulation()  # warm caches (curve tables, model)
    runs, bare, bare_c, replayed = [], [], [], []
    for k in range(REPEATS):  # interleaved, so a drift of the shared machine's speed hits all alike
        actions: list = []
        one_simulation(k, record=actions)
        runs.append(one_simulation(k))
        replayed.append(one_simulation(k, replay=actions)[0])
        python_s, c_s = bare_stepping(k)
        bare.append(python_s)
        bare_c.append(c_s)
    obs = _SIM.observe()
    n_alone = 2000
    t0 = time.perf_counter()
    for _ in range(n_alone):
        _POLICY(obs)
    mlp_alone_us = (time.perf_counter() - t0) / n_alone * 1e6
    nstep = runs[0][1]
    wall = statistics.median(r[0] for r in runs)
    simulated = runs[0][2]
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(one_simulation, range(2))
        batch_walls = []
        for _ in range(BATCH_REPEATS):
            t0 = time.perf_counter()
            pool.map(one_simulation, range(8))
            batch_walls.append(time.perf_counter() - t0)
    batch_wall = statistics.median(batch_walls)
    result = {
        "what": "15-cycle simulation of a stiff-knee candidate (modified C0-1 curves, table rebuilt) with the "
                f"{_POLICY_NAME} at 31.25 Hz, physics 500 Hz, events and logging on; "
                "bare = the same run replayed as plain mj_step calls (same model, start and controls), one call "
                "per physics step from Python; bare_c = the same replay stepped in C by mujoco.rollout",
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "mujoco": mujoco.__version__},
        "repeats": REPEATS,
        "physics_steps": nstep,
        "simulated_s": round(simulated, 3),
        "wall_s_median": round(wall, 4),
        "real_time_factor": round(simulated / wall, 1),
        "bare_mj_step_s_median": round(statistics.median(bare), 4),
        "ratio_to_bare": round(statistics.median(r[0] / b for r, b in zip(runs, bare)), 3),
        "bare_c_s_median": round(statistics.median(bare_c), 4),
        "ratio_to_bare_c": round(statistics.median(r[0] / b for r, b in zip(runs, bare_c)), 3),
        "policy_mlp_us_per_control_step": {
            "inside_the_loop": round((wall - statistics.median(replayed)) / (nstep // _SIM.cfg.control_substeps) * 1e6, 1),
            "alone": round(mlp_alone_us, 1)},
        "batched_2_cores": {"simulations": 8, "repeats": BATCH_REPEATS, "wall_s_median": round(batch_wall, 3),
                            "simulations_per_s": round(8 / batch_wall, 2),
                            "real_time_factor_total": round(8 * simulated / batch_wall, 1)},
        "targets": {"real_time_factor_min": 80, "ratio_to_bare_max": 1.15},
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json(OUT, result)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
