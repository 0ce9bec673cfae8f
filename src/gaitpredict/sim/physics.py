"""Where the simulators' physics runs: the only module that touches ``mujoco.rollout`` and
``mujoco.batch``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np
from mujoco import batch as mj_batch
from mujoco import rollout as mj_rollout

from gaitpredict import kernels

if TYPE_CHECKING:
    from gaitpredict.sim.simulator import Simulator

#: Model fields a condition changes, per simulation (a group's batch holds a copy for each).
CONDITION_FIELDS = ("jnt_range", "jnt_solref", "actuator_forcerange", "body_mass", "body_inertia")


FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL, _FULL = int(mujoco.mjtState.mjSTATE_CTRL), int(FULLPHYSICS)


class Physics:
    """Where simulators' physics runs, one control interval per call. Views (n x ...), row ``i``
    for simulation ``i``: ``qpos``, ``qvel`` (the state now), and what MuJoCo computed in the last
    physics step (as an MjData after mj_step): ``xmat``, ``xpos``, ``com`` (subtree centres of
    mass), ``force`` (servo torques); the ``CONDITION_FIELDS``: each simulation's joint and
    torque limits and masses (its condition, the brace)."""

    n: int
    #: Set where ``step_targets`` runs a lone simulation's interval in compiled code.
    stepper = None

    def buffers(self, n: int, sub: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Controls, state and sensor logs of one interval of ``n`` simulations (kept for reuse)."""
        if getattr(self, "_buffers", None) is None or self._buffers[0].shape[:2] != (n, sub):
            m = self.model
            self._buffers = (np.empty((n, sub, m.nu)), np.empty((n, sub, mujoco.mj_stateSize(m, FULLPHYSICS))),
                             np.empty((n, sub, m.nsensordata)))
        return self._buffers

    def load(self, i: int, data: mujoco.MjData) -> None:
        """Simulation ``i`` continues from ``data``'s state, its kinematics computed."""
        raise NotImplementedError

    def rollout(self, ids: np.ndarray | None, control: np.ndarray, state: np.ndarray, sensordata: np.ndarray) -> int:
        """One control interval of simulations ``ids`` (None: all), servo targets ``control``
        (n x sub x nu), logging the full physics state and the sensors after every step into
        ``state`` and ``sensordata`` (n x sub x ...); returns how many raised a MuJoCo error."""
        raise NotImplementedError

    def failed(self, i: int) -> bool:
        """Whether simulation ``i`` raised a MuJoCo error in the last rollout."""
        return False


class OwnData(Physics):
    """One simulator's physics on its own MjData and model: each interval its controls and 16
    mj_step calls on the MjData in compiled code (``step_targets``), or where that is not built one
    ``mujoco.rollout`` from the state logged after the previous one and the solver's warm start
    (the same bits as mj_step in a loop; both tested)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.n, self.model, self.data = 1, model, data
        self._roller = mj_rollout.Rollout(nthread=0)
        self._models, self._datas, self._warmstart = [model], [data], data.qacc_warmstart
        self._state = np.empty((1, mujoco.mj_stateSize(model, FULLPHYSICS)))  # where the next interval starts
        self._warm = np.empty((1, model.nv))
        self.qpos, self.qvel, self.xmat, self.xpos, self.com, self.force = (
            x[None] for x in (data.qpos, data.qvel, data.xmat, data.xpos, data.subtree_com, data.actuator_force))
        for k in CONDITION_FIELDS:  # the model's own
            setattr(self, k, getattr(model, k)[None])
        #: What the compiled stepper works on (``step_targets``); None where it is not built: then
        #: ``rollout`` (``mujoco.rollout`` from ``_state`` each interval).
        self.stepper = None if kernels.step_interval is None else (model._address, data._address, data.ctrl,
                                                                   data.sensordata)

    def load(self, i: int, data: mujoco.MjData) -> None:
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_getState(self.model, self.data, self._state[0], FULLPHYSICS)

    def step_targets(self, targets, correction, held, rest, state, sensordata) -> bool:
        """One control interval of ``Simulator.controls``' servo targets (``targets`` of its steps
        plus ``correction``, ramped from ``held`` by ``rest`` unless None; ``held`` then becomes
        ``correction``) in compiled code, logged into ``state`` and ``sensordata``; False when the
        correction is not finite or MuJoCo raised an error. Only where ``stepper`` is set."""
        try:
            return kernels.step_interval(*self.stepper, targets, correction, held, rest, state, sensordata, _FULL)
        except RuntimeError:  # a MuJoCo error in mj_step: nothing more to step
            return False

    def rollout(self, ids, control, state, sensordata) -> int:
        self._warm[0] = self._warmstart
        self._roller.rollout(self._models, self._datas, self._state, control, nstep=control.shape[1], skip_checks=True,
                             initial_warmstart=self._warm, state=state, sensordata=sensordata)
        self._state[0] = state[0, -1]
        return 0


class BatchPhysics(Physics):
    """The physics of ``n`` simulators in a MuJoCo batch of one model, on the caller's thread: each
    simulation's whole integration state (warm start included) lives in its row, so one call runs
    a control interval of all of them, with the same bits as mj_step in a loop over one MjData
    each, and they share one model in memory (one cache's worth)."""

    def __init__(self, model: mujoco.MjModel, n: int):
        self.n, self.model = n, model
        self.batch = b = mj_batch.Batch(model, n, nthread=1)
        for k in CONDITION_FIELDS:
            setattr(self, k, b.expand(k))
        self.qpos, self.qvel = b.bind("qpos"), b.bind("qvel")
        self.xmat, self.xpos, self.com, self.force = (b.bind(f) for f in ("xmat", "xpos", "subtree_com",
                                                                            "actuator_force"))

        # where qpos and qvel sit in a state row (for the observation of all rows in one kernel call)
        self.qpos_adr = b._b.state_component(int(mujoco.mjtState.mjSTATE_QPOS))[0]
        self.qvel_adr = b._b.state_component(int(mujoco.mjtState.mjSTATE_QVEL))[0]
        self._obs_inputs = (np.empty((n, 23)), np.empty(n), np.empty((n, 4)))

    def observe_all(self, sims: list[Simulator], out: np.ndarray) -> None:
        """The observations of all simulations (``sims`` in slot order) into ``out`` (n x 85), as
        ``Simulator.observe`` gives them one by one, in one kernel call."""
        ref_q, phase, ref_pelvis = self._obs_inputs
        for j, sim in enumerate(sims):
            ref_q[j], phase[j], ref_pelvis[j] = sim.observation_inputs()
        kernels.observation_rows(self.batch.state, self.qpos_adr, self.qvel_adr, self.xmat, ref_q, phase, ref_pelvis, out)

    def load(self, i: int, data: mujoco.MjData) -> None:
        mujoco.mj_getState(self.model, data, self.batch.state[i], mujoco.mjtState.mjSTATE_INTEGRATION)
        self.batch._b.forward(np.array([i], np.int32), int(mujoco.mjtStage.mjSTAGE_POS))

    def rollout(self, ids, control, state, sensordata) -> int:
        return self.batch._b.rollout(ids, control.shape[1], control, _CTRL,
                                     [(None, int(FULLPHYSICS), state), ("sensordata", 0, sensordata)])

    def failed(self, i: int) -> bool:
        return bool(self.batch.status[i])
