"""The forward simulator.

At every physics step each actuated joint is driven by SPD (stable PD, Tan, Liu & Turk 2011)
toward target = reference curve at the current phase + the policy's correction. The correction
is recomputed at the control rate (``control_substeps`` physics steps) from the pose and the
phase. MuJoCo's position servos with implicit damping give SPD exactly up to O(dt^2): the servo
damping is kd + kp dt (the position error is taken at the predicted position q + dt qdot) and
``implicitfast`` integrates it implicitly (see ``skeleton.build_mjcf``, tested in
``tests/sim/test_spd.py``).

Runs end on success (N gait cycles), on a fall (pelvis too low or a non-foot segment touching
the ground), on a leg collision, or on divergence (NaN or exploding velocities): a result, never
an exception.
"""

from __future__ import annotations

import bisect
import copy
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import batch as mj_batch
from mujoco import rollout as mj_rollout

from gaitpredict import coordinates as C
from gaitpredict import kernels
from gaitpredict.config import NON_NEGATIVE, POSITIVE, at_least, between, checked
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.errors import ConfigError
from gaitpredict.model import skeleton
from gaitpredict.sim import reference
from gaitpredict.sim.condition import Condition, ConditionConfig

_SENS_GRF = {"r": 0, "l": 4}  # found, fx, fy, fz per foot: net force of the foot on the floor (world)
_SENS_VERTICAL = [_SENS_GRF["r"] + 2, _SENS_GRF["l"] + 2]  # vertical (world y) force columns
_SENS_FALL_START = 8
_SENS_FALL = slice(8, 14)
_SENS_LEGS = 14
#: The 3-D ground force per foot (right, left; columns fx, fy, fz of the contact sensors above).
_SENS_FORCE = [[_SENS_GRF[f] + 1 + k for k in range(3)] for f in "rl"]


@checked(control_substeps=at_least(1), max_correction_rad=between(0.0, 1.5), contact_threshold_n=POSITIVE,
         min_swing_s=NON_NEGATIVE, min_pelvis_height_m=NON_NEGATIVE, max_speed=POSITIVE, max_stall_strides=POSITIVE,
         scan_intervals=at_least(1))
@dataclass(frozen=True)
class SimConfig:
    """Simulation settings."""

    model: skeleton.ModelConfig = field(default_factory=skeleton.ModelConfig)
    #: Physics steps per policy call: 16 x 2 ms = 31.25 Hz control (the paper's policy ~30 Hz).
    control_substeps: int = 16
    #: Largest policy correction added to a joint target (rad).
    max_correction_rad: float = 0.5
    #: A foot is in contact when its vertical ground force exceeds this (N, ~3 % of body weight).
    contact_threshold_n: float = 20.0
    #: A heel strike needs the foot off the ground at least this long before (s).
    min_swing_s: float = 0.15
    #: Fall when the pelvis drops below this height (m).
    min_pelvis_height_m: float = 0.55
    #: Divergence when any joint speed exceeds this (rad/s or m/s).
    max_speed: float = 100.0
    #: Give up ("stalled") when no right heel strike happens for this many reference stride times
    #: (plus one stride, to allow for a start mid-cycle).
    max_stall_strides: float = 2.0
    #: Devices and impairments applied to the body (``sim.condition``); empty: none.
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    #: Control intervals per scan of the gait events in ``Simulator.run`` (speed only: the
    #: outcome is identical for any value).
    scan_intervals: int = 8

    def __post_init__(self):
        if self.scan_intervals < 1 or self.control_substeps < 1:
            raise ConfigError("scan_intervals and control_substeps: expected at least 1")


@dataclass
class Rollout:
    """What one simulation produced. Times in s, angles in rad, forces in N."""

    start_phase: float
    period_s: float
    dt_s: float
    cycles_completed: int
    failure: str  # "" on success, else "fall", "leg_collision", "diverged", "stalled"
    failure_time_s: float
    heel_strikes_s: dict[str, list[float]]
    qpos: np.ndarray  # (nstep x nq) at every physics step
    grf_vertical_n: np.ndarray  # (nstep x 2): right, left
    torque_abs_sum_nm_s: float  # integral over time of the summed absolute joint torques
    steps: int
    #: Ground reaction on each foot (nstep x 2 x 3, world frame: x forward, y up, z right; N), the
    #: point where it acts (centre of pressure, m; zeros off the ground) and the torque about that
    #: point (N m). Empty in rollouts saved before they were recorded.
    grf_n: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    cop_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    grf_torque_nm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    #: Integral over time of the summed squared joint torques (N^2 m^2 s).
    torque_sq_sum_nm2_s: float = 0.0

    @property
    def success(self) -> bool:
        return self.failure == ""

    @property
    def time_s(self) -> np.ndarray:
        return (np.arange(self.steps) + 1) * self.dt_s

    def cycle_bounds(self) -> list[tuple[int, int]]:
        """Physics-step index ranges of completed gait cycles (right heel strike to the next)."""
        hs = [0.0] + self.heel_strikes_s["r"] if self.start_phase % 1.0 < 1e-9 else self.heel_strikes_s["r"]
        idx = [int(round(t / self.dt_s)) - 1 for t in hs]
        idx = [max(i, 0) for i in idx]
        return [(a, b) for a, b in zip(idx[:-1], idx[1:]) if b > a]

    def save(self, path) -> None:
        np.savez_compressed(path, __kind__=np.array("Rollout"), qpos=self.qpos, grf=self.grf_vertical_n,
                            scalars=np.array([self.start_phase, self.period_s, self.dt_s, self.cycles_completed,
                                              self.failure_time_s, self.torque_abs_sum_nm_s, self.steps]),
                            failure=np.array(self.failure), heel_r=np.array(self.heel_strikes_s["r"]),
                            heel_l=np.array(self.heel_strikes_s["l"]), grf_n=self.grf_n, cop_m=self.cop_m,
                            grf_torque_nm=self.grf_torque_nm, torque_sq=np.array(self.torque_sq_sum_nm2_s))

    @staticmethod
    def load(path) -> Rollout:
        from gaitpredict.errors import GaitError

        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["__kind__"]) != "Rollout":
                    raise GaitError(f"{path}: expected a Rollout .npz")
                sp, per, dt, cyc, ft, tq, n = z["scalars"]
                loads = {k: z[k] for k in ("grf_n", "cop_m", "grf_torque_nm") if k in z.files}
                if "torque_sq" in z.files:
                    loads["torque_sq_sum_nm2_s"] = float(z["torque_sq"])
                return Rollout(float(sp), float(per), float(dt), int(cyc), str(z["failure"]), float(ft),
                               {"r": z["heel_r"].tolist(), "l": z["heel_l"].tolist()}, z["qpos"], z["grf"],
                               float(tq), int(n), **loads)
        except (OSError, ValueError, KeyError) as exc:
            raise GaitError(f"{path}: cannot read Rollout .npz ({exc})") from None

    def coordinates(self) -> np.ndarray:
        """Model coordinates (nstep x 29)."""
        return skeleton.coordinates_from_qpos(self.qpos)

    def peak_knee_flexion_deg(self, side: str = "r") -> np.ndarray:
        """Peak knee flexion (deg, positive in flexion) of each completed gait cycle."""
        j = 7 + C.ACTUATED.index(f"knee_angle_{side}")
        return np.array([float(np.degrees(-self.qpos[a:b + 1, j].min())) for a, b in self.cycle_bounds()])

    def summary(self) -> dict:
        knee = self.peak_knee_flexion_deg("r")
        return {
            "cycles_completed": self.cycles_completed,
            "success": self.success,
            "failure": self.failure or None,
            "failure_time_s": round(self.failure_time_s, 4) if self.failure else None,
            "simulated_s": round(self.steps * self.dt_s, 4),
            "right_heel_strikes": len(self.heel_strikes_s["r"]),
            "left_heel_strikes": len(self.heel_strikes_s["l"]),
            "peak_knee_flexion_r_deg": [round(float(k), 2) for k in knee],
            "torque_abs_sum_nm_s": round(self.torque_abs_sum_nm_s, 2),
        }


def heading_yaw(qpos: np.ndarray) -> np.ndarray:
    """Walking direction (rad) of the pelvis forward axis about the vertical, for qpos rows (n x nq);
    the observation's heading frame turns by it (``kernels.observation``)."""
    w, x, y, z = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
    return np.arctan2(-2.0 * (x * z - w * y), w * w + x * x - y * y - z * z)


#: Model fields a condition changes, per simulation (a group's batch holds a copy for each).
_CONDITION_FIELDS = ("jnt_range", "jnt_solref", "actuator_forcerange", "body_mass", "body_inertia")


_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CTRL = int(mujoco.mjtState.mjSTATE_CTRL)


class _Physics:
    """Where simulators' physics runs, one control interval per call. Views (n x ...), row ``i``
    for simulation ``i``: ``qpos``, ``qvel`` (the state now), and what MuJoCo computed in the last
    physics step (as an MjData after mj_step): ``xmat``, ``xpos``, ``com`` (subtree centres of
    mass), ``force`` (servo torques); the ``_CONDITION_FIELDS``: each simulation's joint and
    torque limits and masses (its condition, the brace)."""

    n: int

    def buffers(self, n: int, sub: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Controls, state and sensor logs of one interval of ``n`` simulations (kept for reuse)."""
        if getattr(self, "_buffers", None) is None or self._buffers[0].shape[:2] != (n, sub):
            m = self.model
            self._buffers = (np.empty((n, sub, m.nu)), np.empty((n, sub, mujoco.mj_stateSize(m, _FULLPHYSICS))),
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


class _OwnData(_Physics):
    """One simulator's physics on its own MjData and model: each interval one ``mujoco.rollout``
    from the state logged after the previous one and the solver's warm start (the same bits as
    mj_step in a loop)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.n, self.model, self.data = 1, model, data
        self._roller = mj_rollout.Rollout(nthread=0)
        self._models, self._datas, self._warmstart = [model], [data], data.qacc_warmstart
        self._state = np.empty((1, mujoco.mj_stateSize(model, _FULLPHYSICS)))  # where the next interval starts
        self._warm = np.empty((1, model.nv))
        self.qpos, self.qvel, self.xmat, self.xpos, self.com, self.force = (
            x[None] for x in (data.qpos, data.qvel, data.xmat, data.xpos, data.subtree_com, data.actuator_force))
        for k in _CONDITION_FIELDS:  # the model's own
            setattr(self, k, getattr(model, k)[None])

    def load(self, i: int, data: mujoco.MjData) -> None:
        mujoco.mj_forward(self.model, self.data)
        mujoco.mj_getState(self.model, self.data, self._state[0], _FULLPHYSICS)

    def rollout(self, ids, control, state, sensordata) -> int:
        self._warm[0] = self._warmstart
        self._roller.rollout(self._models, self._datas, self._state, control, nstep=control.shape[1], skip_checks=True,
                             initial_warmstart=self._warm, state=state, sensordata=sensordata)
        self._state[0] = state[0, -1]
        return 0


class _Batch(_Physics):
    """The physics of ``n`` simulators in a MuJoCo batch of one model, on the caller's thread: each
    simulation's whole integration state (warm start included) lives in its row, so one call runs
    a control interval of all of them, with the same bits as mj_step in a loop over one MjData
    each, and they share one model in memory (one cache's worth)."""

    def __init__(self, model: mujoco.MjModel, n: int):
        self.n, self.model = n, model
        self.batch = b = mj_batch.Batch(model, n, nthread=1)
        for k in _CONDITION_FIELDS:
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
            ref_q[j], phase[j], ref_pelvis[j] = sim._observation_inputs()
        kernels.observation_rows(self.batch.state, self.qpos_adr, self.qvel_adr, self.xmat, ref_q, phase, ref_pelvis, out)

    def load(self, i: int, data: mujoco.MjData) -> None:
        mujoco.mj_getState(self.model, data, self.batch.state[i], mujoco.mjtState.mjSTATE_INTEGRATION)
        self.batch._b.forward(np.array([i], np.int32), int(mujoco.mjtStage.mjSTAGE_POS))

    def rollout(self, ids, control, state, sensordata) -> int:
        return self.batch._b.rollout(ids, control.shape[1], control, _CTRL,
                                     [(None, int(_FULLPHYSICS), state), ("sensordata", 0, sensordata)])

    def failed(self, i: int) -> bool:
        return bool(self.batch.status[i])


class Simulator:
    """One skeleton, one MjData; simulates gait from a CurveSet with an optional policy.

    ``policy(obs) -> correction`` maps an observation (``obs_size``,) to a correction (23,) in
    [-1, 1], scaled by ``max_correction_rad``.
    """

    def __init__(self, cfg: SimConfig = SimConfig(), _slot: tuple[_Physics, int] | None = None):
        self.cfg = cfg
        # its own model (the condition edits it) and data: alone, they are the physics; in a group,
        # the reset's workspace, the group's batch stepping one shared model with this one's limits
        self.model = copy.deepcopy(skeleton.load_model(cfg.model, cfg.condition.body()))
        self.data = mujoco.MjData(self.model)
        self._physics, self._slot = (_OwnData(self.model, self.data), 0) if _slot is None else _slot
        self.dt = self.model.opt.timestep
        self.obs_size = 3 * 23 + 1 + 3 + 3 + 3 + 2 + 4
        self.nstate = mujoco.mj_stateSize(self.model, _FULLPHYSICS)
        self._block = np.empty((1, cfg.control_substeps, self.model.nu))  # one interval's controls
        self._ids = np.array([self._slot], np.int32)
        # Views of this simulation's row of the batch, read every control interval (a property
        # access costs more than the arithmetic): pose and velocities (its state), and what MuJoCo
        # computed in the last physics step: pelvis orientation, servo torques.
        p, i = self._physics, self._slot
        self._qpos, self._qvel, self._pelvis_xmat, self._servo_torque = p.qpos[i], p.qvel[i], p.xmat[i, 1], p.force[i]
        # columns of each foot's torque (3) then centre of pressure (3)
        self._sens_point = np.array([[self.model.sensor(f"grf_point_{f}").adr[0] + k for k in range(3)] for f in "rl"])
        # the model's own joint limits, torque limits and masses: conditions are applied on top
        m = self.model
        self._base = {k: getattr(m, k).copy() for k in _CONDITION_FIELDS}
        # the scenario's condition, always applied; and the one ``set_condition`` adds on top
        self._fixed, self._condition = cfg.condition.runtime(), Condition()
        #: The reference state starts this much higher (m): a raised sole must not start in the floor.
        self._start_lift = max(cfg.condition.sole.metres)
        self._apply_condition()

    @staticmethod
    def group(cfg: SimConfig, n: int) -> list[Simulator]:
        """``n`` simulators whose control intervals can run in one MuJoCo call (``advance_group``)."""
        physics = _Batch(skeleton.load_model(cfg.model, cfg.condition.body()), n)
        return [Simulator(cfg, (physics, i)) for i in range(n)]

    def set_condition(self, condition: Condition) -> None:
        """Apply ``condition`` (joint stops, torque limits, mass factors) from the next run on, on
        top of the config's and replacing the previous one."""
        self._condition = condition
        self._apply_condition()

    def _apply_condition(self) -> None:
        m, c = self.model, self._condition.then(self._fixed)
        for k in _CONDITION_FIELDS:
            getattr(m, k)[:] = self._base[k]
        for name, lo, hi, stiffness_s in c.stops:  # each narrows what the ones before left
            j = m.joint(name).id
            m.jnt_range[j] = (max(lo, m.jnt_range[j, 0]), min(hi, m.jnt_range[j, 1]))
            m.jnt_solref[j] = (stiffness_s, 1.0)
        for name, neg, pos in c.torque_scale:
            a = m.actuator(name).id
            m.actuator_forcerange[a] *= (neg, pos)
        for body, scale in c.mass_scale:
            b = m.body(body).id
            m.body_mass[b] = self._base["body_mass"][b] * scale
            m.body_inertia[b] = self._base["body_inertia"][b] * scale
        p, i = self._physics, self._slot
        for k in _CONDITION_FIELDS:
            getattr(p, k)[i] = getattr(m, k)

    # -- reference and state ------------------------------------------------------------------
    def reset(self, curves: CurveSet, phase: float) -> None:
        """Put the skeleton (``data``) in the reference state at ``phase``, forward computed."""
        self._reference_state(curves, phase)
        mujoco.mj_forward(self.model, self.data)

    def _reference_state(self, curves: CurveSet, phase: float) -> None:
        qpos, qvel = reference.reference_qpos_qvel(self.model, curves, np.array([phase]))
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos[0]
        self.data.qvel[:] = qvel[0]
        if self._start_lift:
            self.data.qpos[1] += self._start_lift

    def observation(self, ref_q: np.ndarray, phase: float, out: np.ndarray | None = None,
                    ref_pelvis: np.ndarray | None = None) -> np.ndarray:
        """Observation (85,): joint angles, speeds, error to the reference targets, pelvis height,
        pelvis up-axis / linear / angular velocity in the heading frame, phase (sin, cos), and the
        error to the reference pelvis (up-axis in its heading frame, height): the pelvis is not
        actuated, so this is how modified pelvis curves reach the controller."""
        o = np.empty(self.obs_size) if out is None else out
        kernels.observation(self._qpos, self._qvel, self._pelvis_xmat, ref_q, phase, ref_pelvis, o)
        return o

    # -- the run ------------------------------------------------------------------------------
    def start(self, curves: CurveSet, *, start_phase: float = 0.0, max_seconds: float) -> None:
        """Begin a run: reference state at ``start_phase``, targets for ``max_seconds`` precomputed."""
        sub = self.cfg.control_substeps
        nstep = int(math.ceil(max_seconds / self.dt))
        nstep = (nstep + sub - 1) // sub * sub
        self.curves = curves
        self.start_phase = start_phase
        if getattr(self, "_nstep", None) != nstep:  # a run as long as the last reuses its arrays
            self._allocate(nstep)
        np.add(start_phase, self._step_times / curves.stride_time_s, out=self.phases)
        self._targets_ready = 0
        self._extend_targets(1)
        self._reference_state(curves, start_phase)
        self._physics.load(self._slot, self.data)  # computes what the first observation reads
        self.tracker = GaitEvents(self.cfg, self.dt, start_phase, self.model.nq, self.model.nv)
        self.steps = self._scanned = 0
        self.failure, self.failure_time = "", 0.0

    def _allocate(self, nstep: int) -> None:
        """The arrays of a run of ``nstep`` steps (filled as it advances; a run that falls early
        never touches the rest)."""
        sub = self.cfg.control_substeps
        self._nstep = nstep
        self._step_times = np.arange(nstep + 1) * self.dt
        self.phases = np.empty(nstep + 1)
        self.targets = np.empty((nstep + 1, 23))  # target at the start of every step
        # reference pelvis up-axis (heading frame) and height at the start of every control interval
        self.ref_pelvis = np.empty((nstep // sub + 1, 4))
        self.state_log = np.empty((nstep, self.nstate))  # full physics state after every step
        self.qpos_log = self.state_log[:, 1:1 + self.model.nq]  # (time, qpos, qvel, ...)
        self.sens_log = np.empty((nstep, self.model.nsensordata))
        self.torque_log = np.empty((nstep // sub, self.model.nu))  # servo torques at the end of each interval
        # the same arrays by control interval, (interval, 1, step, column): the rollout's arguments
        self._state_blocks = self.state_log.reshape(-1, 1, sub, self.nstate)
        self._sens_blocks = self.sens_log.reshape(-1, 1, sub, self.model.nsensordata)

    @property
    def phase(self) -> float:
        """Current unwrapped gait phase."""
        return float(self.phases[self.steps])

    @property
    def exhausted(self) -> bool:
        return self.steps >= self._nstep

    def _extend_targets(self, upto: int) -> None:
        """Make targets[0:upto] available, in blocks that double up to 1024 steps (a run that falls
        early, or a short training episode, computes few)."""
        if upto <= self._targets_ready:
            return
        a = self._targets_ready
        b = min(max(upto, a + min(max(64, a), 1024)), self.targets.shape[0])
        q = self.curves.targets(self.phases[a:b])
        self.targets[a:b] = q[:, 6:]
        sub = self.cfg.control_substeps
        k0, k1 = -(-a // sub), -(-b // sub)  # the intervals starting in steps a..b-1
        starts = q[np.arange(k0, k1) * sub - a]
        self.ref_pelvis[k0:k1, 0:3] = reference.pelvis_up_heading(starts[:, 0:3])
        self.ref_pelvis[k0:k1, 3] = starts[:, 4]
        self._targets_ready = b

    def observe(self, out: np.ndarray | None = None) -> np.ndarray:
        """The observation now (``observation`` with this run's targets and phase)."""
        ref_q, phase, ref_pelvis = self._observation_inputs()
        return self.observation(ref_q, phase, out, ref_pelvis)

    def _observation_inputs(self) -> tuple[np.ndarray, float, np.ndarray]:
        """What the observation now compares the state with: the target, the phase in [0, 1) and
        the reference pelvis (up-axis, height)."""
        i = self.steps
        if i >= self._targets_ready:
            self._extend_targets(i + 1)
        return self.targets[i], float(self.phases[i]) % 1.0, self.ref_pelvis[i // self.cfg.control_substeps]

    def advance(self, correction: np.ndarray) -> str:
        """Run one control interval with a joint-target ``correction`` (23,) in rad and its gait
        events; returns the failure cause ("" while walking)."""
        return self._events_after(self._step(correction))

    @staticmethod
    def advance_group(sims: list[Simulator], corrections: np.ndarray) -> list[str]:
        """``advance`` for simulators of one ``group``, in slot order, with their physics in one
        MuJoCo call; ``corrections`` (n x 23)."""
        physics, slots = Simulator._group_slots(sims)
        sub = sims[0].cfg.control_substeps
        control, state, sens = physics.buffers(len(sims), sub)
        ok = [s._controls(c, u) for s, c, u in zip(sims, corrections, control)]
        run, failed = [j for j, good in enumerate(ok) if good], 0
        if len(run) == len(sims):
            failed = physics.rollout(np.array(slots, np.int32) if len(sims) < physics.n else None, control, state, sens)
        elif run:
            control, state, sens = control[run], state[run], sens[run]
            failed = physics.rollout(np.array([slots[j] for j in run], np.int32), control, state, sens)
        stepped = [False] * len(sims)
        quiet = Simulator._quiet_intervals([sims[j] for j in run], state, sens) if run else []
        quiet = dict(zip(run, quiet))
        for r, j in enumerate(run):
            sim = sims[j]
            if failed and physics.failed(sim._slot):
                continue
            k = sim.steps // sub
            sim._state_blocks[k, 0] = state[r]
            sim._sens_blocks[k, 0] = sens[r]
            sim._stepped(k)
            stepped[j] = True
        return [sim._quiet_interval() if done and quiet[j] else sim._events_after(done)
                for j, (sim, done) in enumerate(zip(sims, stepped))]

    @staticmethod
    def _group_slots(sims: list[Simulator]) -> tuple[_Physics, list[int]]:
        """The group's physics and the simulators' rows in it; a ValueError unless they are of one
        group, in slot order."""
        physics, slots = sims[0]._physics, [s._slot for s in sims]
        if any(b <= a for a, b in zip(slots, slots[1:])) or any(s._physics is not physics for s in sims):
            raise ValueError("a group call needs simulators of one group, in slot order")
        return physics, slots

    @staticmethod
    def _quiet_intervals(sims: list[Simulator], state: np.ndarray, sens: np.ndarray) -> list[bool]:
        """Which of ``sims`` stepped an interval (``state``, ``sens``: n x sub x ...) in which the
        gait events' first pass finds nothing to look at, all in one kernel call."""
        first, cfg, m = sims[0], sims[0].cfg, sims[0].model
        times = np.array([s.steps * s.dt for s in sims])  # before the interval
        feet = np.array([(s.tracker.in_contact["r"], s.tracker.in_contact["l"]) for s in sims], np.uint8)
        return kernels.quiet_intervals(sens, state, cfg.control_substeps, m.nq, m.nv, times, feet, first.dt,
                                       cfg.contact_threshold_n, cfg.max_speed, cfg.min_pelvis_height_m)

    @staticmethod
    def group_state(sims: list[Simulator]) -> tuple[np.ndarray, ...]:
        """(qpos, qvel, xpos, xmat, subtree_com, actuator_force), (n x ...) each, of simulators of
        one group: the state now, and what MuJoCo computed in the last physics step (as in an
        MjData after mj_step: kinematics one 2 ms step older than the state, servo torques)."""
        p, rows = Simulator._group_slots(sims)
        sel = slice(None) if rows == list(range(p.n)) else rows
        return p.qpos[sel], p.qvel[sel], p.xpos[sel], p.xmat[sel], p.com[sel], p.force[sel]

    @staticmethod
    def observe_group(sims: list[Simulator], out: np.ndarray) -> np.ndarray:
        """``observe`` of simulators of one group, in slot order, into ``out`` (n x obs_size)."""
        p, rows = Simulator._group_slots(sims)
        if isinstance(p, _Batch) and rows == list(range(p.n)):
            p.observe_all(sims, out)
        else:
            for sim, o in zip(sims, out):
                sim.observe(o)
        return out

    def interval_grf_n(self, out: np.ndarray) -> np.ndarray:
        """Vertical ground force (N) of both feet (right, left) at every physics step of the last
        control interval, into ``out`` (sub x 2); zeros before the first."""
        a = self.steps - self.cfg.control_substeps
        if a < 0:
            out[:] = 0.0
        else:
            np.negative(self.sens_log[a:self.steps, _SENS_VERTICAL], out=out)
        return out

    def _quiet_interval(self) -> str:
        """The events after an interval whose first pass found nothing (``quiet_intervals``): only
        a stall can end the run there."""
        sub, tr = self.cfg.control_substeps, self.tracker
        strikes = tr.heel_strikes_s["r"]
        if self._scanned == self.steps - sub and tr._stall(self._scanned, 1, sub, self.curves.stride_time_s,
                                                           strikes[-1] if strikes else 0.0) is None:
            self._scanned = self.steps
            return self.failure
        return self._events_after(True)

    def _events_after(self, stepped: bool) -> str:
        if stepped:
            self._scan(cycles=None, stop_on_failure=True)
        elif not self.failure:
            self.failure, self.failure_time = "diverged", self.steps * self.dt
        return self.failure

    def _step(self, correction: np.ndarray) -> bool:
        """Physics of one control interval (no events); False (nothing stepped) when the correction
        is not finite or MuJoCo raised an error."""
        if not self._controls(correction, self._block[0]):
            return False
        k = self.steps // self.cfg.control_substeps
        # the rollout logs straight into this run's arrays
        if self._physics.rollout(self._ids, self._block, self._state_blocks[k], self._sens_blocks[k]):
            return False
        self._stepped(k)
        return True

    def _controls(self, correction: np.ndarray, out: np.ndarray) -> bool:
        """The next interval's servo targets, reference + ``correction``, into ``out`` (sub x nu);
        False when the correction is not finite."""
        i0, sub = self.steps, self.cfg.control_substeps
        if not math.isfinite(correction.sum()):
            return False
        if i0 + sub > self._targets_ready:
            self._extend_targets(i0 + sub)
        np.add(self.targets[i0:i0 + sub], correction, out=out)
        return True

    def _stepped(self, k: int) -> None:
        """Interval ``k`` was stepped and logged."""
        self.steps += self.cfg.control_substeps
        self.torque_log[k] = self._servo_torque

    def _scan(self, *, cycles: int | None, stop_on_failure: bool) -> bool:
        """Gait events of the intervals stepped since the last scan. Records the first failure;
        returns True when the run ends (a failure with ``stop_on_failure``, or ``cycles`` cycles),
        with the run cut back to the end of the interval where it ended, so the outcome does not
        depend on how many intervals one scan covers."""
        a, b, sub = self._scanned, self.steps, self.cfg.control_substeps
        self._scanned = b
        if b == a:
            return False
        tr = self.tracker
        failure, t, interval = tr.scan(self.sens_log[a:b], self.state_log[a:b], a, sub, self.curves.stride_time_s)
        done_at = None  # last step (exclusive) of the run when it ends in this block
        if cycles is not None and tr.cycles_completed >= cycles:
            done_at = a + ((tr.cycle_end_step(cycles) - a) // sub + 1) * sub
        fail_end = a + (interval + 1) * sub
        if failure and not self.failure and (done_at is None or fail_end <= done_at):  # before the last cycle
            self.failure, self.failure_time = failure, t
            if stop_on_failure:
                self._cut(fail_end, strikes_until=fail_end - sub if failure == "diverged" else fail_end)
                return True
        if done_at is not None:
            self._cut(done_at, strikes_until=done_at)
            return True
        return False

    def _cut(self, end_step: int, *, strikes_until: int) -> None:
        self.steps = self._scanned = end_step
        self.tracker.truncate((strikes_until + 0.5) * self.dt)

    def rollout(self) -> Rollout:
        """The artefact of the run so far."""
        n, sub = self.steps, self.cfg.control_substeps
        return Rollout(start_phase=self.start_phase, period_s=self.curves.stride_time_s, dt_s=self.dt,
                       cycles_completed=self.tracker.cycles_completed, failure=self.failure,
                       failure_time_s=self.failure_time, heel_strikes_s=self.tracker.heel_strikes_s,
                       qpos=self.qpos_log[:n].copy(),
                       grf_vertical_n=-self.sens_log[:n, _SENS_VERTICAL],
                       grf_n=-self.sens_log[:n][:, _SENS_FORCE], cop_m=self.sens_log[:n][:, self._sens_point + 3],
                       grf_torque_nm=-self.sens_log[:n][:, self._sens_point],
                       torque_abs_sum_nm_s=float(np.abs(self.torque_log[:n // sub]).sum() * sub * self.dt),
                       torque_sq_sum_nm2_s=float(np.square(self.torque_log[:n // sub]).sum() * sub * self.dt),
                       steps=n)

    def run(self, curves: CurveSet, *, start_phase: float = 0.0, cycles: int = 15, policy=None,
            max_seconds: float | None = None, stop_on_failure: bool = True) -> Rollout:
        """Simulate ``cycles`` gait cycles (or until failure) starting at ``start_phase``.

        ``policy(obs) -> action`` in [-1, 1]^23, scaled by ``max_correction_rad``; None: open loop.
        ``stop_on_failure=False`` keeps stepping to the horizon (benchmarks), failure still recorded.
        Gait events are scanned every ``SimConfig.scan_intervals`` control intervals (the result
        is the same for any value, tested).
        """
        # Room for strides up to 50 % slower than the reference: a run ends at N cycles, a fall or a
        # stall (no right heel strike for max_stall_strides), rarely at the horizon.
        horizon = max_seconds if max_seconds is not None else (cycles + 1) * curves.stride_time_s * 1.5
        self.start(curves, start_phase=start_phase, max_seconds=horizon)
        correction = np.zeros(23)
        obs = np.empty(self.obs_size)
        scale = self.cfg.max_correction_rad
        every = self.cfg.scan_intervals * self.cfg.control_substeps
        while not self.exhausted:
            if policy is not None:  # scale * clip(action, -1, 1), in place
                np.minimum(np.maximum(policy(self.observe(obs)), -1.0, out=correction), 1.0, out=correction)
                correction *= scale
            if not self._step(correction):  # a non-finite correction: diverged, unless it ended before
                if not self._scan(cycles=cycles, stop_on_failure=stop_on_failure) and not self.failure:
                    self.failure, self.failure_time = "diverged", self.steps * self.dt
                break
            if (self.steps - self._scanned >= every or self.exhausted) and \
                    self._scan(cycles=cycles, stop_on_failure=stop_on_failure):
                break
        return self.rollout()


class GaitEvents:
    """Heel strikes, cycle count, falls, leg collisions, divergence and stalls from the sensor and
    state rows of whole control intervals."""

    def __init__(self, cfg: SimConfig, dt: float, start_phase: float, nq: int, nv: int):
        self.cfg, self.dt = cfg, dt
        self.heel_strikes_s: dict[str, list[float]] = {"r": [], "l": []}
        self.in_contact = {"r": True, "l": True}
        self.last_off_s = {"r": -1.0, "l": -1.0}
        # A run starting at phase 0 begins at a right heel strike: that is cycle 1's start.
        self.started = start_phase % 1.0 < 1e-9
        # full physics state rows: time, qpos (nq), qvel (nv), ...
        self._height = 1 + 1  # qpos[1]: pelvis height
        self._nq, self._nv = nq, nv
        self._qv = slice(1, 1 + nq + nv)
        self._v = slice(1 + nq, 1 + nq + nv)

    @property
    def cycles_completed(self) -> int:
        n = len(self.heel_strikes_s["r"])
        return n if self.started else max(n - 1, 0)

    def cycle_end_step(self, cycles: int) -> int:
        """Physics step index of the right heel strike that completes cycle number ``cycles``."""
        t = self.heel_strikes_s["r"][cycles - 1 if self.started else cycles]
        return int(round(t / self.dt)) - 1

    def truncate(self, until_s: float) -> None:
        """Forget heel strikes after ``until_s``."""
        for side in ("r", "l"):
            self.heel_strikes_s[side] = [t for t in self.heel_strikes_s[side] if t <= until_s]

    def scan(self, sens: np.ndarray, state: np.ndarray, first_step: int, sub: int, period_s: float):
        """Process steps ``first_step`` .. ``first_step + n - 1`` (whole intervals of ``sub`` steps):
        sensor rows and full physics state rows (time, qpos, qvel, ...).

        Returns (failure, time_s, interval) of the first failure ("" when none; interval = index
        within the block). Within an interval, divergence comes first (NaN or exploding speeds at
        its end, or MuJoCo's own reset after bad accelerations, seen as time going back), then a
        fall or leg collision (first touching row), then the pelvis height, then a stall.
        """
        cfg, dt = self.cfg, self.dt
        n = sens.shape[0]
        m = n // sub
        other, changes = kernels.scan_block(sens, state, sub, self._nq, self._nv, first_step * dt, dt,
                                            cfg.contact_threshold_n, self.in_contact["r"], self.in_contact["l"],
                                            cfg.max_speed, cfg.min_pelvis_height_m)
        last_before = self.heel_strikes_s["r"][-1] if self.heel_strikes_s["r"] else 0.0
        for k, foot, loaded in changes:  # heel strikes (after a long enough swing) and toe-offs
            side, t = "rl"[foot], (first_step + 1 + k) * dt
            if not loaded:
                self.last_off_s[side] = t
            elif self.last_off_s[side] >= 0 and t - self.last_off_s[side] >= cfg.min_swing_s:
                self.heel_strikes_s[side].append(t)
            self.in_contact[side] = bool(loaded)
        candidates = []  # (interval, priority, failure, time)
        if other:  # the rest only where something may have happened
            self._failures(sens, state, first_step, sub, candidates)
        i = self._stall(first_step, m, sub, period_s, last_before)
        if i is not None:
            candidates.append((i, 3, "stalled", (first_step + (i + 1) * sub) * dt))
        if not candidates:
            return "", 0.0, m
        i, _, what, t = min(candidates)
        return what, t, i

    def _failures(self, sens: np.ndarray, state: np.ndarray, first_step: int, sub: int, candidates: list) -> None:
        """Divergence, falls and leg collisions in the block, as (interval, priority, failure, time)."""
        cfg, dt = self.cfg, self.dt
        n = sens.shape[0]
        m = n // sub
        ends = state[sub - 1::sub]
        x = ends[:, self._qv]
        if (not math.isfinite(float(x.sum())) or np.abs(ends[:, self._v]).max() > cfg.max_speed
                or state[-1, 0] < (first_step + n - 0.5) * dt):
            bad = (~np.isfinite(x).all(axis=1)) | (np.abs(np.nan_to_num(ends[:, self._v], nan=0.0)).max(axis=1)
                                                   > cfg.max_speed)
            back = state[:, 0] < (first_step + 0.5 + np.arange(n)) * dt
            bad |= back.reshape(m, sub).any(axis=1)
            i = int(np.flatnonzero(bad)[0])
            candidates.append((i, 0, "diverged", (first_step + (i + 1) * sub) * dt))
        if sens[:, _SENS_FALL_START:_SENS_LEGS + 1].any():
            bad = np.flatnonzero(sens[:, _SENS_FALL].max(axis=1) > 0)
            legs = np.flatnonzero(sens[:, _SENS_LEGS] > 0)
            kb = int(bad[0]) if bad.size else n
            kl = int(legs[0]) if legs.size else n
            k, what = (kb, "fall") if kb <= kl else (kl, "leg_collision")
            candidates.append((k // sub, 1, what, (first_step + 1 + k) * dt))
        low = ends[:, self._height] < cfg.min_pelvis_height_m
        if low.any():
            i = int(np.flatnonzero(low)[0])
            candidates.append((i, 2, "fall", (first_step + (i + 1) * sub) * dt))

    def _stall(self, first_step: int, m: int, sub: int, period_s: float, last_before: float) -> int | None:
        """The first of ``m`` intervals from ``first_step`` that ends ``max_stall_strides`` (+1)
        strides after the last right heel strike before it (or the start); ``last_before``: the last
        strike before the block."""
        dt = self.dt
        limit = self.cfg.max_stall_strides * period_s + period_s
        if (first_step + m * sub) * dt - last_before <= limit:
            return None
        strikes = self.heel_strikes_s["r"]
        for i in range(m):
            now = (first_step + (i + 1) * sub) * dt
            k = bisect.bisect_right(strikes, now + 0.5 * dt)  # strikes up to this interval's end
            if now - (strikes[k - 1] if k else 0.0) > limit:
                return i
        return None
