"""Conditions applied to the body: stops, locks, one-sided torque limits, added masses, soles."""

import math

import mujoco
import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.errors import ConfigError
from gaitpredict.model import skeleton
from gaitpredict.sim.condition import (
    STOP_MARGIN_DEG,
    AddedMass,
    Condition,
    ConditionConfig,
    JointLock,
    JointStop,
    Sole,
    TorqueLimit,
)
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.simulator import Simulator


def _sim(**condition) -> Simulator:
    return Simulator(SimConfig(condition=ConditionConfig(**condition)))


def _peak_flexion(r, name="knee_angle_r"):
    return np.degrees(-r.qpos[:, 7 + C.ACTUATED.index(name)].min())


def test_a_knee_stop_holds_and_is_per_simulator(library):
    braced, free = _sim(stops=(JointStop("knee_angle_r", min_deg=-20.0),)), Simulator()
    r = braced.run(library[0], cycles=1, max_seconds=1.0, stop_on_failure=False)
    assert _peak_flexion(r) <= 20.0  # the servo pulls toward 67 deg; the stop holds its stated angle
    assert _peak_flexion(free.run(library[0], cycles=1, max_seconds=1.0, stop_on_failure=False)) > 40.0
    # a variation on top keeps the config's stop; clearing it gives the stop back alone
    j = braced.model.joint("knee_angle_r").id
    braced.set_condition(Condition(stops=(("ankle_angle_r", -0.1, 0.1, 0.005),)))
    assert braced.model.jnt_range[j, 0] == pytest.approx(-math.radians(20.0 - STOP_MARGIN_DEG))
    assert braced.model.jnt_range[braced.model.joint("ankle_angle_r").id].tolist() == [-0.1, 0.1]
    braced.set_condition(Condition())
    k = braced.model.joint("ankle_angle_r").id
    np.testing.assert_array_equal(braced.model.jnt_range[k], free.model.jnt_range[k])
    assert braced.model.jnt_range[j, 0] == pytest.approx(-math.radians(20.0 - STOP_MARGIN_DEG))


def test_stops_engage_their_margin_inside_the_stated_angles_and_locks_as_stated():
    c = ConditionConfig(stops=(JointStop("ankle_angle_r", min_deg=-15.0, max_deg=10.0, margin_deg=0.5),
                               JointStop("knee_angle_r", min_deg=-20.0, margin_deg=0.0)),
                        locks=(JointLock("hip_flexion_l", 5.0),))
    assert c.limits_deg() == {"ankle_angle_r": (-15.0, 10.0), "knee_angle_r": (-20.0, math.inf),
                              "hip_flexion_l": (5.0, 5.0)}
    assert c.engaged_deg() == {"ankle_angle_r": (-14.5, 9.5), "knee_angle_r": (-20.0, math.inf),
                               "hip_flexion_l": (5.0, 5.0)}


def test_a_lock_holds_the_joint_near_its_angle(library):
    sim = _sim(locks=(JointLock("ankle_angle_r", 5.0),))
    r = sim.run(library[0], cycles=1, max_seconds=1.0, stop_on_failure=False)
    ankle = np.degrees(r.qpos[:, 7 + C.ACTUATED.index("ankle_angle_r")])
    assert np.abs(ankle - 5.0).max() < 1.5  # the reference swings it over 25 deg


def test_a_one_sided_torque_limit_scales_that_direction_only():
    sim = _sim(torque_limits=(TorqueLimit("ankle_angle_r", 0.3, "negative"), TorqueLimit("hip_flexion_l", 0.5)))
    base = skeleton.load_model()
    a, h = sim.model.actuator("ankle_angle_r").id, sim.model.actuator("hip_flexion_l").id
    np.testing.assert_allclose(sim.model.actuator_forcerange[a], base.actuator_forcerange[a] * (0.3, 1.0))
    np.testing.assert_allclose(sim.model.actuator_forcerange[h], base.actuator_forcerange[h] * 0.5)


def test_an_added_mass_is_carried_by_its_segment():
    base = skeleton.load_model()
    heavy = _sim(added_masses=(AddedMass("tibia_r", 2.0),)).model
    assert heavy.body_subtreemass[0] == pytest.approx(base.body_subtreemass[0] + 2.0)
    # welded at the shank's centre of mass: the shank's own subtree gains exactly 2 kg
    t0, t1 = base.body("tibia_r").id, heavy.body("tibia_r").id
    assert heavy.body_subtreemass[t1] == pytest.approx(base.body_subtreemass[t0] + 2.0)
    assert heavy.nq == base.nq and heavy.nu == base.nu  # no joint added
    d = mujoco.MjData(heavy)
    mujoco.mj_forward(heavy, d)
    mass = heavy.body("added_mass_0_tibia_r")
    np.testing.assert_allclose(d.xpos[mass.id], d.xipos[heavy.body("tibia_r").id], atol=1e-9)


def test_a_sole_lowers_the_foot_and_the_walk_starts_above_the_floor(library):
    plain, raised = skeleton.load_model(), _sim(sole=Sole(left_cm=2.0)).model
    for g in ("heel_lat_l", "ball_med_l", "fore_lat_l"):
        assert raised.geom(g).pos[1] == pytest.approx(plain.geom(g).pos[1] - 0.02)
    assert raised.geom("heel_lat_r").pos[1] == plain.geom("heel_lat_r").pos[1]
    sim = _sim(sole=Sole(left_cm=2.0))
    sim.reset(library[0], 0.0)
    lowest = min(sim.data.geom_xpos[sim.model.geom(g).id][1] for g in ("heel_lat_l", "ball_lat_l", "heel_lat_r"))
    assert lowest - skeleton.ModelConfig().foot_sphere_radius_m > -0.005  # no foot starts 2 cm in the floor


def test_the_default_condition_leaves_the_model_as_built():
    sim, base = Simulator(), skeleton.load_model()
    for field in ("jnt_range", "jnt_solref", "actuator_forcerange", "body_mass", "geom_pos"):
        np.testing.assert_array_equal(getattr(sim.model, field), getattr(base, field))


@pytest.mark.parametrize("make,match", [
    (lambda: JointStop("knee_angle_r"), "expected min_deg, max_deg or both"),
    (lambda: JointStop("knee_angle_r", min_deg=10.0, max_deg=-10.0), "expected min_deg < max_deg"),
    (lambda: JointStop("ankle_angle_r", min_deg=-1.0, max_deg=1.0, margin_deg=1.0), r"max_deg - min_deg > 2 x margin_deg"),
    (lambda: JointStop("knee_angle_r", min_deg=-20.0, margin_deg=-1.0), r"margin_deg: expected a value in \[0.0, 10.0\]"),
    (lambda: JointStop("pelvis_tx", min_deg=0.0), "pelvis coordinates are free"),
    (lambda: JointStop("knee_angle", min_deg=0.0), "did you mean 'knee_angle_r'"),
    (lambda: TorqueLimit("ankle_angle_r", 30.0), r"expected a value in \[0.0, 1.0\]"),
    (lambda: TorqueLimit("ankle_angle_r", 0.3, "plantar"), "expected one of both, negative, positive"),
    (lambda: AddedMass("shank_r", 2.0), "did you mean"),
    (lambda: AddedMass("tibia_r", 2.0, (0.0, -20.0, 0.0)), "within 1 m"),
    (lambda: Sole(left_cm=20.0), r"Sole.left_cm: expected a value in \[0.0, 10.0\]"),
    (lambda: ConditionConfig(stops=(JointStop("knee_angle_r", min_deg=-20.0),), locks=(JointLock("knee_angle_r", -40.0),)),
     "excludes its lock"),
    (lambda: ConditionConfig(stops=(JointStop("knee_angle_r", min_deg=-20.0), JointStop("knee_angle_r", max_deg=0.0))),
     "listed twice"),
])
def test_bad_conditions_are_one_line_errors(make, match):
    with pytest.raises(ConfigError, match=match) as exc:
        make()
    assert "\n" not in str(exc.value)
