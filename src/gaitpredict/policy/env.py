"""Gymnasium environment ``gaitpredict/Imitation-v0``: learn SPD target corrections that keep the
skeleton walking like the reference cycles.

Observation: ``Simulator.observation`` (joint angles, speeds, error to the targets, pelvis height,
orientation and velocities in the heading frame, phase as sin/cos). Action: the correction of
every actuated joint's target, in [-1, 1] (scaled by ``SimConfig.max_correction_rad``). Each
episode draws a training cycle and a start phase at random (reference state initialisation) and
ends early on a fall or a leg collision.

Augmentation (``stiff_knee_share`` > 0): that share of the episodes walks with a right-knee brace
(flexion stopped at an angle drawn in ``stiff_knee_peak_deg``) and tracks a stiff-knee variant of
the drawn cycle: the right knee's control values clipped at the brace angle plus a margin drawn in
``stiff_knee_margin_deg``, and the other coordinates of the stiff-knee modification space offset
at random within ``stiff_knee_offset_share`` of their bounds. A policy trained so has met the
brace and the references the stiff-knee prediction proposes, and learnt compensations that keep
them walking.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from gaitpredict.config import FRACTION, NON_NEGATIVE, POSITIVE, between, checked, ordered_pair
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.policy import reward as R
from gaitpredict.sim.simulator import SimConfig, Simulator


@checked(episode_s=POSITIVE, stiff_knee_share=FRACTION, stiff_knee_peak_deg=ordered_pair(between(0.0, 120.0, low_open=True)),
         stiff_knee_margin_deg=ordered_pair(NON_NEGATIVE), stiff_knee_offset_share=FRACTION)
@dataclass(frozen=True)
class EnvConfig:
    """Episode settings."""

    sim: SimConfig = field(default_factory=SimConfig)
    reward: R.RewardConfig = field(default_factory=R.RewardConfig)
    #: Longest episode (s); about 9 gait cycles.
    episode_s: float = 10.0
    #: Share of episodes on a random stiff-knee variant of the drawn cycle (0: plain imitation).
    stiff_knee_share: float = 0.0
    #: Range of the brace angle (deg of right-knee flexion).
    stiff_knee_peak_deg: tuple[float, float] = (15.0, 35.0)
    #: Range of the reference knee's peak flexion beyond the brace angle (deg).
    stiff_knee_margin_deg: tuple[float, float] = (0.0, 20.0)
    #: The other stiff-knee coordinates move uniformly within this share of their bounds.
    stiff_knee_offset_share: float = 0.3


class ImitationEnv(gym.Env):
    """One simulator tracking a random training cycle per episode."""

    metadata = {"render_modes": []}

    def __init__(self, curves: list[CurveSet] | None = None, cfg: EnvConfig = EnvConfig(), sim: Simulator | None = None):
        if curves is None:
            from gaitpredict.curves.curveset import default_library, select

            curves = select(default_library(), "1-8")
        self.cfg = cfg
        self.curves = curves
        self.sim = Simulator(cfg.sim) if sim is None else sim
        self.refs = [R.ReferenceFeatures(self.sim.model, c) for c in curves]
        self.torque_norm = R.torque_norm(self.sim.model)
        self.ee_ids = R.end_effector_ids(self.sim.model)
        n = self.sim.obs_size
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (23,), np.float64)
        self._obs = np.empty(n)
        self.clip_index = 0
        self.reference = self.refs[0]

    def stiff_knee_variant(self, curves: CurveSet, brace_deg: float, rng: np.random.Generator) -> CurveSet:
        """A random stiff-knee variant of ``curves`` for a brace at ``brace_deg`` (module docstring)."""
        from gaitpredict.curves.modification import knee_clip_offsets, stiff_knee

        space = stiff_knee(curves.n_control)
        lo, hi = space.bounds()
        share = self.cfg.stiff_knee_offset_share
        vec = np.clip(share * (hi - lo) / 2 * rng.uniform(-1.0, 1.0, space.size), lo, hi)
        vec[space.control_slice("knee_angle_r")] = knee_clip_offsets(
            curves, brace_deg + rng.uniform(*self.cfg.stiff_knee_margin_deg))
        return space.apply(curves, vec, name=f"{curves.name}+stiff")

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self.clip_index = int(rng.integers(len(self.curves))) if not options or "clip" not in options else options["clip"]
        phase = float(rng.random()) if not options or "phase" not in options else options["phase"]
        curves = self.curves[self.clip_index]
        self.reference = self.refs[self.clip_index]
        if self.cfg.stiff_knee_share > 0 and rng.random() < self.cfg.stiff_knee_share:
            brace = float(rng.uniform(*self.cfg.stiff_knee_peak_deg))
            curves = self.stiff_knee_variant(curves, brace, rng)
            self.reference = R.ReferenceFeatures(self.sim.model, curves)
            self.sim.set_knee_brace(brace)
        else:
            self.sim.set_knee_brace(self.cfg.sim.knee_brace_deg)
        self.sim.start(curves, start_phase=phase, max_seconds=self.cfg.episode_s)
        return self.sim.observe(self._obs).copy(), {"clip": self.clip_index}

    def step(self, action):
        obs, reward, terminated, truncated, terms, failures = step_envs([self], np.asarray(action, dtype=float)[None])
        info = {"terms": {k: float(v[0]) for k, v in terms.items()}, "failure": failures[0]}
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info


_TERMINAL = ("fall", "leg_collision", "diverged", "stalled")


def step_envs(envs: list[ImitationEnv], actions: np.ndarray):
    """Step environments of one simulator group (``make_envs``; or one environment) by a control
    interval each, their physics in one MuJoCo call and the reward of all in one vectorised pass;
    returns stacked (obs, reward, terminated, truncated), the reward terms (name -> (E,)) and the
    failure causes. The reward's body positions, like the observation's pelvis orientation, are
    those MuJoCo computed in the interval's last physics step, as in deployment."""
    first = envs[0]
    corrections = first.cfg.sim.max_correction_rad * np.clip(actions, -1.0, 1.0)
    sims = [e.sim for e in envs]
    failures = Simulator.advance_group(sims, corrections)
    qpos, qvel, xpos, xmat, com, torque = Simulator.group_state(sims)
    f = R.features(qpos, qvel, xpos, xmat, com, first.ee_ids)
    ref = R.Features.from_rows(R.reference_rows([e.reference for e in envs], np.array([s.phase for s in sims])))
    t = R.terms(f, ref, np.abs(torque).sum(axis=1), first.torque_norm, first.cfg.reward)
    terminated = np.array([fl in _TERMINAL for fl in failures])
    truncated = ~terminated & np.array([e.sim.exhausted for e in envs])
    reward = np.where(terminated, 0.0, t["total"])
    obs = Simulator.observe_group(sims, np.empty((len(envs), first.sim.obs_size)))
    return obs, reward, terminated, truncated, t, failures


def register() -> None:
    if "gaitpredict/Imitation-v0" not in gym.registry:
        gym.register(id="gaitpredict/Imitation-v0", entry_point="gaitpredict.policy.env:ImitationEnv")


register()
