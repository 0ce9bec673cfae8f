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

import math

import mujoco
import numpy as np

from gaitpredict import coordinates as C
from gaitpredict import kernels
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.model import skeleton
from gaitpredict.sim import layout, reference
from gaitpredict.sim.condition import Condition
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.events import GaitEvents
from gaitpredict.sim.layout import SENS_FORCE, SENS_VERTICAL
from gaitpredict.sim.physics import CONDITION_FIELDS, FULLPHYSICS, OwnData, Physics
from gaitpredict.sim.rollout import Rollout


class Simulator:
    """One skeleton, one MjData; simulates gait from a CurveSet with an optional policy.

    ``policy(obs) -> correction`` maps an observation (``obs_size``,) to a correction (23,) in
    [-1, 1], scaled by ``max_correction_rad``.
    """

    def __init__(self, cfg: SimConfig = SimConfig(), *, physics: Physics | None = None, row: int = 0):
        self.cfg = cfg
        # its own model (the condition edits it) and data: alone, they are the physics; in a group
        # (``physics``, ``row``: made by ``SimulatorGroup``), the reset's workspace, the group's batch
        # stepping one shared model with this one's limits in its row
        self.model = skeleton.load_model(cfg.model, cfg.condition.body())
        self.data = mujoco.MjData(self.model)
        self.physics, self.row = (OwnData(self.model, self.data), 0) if physics is None else (physics, row)
        #: The ``SimulatorGroup`` this simulator belongs to (None: alone).
        self.group = None
        self.dt = self.model.opt.timestep
        layout.check_sensors(self.model)  # the kernels read the sensors at the layout's columns
        self.obs_size = layout.OBS_SIZE
        self.nstate = mujoco.mj_stateSize(self.model, FULLPHYSICS)
        self._block = np.empty((1, cfg.control_substeps, self.model.nu))  # one interval's controls
        # the last interval's correction, and what of the step from it to the new one each physics
        # step of an interval has still to go (``SimConfig.correction_ramp``)
        self._held = np.zeros(self.model.nu)
        sub = cfg.control_substeps
        self._ramp_steps = (sub - 1 - np.arange(sub)) / sub if cfg.correction_ramp else None
        self._ramp_rest = None if self._ramp_steps is None else self._ramp_steps[:, None]  # by step and joint
        self._step_left, self._ramp_block = np.empty(self.model.nu), np.empty((sub, self.model.nu))
        self._ids = np.array([self.row], np.int32)
        # heading feedback (``SimConfig.steer_gain``): the hips' rotation targets, opposite senses
        self._steer_joints = np.array([C.ACTUATED.index("hip_rotation_r"), C.ACTUATED.index("hip_rotation_l")])
        self._steer_signs = np.array([-1.0, 1.0]) * cfg.steer_gain
        self._start_yaw = 0.0
        # Views of this simulation's row of the batch, read every control interval (a property
        # access costs more than the arithmetic): pose and velocities (its state), and what MuJoCo
        # computed in the last physics step: pelvis orientation, servo torques.
        p, i = self.physics, self.row
        self._qpos, self._qvel, self._pelvis_xmat, self._servo_torque = p.qpos[i], p.qvel[i], p.xmat[i, 1], p.force[i]
        # columns of each foot's torque (3) then centre of pressure (3)
        self._sens_point = np.array([[self.model.sensor(f"grf_point_{f}").adr[0] + k for k in range(3)] for f in "rl"])
        # the model's own joint limits, torque limits and masses: conditions are applied on top
        m = self.model
        self._base = {k: getattr(m, k).copy() for k in CONDITION_FIELDS}
        # the scenario's condition, always applied; and the one ``set_condition`` adds on top
        self._fixed, self._condition = cfg.condition.runtime(), Condition()
        #: The reference state starts this much higher (m): a raised sole must not start in the floor.
        self._start_lift = max(cfg.condition.sole.metres)
        self._apply_condition()

    def set_condition(self, condition: Condition) -> None:
        """Apply ``condition`` (joint stops, torque limits, mass factors) from the next run on, on
        top of the config's and replacing the previous one."""
        self._condition = condition
        self._apply_condition()

    def _apply_condition(self) -> None:
        m, c = self.model, self._condition.then(self._fixed)
        for k in CONDITION_FIELDS:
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
        p, i = self.physics, self.row
        for k in CONDITION_FIELDS:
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
        """Observation (``layout.OBSERVATION``): joint angles, speeds, error to the reference
        targets, pelvis height, pelvis up-axis / linear / angular velocity in the heading frame,
        phase (sin, cos), and the error to the reference pelvis (up-axis in its heading frame,
        height): the pelvis is not actuated, so this is how modified pelvis curves reach the
        controller."""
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
        self.physics.load(self.row, self.data)  # computes what the first observation reads
        self._start_yaw = self._yaw()
        self.tracker = GaitEvents(self.cfg, self.dt, start_phase, self.model.nq, self.model.nv)
        self.steps = self._scanned = 0
        self.failure, self.failure_time = "", 0.0
        self._held[:] = 0.0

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
        ref_q, phase, ref_pelvis = self.observation_inputs()
        return self.observation(ref_q, phase, out, ref_pelvis)

    def observation_inputs(self) -> tuple[np.ndarray, float, np.ndarray]:
        """What the observation now compares the state with: the target, the phase in [0, 1) and
        the reference pelvis (up-axis, height)."""
        i = self.steps
        if i >= self._targets_ready:
            self._extend_targets(i + 1)
        return self.targets[i], float(self.phases[i]) % 1.0, self.ref_pelvis[i // self.cfg.control_substeps]

    def advance(self, correction: np.ndarray) -> str:
        """Run one control interval with a joint-target ``correction`` (23,) in rad and its gait
        events; returns the failure cause ("" while walking)."""
        return self.events_after(self._step(correction))

    def interval_grf_n(self, out: np.ndarray) -> np.ndarray:
        """Vertical ground force (N) of both feet (right, left) at every physics step of the last
        control interval, into ``out`` (sub x 2); zeros before the first."""
        a = self.steps - self.cfg.control_substeps
        if a < 0:
            out[:] = 0.0
        else:
            np.negative(self.sens_log[a:self.steps, SENS_VERTICAL], out=out)
        return out

    def quiet_interval(self) -> str:
        """The events after an interval whose first pass found nothing (``quiet_intervals``): only
        a stall can end the run there."""
        sub, tr = self.cfg.control_substeps, self.tracker
        strikes = tr.heel_strikes_s["r"]
        if self._scanned == self.steps - sub and tr._stall(self._scanned, 1, sub, self.curves.stride_time_s,
                                                           strikes[-1] if strikes else 0.0) is None:
            self._scanned = self.steps
            return self.failure
        return self.events_after(True)

    def events_after(self, stepped: bool) -> str:
        if stepped:
            self._scan(cycles=None, stop_on_failure=True)
        elif not self.failure:
            self.failure, self.failure_time = "diverged", self.steps * self.dt
        return self.failure

    def _step(self, correction: np.ndarray) -> bool:
        """Physics of one control interval (no events); False (nothing stepped) when the correction
        is not finite or MuJoCo raised an error."""
        i0, sub = self.steps, self.cfg.control_substeps
        k = i0 // sub
        # the physics logs straight into this run's arrays
        if self.physics.stepper is not None:  # controls and physics in one compiled call
            if self.cfg.steer_gain and math.isfinite(correction.sum()):
                correction = self._steered(correction)
            if i0 + sub > self._targets_ready:
                self._extend_targets(i0 + sub)
            if not self.physics.step_targets(self.targets[i0:i0 + sub], correction, self._held, self._ramp_steps,
                                             self._state_blocks[k, 0], self._sens_blocks[k, 0]):
                return False
        elif not self.controls(correction, self._block[0]) or \
                self.physics.rollout(self._ids, self._block, self._state_blocks[k], self._sens_blocks[k]):
            return False
        self._stepped(k)
        return True

    def controls(self, correction: np.ndarray, out: np.ndarray) -> bool:
        """The next interval's servo targets, reference + ``correction`` (ramped from the last
        interval's with ``SimConfig.correction_ramp``), into ``out`` (sub x nu); False when the
        correction is not finite."""
        i0, sub = self.steps, self.cfg.control_substeps
        if not math.isfinite(correction.sum()):
            return False
        if self.cfg.steer_gain:
            correction = self._steered(correction)
        if i0 + sub > self._targets_ready:
            self._extend_targets(i0 + sub)
        np.add(self.targets[i0:i0 + sub], correction, out=out)
        if self._ramp_rest is not None:  # in place: this runs every control interval
            np.subtract(self._held, correction, out=self._step_left)
            np.multiply(self._ramp_rest, self._step_left, out=self._ramp_block)
            out += self._ramp_block
            self._held[:] = correction
        return True

    def _yaw(self) -> float:
        """The walking direction now (rad): ``rollout.heading_yaw`` of this state, in scalar math."""
        w, x, y, z = self._qpos[3:7]
        return math.atan2(-2.0 * (x * z - w * y), w * w + x * x - y * y - z * z)

    def _steered(self, correction: np.ndarray) -> np.ndarray:
        """``correction`` with the heading feedback added (``SimConfig.steer_gain``; a new array)."""
        out = correction.copy()
        out[self._steer_joints] += self._steer_signs * math.remainder(self._yaw() - self._start_yaw, math.tau)
        return out

    def _stepped(self, k: int) -> None:
        """Interval ``k`` was stepped and logged."""
        self.steps += self.cfg.control_substeps
        self.torque_log[k] = self._servo_torque

    def log_interval(self, state: np.ndarray, sensordata: np.ndarray) -> None:
        """The group stepped this simulator's next interval: its state and sensors (sub x ...)."""
        k = self.steps // self.cfg.control_substeps
        self._state_blocks[k, 0] = state
        self._sens_blocks[k, 0] = sensordata
        self._stepped(k)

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
                       grf_vertical_n=-self.sens_log[:n, SENS_VERTICAL],
                       grf_n=-self.sens_log[:n][:, SENS_FORCE], cop_m=self.sens_log[:n][:, self._sens_point + 3],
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


