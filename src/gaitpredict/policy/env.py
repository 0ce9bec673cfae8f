"""Gymnasium environment ``gaitpredict/Imitation-v0``: learn SPD target corrections that keep the
skeleton walking like the reference cycles.

Observation: ``Simulator.observation`` (joint angles, speeds, error to the targets, pelvis height,
orientation and velocities in the heading frame, phase as sin/cos). Action: the correction of
every actuated joint's target, in [-1, 1] (scaled by ``SimConfig.max_correction_rad``). Each
episode draws a training cycle and a start phase at random (reference state initialisation) and
ends early on a fall or a leg collision.

Variation (``variation_share`` > 0): that share of the episodes varies the body and the reference
at random, with nothing specific to any prediction scenario: control values of a few random
coordinates (any actuated joint, pelvis list and height) offset at random; joint stops that cut one
side of a few random joints' reference range (with ``stop_held`` > 0, that share of the stops
has its joint's reference held within the stop, as every device prediction starts:
``start = "within_stops"``; with ``held_free`` > 0, that share of the held stops then leaves the
body: the reference alone keeps the joint within the band, as the paper's stiff knee asks of a
controller with no device); torque limits lowered on a few random joints; a random segment
heavier or lighter. Each kind is drawn on joints of its own (a stop never comes with an offset of
the same joint's reference, so no episode presents a device together with a compensation that
would suit it), on either side, and every varied episode changes at least
``min_varied`` joints: the controller learns to carry modified references and a constrained body in
general, never one condition that a prediction then asks about.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.config import FRACTION, NON_NEGATIVE, POSITIVE, at_least, between, checked, ordered_pair
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.policy import reward as R
from gaitpredict.sim import realism
from gaitpredict.sim.condition import STOP_STIFFNESS_S, Condition
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.group import SimulatorGroup
from gaitpredict.sim.simulator import Simulator


@checked(episode_s=POSITIVE, variation_share=FRACTION, offset_count=ordered_pair(NON_NEGATIVE), offset_deg=NON_NEGATIVE,
         offset_m=NON_NEGATIVE, stop_count=ordered_pair(NON_NEGATIVE), stop_cut=ordered_pair(FRACTION), stop_held=FRACTION,
         held_free=FRACTION, weak_count=ordered_pair(NON_NEGATIVE), weak_scale=ordered_pair(between(0.0, 1.0, low_open=True)),
         mass_count=ordered_pair(NON_NEGATIVE), mass_scale=ordered_pair(POSITIVE), min_varied=at_least(0))
@dataclass(frozen=True)
class EnvConfig:
    """Episode settings."""

    sim: SimConfig = field(default_factory=SimConfig)
    reward: R.RewardConfig = field(default_factory=R.RewardConfig)
    #: Longest episode (s); about 9 gait cycles.
    episode_s: float = 10.0
    #: Share of episodes with random variation (0: plain imitation of the cycles).
    variation_share: float = 0.0
    #: Coordinates whose control values are offset, how many (low, high inclusive).
    offset_count: tuple[int, int] = (2, 5)
    #: Largest offset of a control value: angles (deg), pelvis height (m).
    offset_deg: float = 8.0
    offset_m: float = 0.02
    #: Joints with a stop, how many; each stop cuts this share range of one side of the joint's
    #: reference range over the cycle.
    stop_count: tuple[int, int] = (0, 2)
    stop_cut: tuple[float, float] = (0.1, 0.6)
    #: Share of the stops whose joint's reference curve is clipped into the stop.
    stop_held: float = 0.0
    #: Share of the held stops taken off the body again (the reference stays clipped; no stop acts).
    held_free: float = 0.0
    #: Joints with a lowered torque limit, how many, and the fraction of the model's limit.
    weak_count: tuple[int, int] = (0, 2)
    weak_scale: tuple[float, float] = (0.3, 1.0)
    #: Segments whose mass scales, how many, and the factor.
    mass_count: tuple[int, int] = (0, 1)
    mass_scale: tuple[float, float] = (0.8, 1.4)
    #: A varied episode changes at least this many joints (offsets, stops and torque limits).
    min_varied: int = 3


#: Coordinates whose curves the variation offsets: every actuated joint, pelvis list and height.
OFFSET_COORDINATES = ("pelvis_list", "pelvis_ty") + C.ACTUATED
#: Segments whose mass the variation scales.
MASS_SEGMENTS = ("pelvis", "femur_r", "tibia_r", "calcn_r", "femur_l", "tibia_l", "calcn_l", "torso")


def draw_variation(curves: CurveSet, cfg: EnvConfig, rng: np.random.Generator) -> tuple[CurveSet, Condition, dict]:
    """A random variation of ``curves`` and the body (module docstring): the varied curves, the
    condition and a description of what was drawn."""
    while True:
        n_off, n_stop, n_weak = (int(rng.integers(lo, hi + 1)) for lo, hi in
                                 (cfg.offset_count, cfg.stop_count, cfg.weak_count))
        if n_off + n_stop + n_weak >= cfg.min_varied:
            break
    joints = rng.permutation(len(C.ACTUATED))
    stop_j, weak_j = joints[:n_stop], joints[n_stop:n_stop + n_weak]
    free = [n for n in OFFSET_COORDINATES if n not in {C.ACTUATED[j] for j in stop_j}]
    off_names = [free[k] for k in rng.choice(len(free), n_off, replace=False)]
    values = curves.values.copy()
    changed = []
    for name in off_names:
        j = curves.coordinate_names.index(name)
        scale = cfg.offset_m if name in C.TRANSLATIONS else np.radians(cfg.offset_deg)
        values[j] += scale * rng.uniform(-1.0, 1.0, curves.n_control)
        changed.append(j)
    ref = curves.targets(np.linspace(0.0, 1.0, 64))[:, 6:]
    stops, held, freed = [], [], []
    for j in stop_j:
        lo, hi = float(ref[:, j].min()), float(ref[:, j].max())
        cut = rng.uniform(*cfg.stop_cut) * max(hi - lo, np.radians(5.0))
        stops.append((C.ACTUATED[j], lo + cut, np.inf, STOP_STIFFNESS_S) if rng.random() < 0.5
                     else (C.ACTUATED[j], -np.inf, hi - cut, STOP_STIFFNESS_S))
        if cfg.stop_held > 0 and rng.random() < cfg.stop_held:
            name, low, high, _ = stops[-1]
            k = curves.coordinate_names.index(name)
            values[k] = np.clip(values[k], low, high)
            changed.append(k)
            held.append(name)
            if cfg.held_free > 0 and rng.random() < cfg.held_free:
                freed.append(stops.pop())
    varied = curves.derived(name=f"{curves.name}+var", positions=curves.positions, values=values, changed=changed)
    weak = [(C.ACTUATED[j], scale, scale) for j in weak_j for scale in [float(rng.uniform(*cfg.weak_scale))]]
    n_mass = int(rng.integers(cfg.mass_count[0], cfg.mass_count[1] + 1))
    mass = [(MASS_SEGMENTS[k], float(rng.uniform(*cfg.mass_scale)))
            for k in rng.choice(len(MASS_SEGMENTS), n_mass, replace=False)]
    condition = Condition(stops=tuple(stops), torque_scale=tuple(weak), mass_scale=tuple(mass))
    return varied, condition, {"offsets": off_names, "stops": [s[0] for s in stops], "held": held,
                               "freed": [s[0] for s in freed],
                               "weak": [w[0] for w in weak], "mass": [m[0] for m in mass]}


class ImitationEnv(gym.Env):
    """One simulator tracking a random training cycle per episode."""

    metadata = {"render_modes": []}

    def __init__(self, curves: list[CurveSet] | None = None, cfg: EnvConfig = EnvConfig(), sim: Simulator | None = None):
        if curves is None:
            from gaitpredict.curves.curveset import select
            from gaitpredict.data.subjects import library

            lib = library(cfg.sim.model.subject)
            curves = select(lib, f"1-{min(8, len(lib))}")
        self.cfg = cfg
        self.curves = curves
        self.sim = Simulator(cfg.sim) if sim is None else sim
        self.refs = [R.ReferenceFeatures(self.sim.model, c) for c in curves]
        self.torque_norm = R.torque_norm(self.sim.model)
        self.ee_ids = R.end_effector_ids(self.sim.model)
        self.body_weight_n = realism.body_weight_n(self.sim.model)
        self.stance = R.StancePhases(cfg.sim.contact_threshold_n / self.body_weight_n, cfg.sim.model.subject)
        self._grf = np.empty((cfg.sim.control_substeps, 2))
        n = self.sim.obs_size
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (23,), np.float64)
        self._obs = np.empty(n)
        self.clip_index = 0
        self.reference = self.refs[0]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        self.clip_index = int(rng.integers(len(self.curves))) if not options or "clip" not in options else options["clip"]
        phase = float(rng.random()) if not options or "phase" not in options else options["phase"]
        curves = self.curves[self.clip_index]
        self.reference = self.refs[self.clip_index]
        self.variation = None
        if self.cfg.variation_share > 0 and rng.random() < self.cfg.variation_share:
            curves, condition, self.variation = draw_variation(curves, self.cfg, rng)
            self.reference = R.ReferenceFeatures(self.sim.model, curves)
            self.sim.set_condition(condition)
        else:
            self.sim.set_condition(Condition())
        self.sim.start(curves, start_phase=phase, max_seconds=self.cfg.episode_s)
        self._feet_on = self.stance.at(np.array([phase]))[0]  # the reference state starts as measured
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
    group = SimulatorGroup.of(sims)
    members = None if len(sims) == len(group.members) else sims  # all of them (checked by ``of``): no subset
    failures = group.advance(corrections, members)
    qpos, qvel, xpos, xmat, com, torque = group.state(members)
    f = R.features(qpos, qvel, xpos, xmat, com, first.ee_ids)
    phases = np.array([s.phase for s in sims])
    ref = R.Features.from_rows(R.reference_rows([e.reference for e in envs], phases))
    t = R.terms(f, ref, np.abs(torque).sum(axis=1), first.torque_norm, first.cfg.reward)
    grf = np.stack([s.interval_grf_n(e._grf) for s, e in zip(sims, envs)]) / first.body_weight_n
    threshold = first.cfg.sim.contact_threshold_n / first.body_weight_n
    before = np.array([e._feet_on for e in envs])
    contact = R.contact_terms(grf, threshold, first.stance.at(phases), before, first.cfg.reward,
                              first.stance.grf_at(phases))
    for e, g in zip(envs, grf):
        e._feet_on = g[-1] > threshold
    total = t.pop("total") + contact.pop("total")
    t.update(contact, total=total)
    terminated = np.array([fl in _TERMINAL for fl in failures])
    truncated = ~terminated & np.array([e.sim.exhausted for e in envs])
    reward = np.where(terminated, 0.0, t["total"])
    obs = group.observe(np.empty((len(envs), first.sim.obs_size)), members)
    return obs, reward, terminated, truncated, t, failures


def register() -> None:
    """Register ``gaitpredict/Imitation-v0`` with Gymnasium (for ``gym.make``; the trainer builds
    its environments directly). Importing this module registers nothing."""
    if "gaitpredict/Imitation-v0" not in gym.registry:
        gym.register(id="gaitpredict/Imitation-v0", entry_point="gaitpredict.policy.env:ImitationEnv")
