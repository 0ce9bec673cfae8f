"""Where a physics step's time goes, and whether another MuJoCo solver setting would be cheaper.

States are taken from the shipped policy's 3-cycle walk of C0-1 (every 37th physics step, with the
velocity of that step); from each, 10 plain ``mj_step`` calls are timed, and the best of 3 passes
over all states is kept. Each variant changes one option of the model (``model.opt``) and is run
on a copy: the solver (CG, PGS against the model's Newton), the friction cone (elliptic against
pyramidal), the Jacobian (sparse, dense against auto), the integrator (Euler against
implicitfast), and, to see what contact costs, no contact or no constraint at all. Only a variant
that keeps the dynamics the policy was trained on could be used; the point is whether any is
cheaper at all. The pieces of ``mj_forward`` (kinematics, collision, the position stage) are timed
the same way.

Writes benchmarks/results/step_profile.json. Run: .venv/bin/python benchmarks/step_profile.py
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import mujoco
import numpy as np

from gaitpredict.curves.curveset import default_library
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.rundir import write_json
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.simulator import Simulator
from machine import machine

RESULTS = Path(__file__).parent / "results" / "step_profile.json"
D = mujoco.mjtDisableBit
VARIANTS = {
    "cg_solver": lambda o: setattr(o, "solver", mujoco.mjtSolver.mjSOL_CG),
    "pgs_solver": lambda o: setattr(o, "solver", mujoco.mjtSolver.mjSOL_PGS),
    "elliptic_cone": lambda o: setattr(o, "cone", mujoco.mjtCone.mjCONE_ELLIPTIC),
    "sparse_jacobian": lambda o: setattr(o, "jacobian", mujoco.mjtJacobian.mjJAC_SPARSE),
    "dense_jacobian": lambda o: setattr(o, "jacobian", mujoco.mjtJacobian.mjJAC_DENSE),
    "euler_integrator": lambda o: setattr(o, "integrator", mujoco.mjtIntegrator.mjINT_EULER),
    "no_warmstart": lambda o: setattr(o, "disableflags", o.disableflags | D.mjDSBL_WARMSTART),
    "no_contact": lambda o: setattr(o, "disableflags", o.disableflags | D.mjDSBL_CONTACT),
    "no_constraint": lambda o: setattr(o, "disableflags", o.disableflags | D.mjDSBL_CONSTRAINT),
}


def walk_states(sim: Simulator) -> list[tuple[np.ndarray, np.ndarray]]:
    r = sim.run(default_library()[0], cycles=3, policy=shipped_policy())
    out = []
    for i in range(100, r.qpos.shape[0] - 1, 37):
        qvel = np.zeros(sim.model.nv)
        mujoco.mj_differentiatePos(sim.model, qvel, r.dt_s, r.qpos[i], r.qpos[i + 1])
        out.append((r.qpos[i], qvel))
    return out


def timed(model: mujoco.MjModel, states, work, calls: int) -> tuple[float, float]:
    """Best over 3 passes of the mean time of one ``work(model, data)`` call (us), and the mean
    number of constraint rows after it."""
    data = mujoco.MjData(model)
    best, rows = np.inf, 0.0
    for _ in range(3):
        total, nefc = 0.0, 0
        for qpos, qvel in states:
            data.qpos[:], data.qvel[:] = qpos, qvel
            mujoco.mj_forward(model, data)
            t0 = time.perf_counter()
            for _ in range(calls):
                work(model, data)
            total += time.perf_counter() - t0
            nefc += data.nefc
        best, rows = min(best, total / (calls * len(states))), nefc / len(states)
    return round(1e6 * best, 2), round(rows, 1)


def main() -> None:
    sim = Simulator(SimConfig())
    model, states = sim.model, walk_states(sim)
    base_us, base_rows = timed(model, states, mujoco.mj_step, 10)
    steps = {"model": {"us_per_step": base_us, "constraint_rows": base_rows}}
    for name, change in VARIANTS.items():
        m = copy.deepcopy(model)
        change(m.opt)
        us, rows = timed(m, states, mujoco.mj_step, 10)
        steps[name] = {"us_per_step": us, "constraint_rows": rows, "ratio_to_model": round(us / base_us, 3)}
    pieces = {name: timed(model, states, f, 50)[0] for name, f in
              (("kinematics", mujoco.mj_kinematics), ("collision", mujoco.mj_collision),
               ("position_stage", mujoco.mj_fwdPosition), ("forward", mujoco.mj_forward))}
    out = {"what": __doc__.split("\n\n")[1].replace("\n", " "), "machine": machine(),
           "command": "python benchmarks/step_profile.py", "states": len(states),
           "real_time_factor_of_bare_steps": round(model.opt.timestep / (1e-6 * base_us), 1),
           "mj_step": steps, "mj_forward_pieces_us": pieces}
    write_json(RESULTS, out)
    print(f"results: {RESULTS}")


if __name__ == "__main__":
    main()
