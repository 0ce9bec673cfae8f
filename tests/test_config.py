"""Every field of every config against hostile values: a one-line ConfigError, or a meaning the
field's docstring gives (listed in ``DOCUMENTED``)."""

import dataclasses
import math

import pytest

from gaitpredict import config as config_util
from gaitpredict.curves.fit import FitConfig
from gaitpredict.errors import ConfigError
from gaitpredict.policy.ppo import PPOConfig
from gaitpredict.predict import objective as O
from gaitpredict.predict.run import PredictConfig
from gaitpredict.scenarios import files
from gaitpredict.sim.condition import AddedMass, ConditionConfig, JointLock, JointStop, Sole, TorqueLimit

BAD = (math.nan, math.inf, -math.inf, -1, 0, -1.0, 0.0, "wrong", None)

_PREDICT = {
    ("PredictConfig", "seed", 0): "seed 0 is a seed like any other",
    ("PredictConfig", "popsize", 0): "0 = pycma's default 4 + 3 ln(n)",
    ("PredictConfig", "max_minutes", 0): "0 = no wall-clock budget",
    ("PredictConfig", "target_objective", 0): "0: walks N cycles and meets the target",
    ("PredictConfig", "target_objective", -1): "below 0: never stop on the objective",
    ("PredictConfig", "max_restarts", 0): "no restart",
    ("PredictConfig", "robust_jitter", 0): "all start phases at the optimised one",
    ("PredictConfig", "workers", 0): "0: all cores",
    ("PredictConfig", "ray_address", ""): "'' starts a local Ray",
    ("PredictConfig", "ray_address", "wrong"): "an address, checked when Ray connects",
    ("PredictConfig", "min_improvement", 0): "any improvement of the secondary criterion counts",
}
#: (class, field, value) accepted, each with its documented meaning.
DOCUMENTED = {
    **_PREDICT,  # 0 == 0.0 and -1 == -1.0 as keys: one entry covers both
    ("ScenarioConfig", "start_phase", 0): "phase 0: right heel strike",
    ("ScenarioConfig", "reference", "wrong"): "a path, checked before any work (load_reference)",
    ("ScenarioConfig", "policy", "wrong"): "a path, checked before any work (load_policy)",
    ("Term", "weight", 0): "weight 0: the term is reported, not counted",
    ("ScenarioConfig", "name", "wrong"): "a name, free text", ("ScenarioConfig", "title", "wrong"): "free text",
    ("ModificationSpace", "phase_shift", 0): "false: no phase shifts",
    ("ConditionConfig", "speed_m_s", None): "none: no speed target",
    **{("JointStop", k, v): "an angle (deg, the model's sign convention)" for k in ("min_deg", "max_deg") for v in (-1, 0)},
    ("JointStop", "max_deg", None): "none: that side is free",
    ("JointStop", "margin_deg", 0): "the simulated stop engages at its stated angle (the limit's give then passes it)",
    **{("JointLock", "angle_deg", v): "an angle (deg)" for v in (-1, 0)},
    ("TorqueLimit", "fraction", 0): "no torque that way (a paralysed muscle group)",
    ("AddedMass", "position_m", None): "none: at the segment's centre of mass",
    **{("AddedMass", "position_m", v): "a point of the segment frame (m)" for v in ((-1,) * 3, (0,) * 3)},
    **{("Sole", k, 0): "no sole" for k in ("right_cm", "left_cm")},
    **{("Constraint", k, v): "a limit (deg or m)" for k in ("at_most", "at_least") for v in (-1, 0)},
    **{("Constraint", k, None): "none: the other bound is given" for k in ("at_most", "at_least")},
    ("Constraint", "tolerance", 0): "no tolerance", ("Constraint", "weight", 0): "reported, not counted",
    ("Objective", "device_constraints", 0): "false: stops and locks set no constraint",
    ("Objective", "device_constraint_weight", 0): "device constraints reported, not counted",
    ("Objective", "device_tolerance_deg", 0): "a device's constraint at its exact angle",
    **{(c, "weight", 0): "weight 0: the term is not scored"
       for c in ("Heading", "Speed", "GrfSymmetry", "Flight", "GrfPeak", "Onsets")},
    **{("Secondary", k, 0): "weight 0: the term does not rank the feasible gaits"
       for k in ("preserve", "preserve_sd", "effort", "change")},
    ("Heading", "tolerance_deg_per_cycle", 0): "no tolerance", ("GrfSymmetry", "tolerance_pct", 0): "no tolerance",
    ("Flight", "tolerance_pct", 0): "no tolerance", ("Onsets", "tolerance", 0): "no tolerance",
    **{(c, k, v): "an offset bound (deg or m)" for c in ("SearchCoordinate", "CoordinateBounds") for k in ("low", "high")
       for v in (-1, 0)},
    **{(c, "points", 0): "0: one offset per control point" for c in ("SearchCoordinate", "CoordinateBounds")},
    ("Search", "phase_shift", 0): "false: no phase shifts",
    # the search fields of a scenario mean what PredictConfig's do
    **{("Search", k, v): m for (c, k, v), m in list(_PREDICT.items()) if c == "PredictConfig" and k not in (
        "workers", "ray_address")},
    **{("Scenario", k, "wrong"): "free text" for k in ("name", "title", "description")},
    ("Scenario", "description", ""): "no description",
    **{("Scenario", k, "wrong"): "a path, checked before any work" for k in ("reference", "policy")},
    ("Scenario", "start_phase", 0): "phase 0: right heel strike",
    **{(c, "subject", "wrong"): "a subject's name, looked up where it is loaded (data.subjects)"
       for c in ("Scenario", "ModelConfig")},
    ("SimConfig", "max_correction_rad", 0): "0: the policy's corrections are cut to nothing",
    ("SimConfig", "min_swing_s", 0): "any lift-off counts before a heel strike",
    ("SimConfig", "min_pelvis_height_m", 0): "no fall by pelvis height",
    **{("RewardConfig", w, 0): "a reward weight of 0 drops the term"
       for w in ("w_pose", "w_vel", "w_end", "w_com", "w_torque", "w_contact", "w_grf", "w_flight", "w_bounce",
                 "w_grf_shape")},
    ("EnvConfig", "variation_share", 0): "0: plain imitation",
    ("EnvConfig", "offset_deg", 0): "angle curves not offset",
    ("EnvConfig", "offset_m", 0): "pelvis height not offset",
    ("EnvConfig", "min_varied", 0): "no least number of varied joints",
    ("EnvConfig", "stop_held", 0): "0: no stop holds its joint's reference",
    ("EnvConfig", "held_free", 0): "0: every held stop stays on the body",
    **{(c, "steer_gain", 0): "0: no heading feedback" for c in ("SimConfig", "Scenario")},
    **{("EnvConfig", k, (0, 0)): "(0, 0): no joint varied that way"
       for k in ("offset_count", "stop_count", "weak_count", "mass_count")},
    ("EnvConfig", "stop_cut", (0, 0)): "(0, 0): stops at the reference's own extremes",
    ("PPOConfig", "seed", 0): "seed 0 is a seed like any other",
    ("PPOConfig", "gae_lambda", 0): "lambda 0: one-step TD advantages",
    ("PPOConfig", "value_coef", 0): "no value loss",
    ("PPOConfig", "anneal_steps", 0): "0: anneal over total_steps",
    ("PPOConfig", "checkpoint_every_s", 0): "0: a checkpoint at every iteration's end",
    ("PPOConfig", "log_std_init", 0): "noise std 1", ("PPOConfig", "log_std_init", -1): "noise std 0.37",
    ("PPOConfig", "log_std_final", 0): "noise std 1", ("PPOConfig", "log_std_final", -1): "noise std 0.37",
    ("PPOConfig", "init_from", ""): "'' trains from scratch",
    ("PPOConfig", "init_from", "wrong"): "a path, checked before any work (load_networks)",
    **{("FitConfig", w, 0): "a penalty weight of 0 drops the penalty"
       for w in ("w_spacing", "w_mean_weight", "w_min_weight")},
    ("FitConfig", "min_gap_fraction", 0): "no spacing penalty",
    ("FitConfig", "seed", 0): "seed 0 is a seed like any other",
}


def _sections(cfg, out):
    out.append(cfg)
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            _sections(v, out)
        elif isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0]):
            for x in v:
                _sections(x, out)
    return out


def _values(current):
    if isinstance(current, tuple) and not dataclasses.is_dataclass(current):
        return [*BAD, *((b,) * max(len(current), 1) for b in BAD)]
    return BAD


def _every_section_scenario():
    """A scenario with every kind of section filled."""
    s = files.load("stiff_knee_paper")[0]
    return dataclasses.replace(s, condition=ConditionConfig(
        stops=(JointStop("knee_angle_r", min_deg=-20.0, max_deg=5.0),), locks=(JointLock("ankle_angle_l", 0.0),),
        torque_limits=(TorqueLimit("hip_flexion_r", 0.5),), added_masses=(AddedMass("tibia_r", 1.0, (0.0, -0.2, 0.0)),),
        sole=Sole(1.0, 0.0), speed_m_s=1.2))


def _cases():
    seen = set()
    for root in (PredictConfig(), PPOConfig(), FitConfig(), _every_section_scenario()):
        for cfg in _sections(root, []):
            for f in dataclasses.fields(cfg):
                if dataclasses.is_dataclass(getattr(cfg, f.name)) or (type(cfg).__name__, f.name) in seen:
                    continue
                seen.add((type(cfg).__name__, f.name))
                for bad in _values(getattr(cfg, f.name)):
                    yield cfg, f.name, bad


CASES = list(_cases())


def test_the_walk_covers_every_config_class():
    names = {type(c).__name__ for c, _, _ in CASES}
    assert names == {"PredictConfig", "ScenarioConfig", "SimConfig", "ModelConfig", "ObjectiveConfig", "Term",
                     "PPOConfig", "EnvConfig", "RewardConfig", "FitConfig", "ModificationSpace", "CoordinateBounds",
                     "ConditionConfig", "JointStop", "JointLock", "TorqueLimit", "AddedMass", "Sole", "Scenario",
                     "Objective", "Constraint", "Heading", "Speed", "GrfSymmetry", "Secondary", "Flight", "GrfPeak", "Onsets",
                     "Search", "SearchCoordinate"}


@pytest.mark.parametrize("cfg,name,bad", CASES, ids=[f"{type(c).__name__}.{n}={b!r}" for c, n, b in CASES])
def test_every_field_refuses_nonsense(cfg, name, bad):
    key = (type(cfg).__name__, name, bad)
    documented = not isinstance(bad, float) or math.isfinite(bad)
    try:
        dataclasses.replace(cfg, **{name: bad})
    except ConfigError as exc:
        assert "\n" not in str(exc) and name in str(exc)
        return
    assert documented and key in DOCUMENTED, f"{key} accepted without a documented meaning"


def test_set_names_the_assignment_and_the_field():
    with pytest.raises(ConfigError, match=r"^--set gamma=nan: PPOConfig.gamma: expected a finite number, found nan$"):
        config_util.override(PPOConfig(), ["gamma=nan"])
    with pytest.raises(ConfigError, match=r"ModelConfig.timestep_s: expected a value in \(0.0, 0.05\]"):
        config_util.override(PredictConfig(), ["scenario.sim.model.timestep_s=0"])


def test_from_dict_validates_too():
    data = config_util.to_dict(PredictConfig())
    data["scenario"]["sim"]["max_speed"] = "fast"
    with pytest.raises(ConfigError, match="^scenario.sim.max_speed: expected a number, found 'fast'$"):
        config_util.from_dict(PredictConfig, data)
    data["scenario"]["sim"]["max_speed"] = 100.0
    data["scenario"]["sim"]["max_sped"] = 3
    with pytest.raises(ConfigError, match=r"^scenario.sim.max_sped: unknown key \(did you mean 'max_speed'\?\)"):
        config_util.from_dict(PredictConfig, data)
    with pytest.raises(ConfigError, match="^PredictConfig: expected a table of keys"):
        config_util.from_dict(PredictConfig, [1, 2])
    # what to_dict wrote, from_dict reads back: every config, nested lists of sections and none included
    from gaitpredict.scenarios.schema import compile_scenario

    for cfg in (PredictConfig(), PPOConfig(), compile_scenario(_every_section_scenario()), _every_section_scenario()):
        assert config_util.from_dict(type(cfg), config_util.to_dict(cfg)) == cfg


def test_objective_term_parameters_are_checked():
    with pytest.raises(ConfigError, match="unknown parameter 'cycels'"):
        O.Term("failure", 1.0, (("cycels", 15.0),))
    with pytest.raises(ConfigError, match="cycles is the objective's"):
        O.Term("failure", 1.0, (("cycles", 15.0),))
    with pytest.raises(ConfigError, match="measure expected one of peak, minimum, range, found 'max'"):
        O.Term("constraint", 1.0, (("coordinate", "knee_angle_r"), ("measure", "max"), ("bound", "at_most"),
                                   ("limit", 1.0)))
    with pytest.raises(ConfigError, match="missing parameter"):
        O.Term("constraint", 1.0, (("coordinate", "knee_angle_r"),))
    with pytest.raises(ConfigError, match="the failure term is required"):
        O.ObjectiveConfig(terms=(O.Term("heading", 1.0),))
