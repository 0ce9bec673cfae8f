"""One candidate evaluation: modified curves -> simulation -> objective. Runs in workers."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gaitpredict.config import Rule, between, checked, one_of
from gaitpredict.curves.curveset import CurveSet
from gaitpredict.curves.modification import ModificationSpace, clip_offsets, stiff_knee
from gaitpredict.errors import GaitError
from gaitpredict.policy.mlp import SHIPPED, NumpyPolicy, shipped_policy
from gaitpredict.predict import objective as O
from gaitpredict.predict.compensation import cycle_variation, reference_cycle
from gaitpredict.sim import layout
from gaitpredict.sim.condition import ConditionConfig, JointStop
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.rollout import Rollout
from gaitpredict.sim.simulator import Simulator

_NAMED = Rule("a name or a path", lambda s: s.strip() != "")
_SHA256 = Rule("'' or a sha256 (64 hex digits)",
               lambda s: s == "" or (len(s) == 64 and all(c in "0123456789abcdef" for c in s)))


def _knee_brace() -> SimConfig:
    return SimConfig(condition=ConditionConfig(stops=(JointStop("knee_angle_r", min_deg=-20.0),)))


@checked(reference=_NAMED, policy=_NAMED, start=one_of("reference", "within_stops"),
         start_phase=between(0.0, 1.0, high_open=True), policy_sha256=_SHA256)
@dataclass(frozen=True)
class ScenarioConfig:
    """What is simulated: the reference cycle, the policy, the body's condition (``sim.condition``),
    the modification space and where the search starts, the objective. The compiled form of a
    scenario file (``gaitpredict.scenarios``); the default is the built-in ``knee_brace``: the right
    knee's flexion stops at 20 deg in the simulation itself."""

    #: The scenario's name and one-line title (reports, run listings).
    name: str = "knee_brace"
    title: str = "Knee brace: right-knee flexion stopped at 20 deg"
    sim: SimConfig = field(default_factory=_knee_brace)
    objective: O.ObjectiveConfig = field(default_factory=O.ObjectiveConfig)
    #: A built-in library cycle ("C0-1" .. "C0-11") or a CurveSet .npz path.
    reference: str = "C0-1"
    #: "shipped" or a policy .npz path (``compile_scenario`` resolves a scenario's "subject" into one).
    policy: str = "shipped"
    #: The sha256 of the policy file when ``policy`` names one ("" for "shipped"): a run resumed
    #: after the file changed (a subject's policy trained again) is refused, not switched.
    policy_sha256: str = ""
    space: ModificationSpace = field(default_factory=stiff_knee)
    #: "within_stops": the reference with each stopped or locked coordinate of the space clipped
    #: into its stops (a reference the constrained joint can follow); "reference": unchanged.
    start: str = "within_stops"
    start_phase: float = 0.0


def load_reference(ref: str, subject: str = "built-in") -> CurveSet:
    """A cycle of the subject's library by name ("C0-1" ..) or a CurveSet .npz (``data.subjects``)."""
    from gaitpredict.data.subjects import resolve_reference

    return resolve_reference(ref, subject)


#: The simulator's observation and action sizes (``sim.layout``: the observation, the actuated joints).
OBS_SIZE, ACTION_SIZE = layout.OBS_SIZE, layout.NJ


#: The policy value meaning the subject's own policy (``train --subject`` stores it) when it has
#: one, else the shipped one; "shipped" is always the shipped (general) policy.
SUBJECT_POLICY = "subject"


def resolve_policy(spec: str, subject: str = "built-in") -> tuple[str, str | None]:
    """What ``spec`` names for ``subject``: "shipped" or a policy .npz path, and a one-line note
    saying which policy that is where the subject makes a difference (None otherwise). "subject"
    is the subject's own policy if it has one, else the shipped one; "shipped" is the shipped one
    (noted when the subject has its own); a path is itself."""
    from gaitpredict.data.subjects import BUILT_IN, describe_policy, policy_info

    if spec not in (SUBJECT_POLICY, "shipped") or subject == BUILT_IN:
        return ("shipped" if spec == SUBJECT_POLICY else spec), None
    info = policy_info(subject)
    if info is None:
        if spec == "shipped":
            return "shipped", None
        return "shipped", (f"subject {subject} has no policy of its own (gaitpredict train --subject {subject} "
                           "stores one): the shipped policy")
    if spec == "shipped":
        return "shipped", f"the shipped policy, not subject {subject}'s own ({info['file']}; policy 'subject' uses it)"
    return info["file"], f"subject {subject}'s own policy: {describe_policy(info)}"


def policy_digest(spec: str) -> str:
    """The sha256 of the policy file ``spec`` names ("" for "shipped" or a file that cannot be read:
    loading it says why)."""
    return "" if spec in ("shipped", SUBJECT_POLICY) else loaded_policy_sha256(spec)


def loaded_policy_sha256(spec: str, subject: str = "built-in") -> str:
    """The sha256 of the policy file ``spec`` loads for ``subject``, the shipped file included (""
    for a file that cannot be read: loading it says why). A prediction records it, so its figures
    name the weights that made them, and a run is not resumed on other weights."""
    from gaitpredict.data.subjects import file_sha256

    if spec == SUBJECT_POLICY:
        spec = resolve_policy(spec, subject)[0]
    try:
        return file_sha256(SHIPPED if spec == "shipped" else Path(spec))
    except OSError:
        return ""


def load_policy(spec: str, subject: str = "built-in", *, sha256: str = "") -> NumpyPolicy:
    """"shipped", "subject" (``resolve_policy``) or a policy .npz, checked to fit the simulator (a
    one-line GaitError if not); ``sha256``: the file's digest a run recorded (a changed file is refused)."""
    if spec == SUBJECT_POLICY:
        spec = resolve_policy(spec, subject)[0]
    if sha256 and spec != "shipped":
        found = policy_digest(spec)
        if found and found != sha256:
            raise GaitError(f"{spec}: not the policy file this run was started with (sha256 {found[:12]}..., "
                            f"recorded {sha256[:12]}...); start a new run, or put the file back")
    policy = shipped_policy() if spec == "shipped" else NumpyPolicy.load(spec)
    n_in, n_out = policy.obs_mean.shape[0], policy.biases[-1].shape[0]
    if (n_in, n_out) != (OBS_SIZE, ACTION_SIZE):
        raise GaitError(f"{spec}: a policy of {n_in} observations and {n_out} actions; the simulator has "
                        f"{OBS_SIZE} and {ACTION_SIZE}")
    return policy


def start_vector(cfg: ScenarioConfig) -> np.ndarray:
    """Where the search starts (physical units, ``ScenarioConfig.start``), within the space's bounds."""
    space = cfg.space
    vec = np.zeros(space.size)
    if cfg.start == "within_stops":
        lo, hi = space.bounds()
        names = [c.name for c in space.coordinates]
        for name, (low, high) in cfg.sim.condition.engaged_deg().items():
            if name in names and not space.coarse(name):
                sl = space.control_slice(name)
                ref = load_reference(cfg.reference, cfg.sim.model.subject)
                vec[sl] = np.clip(clip_offsets(ref, name, low, high), lo[sl], hi[sl])
    return vec


def person_variation(subject: str) -> np.ndarray:
    """``compensation.cycle_variation`` of the subject's library cycles (29, rad / m)."""
    from gaitpredict.data.subjects import library

    return cycle_variation(library(subject))


def held_reference(cfg: ScenarioConfig) -> CurveSet:
    """The reference the simulation tracks: with ``start = "within_stops"``, every stopped or locked
    coordinate outside the modification space, or coarse within it (``ModificationSpace.coarse``),
    has its curve clipped into its stops (the search cannot move it, or not point by point, and a
    servo should not pull against the device); the others start clipped through ``start_vector``."""
    ref = load_reference(cfg.reference, cfg.sim.model.subject)
    space = {c.name for c in cfg.space.coordinates if not cfg.space.coarse(c.name)}
    held = {n: lim for n, lim in cfg.sim.condition.engaged_deg().items() if n not in space}
    if cfg.start != "within_stops" or not held:
        return ref
    values = ref.values.copy()
    changed = []
    for name, (low, high) in held.items():
        j = ref.coordinate_names.index(name)
        values[j] += np.radians(clip_offsets(ref, name, low, high))
        changed.append(j)
    return ref.derived(name=ref.name, positions=ref.positions, values=values, changed=changed)


class Context:
    """Per-process state built once per scenario: simulator, reference curves, policy."""

    def __init__(self, cfg: ScenarioConfig):
        self.cfg = cfg
        self.sim = Simulator(cfg.sim)
        self.reference = held_reference(cfg)
        self.policy = load_policy(cfg.policy, cfg.sim.model.subject, sha256=cfg.policy_sha256)
        self.space = cfg.space
        #: The person's own reference cycle (before any device clips it): what ``preserve`` compares with.
        self.reference_cycle = reference_cycle(load_reference(cfg.reference, cfg.sim.model.subject))
        #: The person's stride-to-stride variation over their library's cycles (``preserve_sd``).
        self.variation = person_variation(cfg.sim.model.subject)
        self._start, self._units = start_vector(cfg), cfg.space.display_units()

    def moved(self, vector: np.ndarray) -> np.ndarray:
        """How far ``vector`` moved each parameter from the search's start (``objective.change``'s units)."""
        return (np.asarray(vector, dtype=float) - self._start) * self._units

    def simulate(self, vector: np.ndarray, phase_offset: float = 0.0) -> Rollout:
        curves = self.space.apply(self.reference, vector)
        return self.sim.run(curves, start_phase=self.cfg.start_phase + phase_offset, cycles=self.cfg.objective.cycles,
                            policy=self.policy)


@dataclass(frozen=True)
class ContextSetup:
    """What builds a worker's ``Context`` (an executor's ``setup``): equal for equal scenarios, so
    the workers of a search keep their simulator for its robustness runs."""

    cfg: ScenarioConfig

    def __call__(self) -> Context:
        return Context(self.cfg)


def summarise(r: Rollout, ctx: Context, vector: np.ndarray) -> dict:
    """Of candidate ``vector``'s walk ``r`` in ``ctx``'s scenario: the objective and its terms; the
    secondary criterion and its terms (on a feasible walk, else None and {}); the walk; each
    constraint's measure (mean over the scored cycles) and whether all hold (a cycle completed and
    every constraint term 0)."""
    cfg = ctx.cfg
    total, terms = O.score(r, cfg.objective)
    keys = [t.key for t in cfg.objective.constraints]
    second, second_terms = (O.secondary(r, cfg.objective, ctx.reference_cycle, ctx.moved(vector), ctx.variation)
                            if total == 0.0 and cfg.objective.secondary else (None, {}))
    return {"objective": total, "terms": terms, "secondary": second, "secondary_terms": second_terms,
            "cycles": r.cycles_completed, "success": bool(r.success),
            "failure": r.failure, "failure_time_s": float(r.failure_time_s),
            "constraints": O.constraint_measures(r, cfg.objective),
            "constraints_met": bool(r.cycle_bounds()) and all(terms[k] == 0.0 for k in keys)}


def evaluate_task(ctx: Context, task: tuple) -> dict:
    """Worker entry point (``executor.map(evaluate_task, tasks, setup=ContextSetup(cfg))``):
    ``(vector, phase_offset[, keep_cycle])`` -> summary dict of ``ctx``'s scenario.

    With ``keep_cycle`` (0-based), the summary also holds that gait cycle's coordinates (101 x 29)."""
    vector, offset = task[:2]
    keep = task[2] if len(task) > 2 else None
    cfg = ctx.cfg
    try:
        r = ctx.simulate(np.asarray(vector, dtype=float), offset)
    except (ValueError, FloatingPointError) as exc:  # a numerically broken candidate scores as a failure
        return {"objective": float(sum(t.weight for t in cfg.objective.terms if t.name == "failure")) * 1.001,
                "terms": {}, "secondary": None, "secondary_terms": {}, "cycles": 0, "success": False,
                "failure": f"diverged ({exc})", "failure_time_s": 0.0,
                "constraints": {t.key: None for t in cfg.objective.constraints}, "constraints_met": False}
    out = summarise(r, ctx, vector)
    if keep is not None:
        from gaitpredict.predict.compensation import cycle_coordinates

        c = cycle_coordinates(r, keep)
        out["cycle"] = None if c is None else c.tolist()
    return out


def load_json(path: Path):
    path = Path(path)
    if not path.is_file():
        raise GaitError(f"{path}: missing (has the run finished?)")
    from gaitpredict.rundir import read_json

    return read_json(path)


def save_json(path: Path, data) -> None:
    from gaitpredict.rundir import write_json

    write_json(path, data)
