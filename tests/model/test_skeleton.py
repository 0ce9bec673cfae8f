import mujoco
import numpy as np

from gaitpredict import coordinates as C
from gaitpredict.model import skeleton


def test_model_mass_dofs_actuators():
    m = skeleton.load_model()
    assert abs(float(m.body_mass.sum()) - 62.0) < 1e-3
    assert m.nv == 29 and m.nu == 23
    assert [m.joint(i).name for i in range(1, m.njnt)] == list(C.ACTUATED)
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    for i, name in enumerate(C.ACTUATED):
        assert m.actuator(i).name == name
        limit = skeleton.TORQUE_LIMIT_NM[skeleton.joint_group(name)]
        np.testing.assert_allclose(m.actuator_forcerange[i], [-limit, limit])
    geoms = {m.geom(i).name for i in range(m.ngeom)}
    assert {"heel_lat_r", "heel_med_l", "toe_r", "ball_lat_l", "floor"} <= geoms
    for i in range(m.ngeom):  # primitive geoms only
        assert int(m.geom_type[i]) in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_SPHERE,
                                  mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_BOX)


def test_qpos_coordinates_roundtrip():
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.5, 0.5, (20, 29))
    back = skeleton.coordinates_from_qpos(skeleton.qpos_from_coordinates(q))
    np.testing.assert_allclose(back, q, atol=1e-12)


def test_pelvis_orientation_is_body_fixed_zxy():
    # tilt about z, then list about the rotated x: compare MuJoCo's frame with the hinge chain.
    q = np.zeros(29)
    q[0], q[1], q[2] = 0.3, -0.2, 0.4
    m = skeleton.load_model()
    d = mujoco.MjData(m)
    d.qpos[:] = skeleton.qpos_from_coordinates(q)[0]
    mujoco.mj_kinematics(m, d)
    def rot(axis, a):
        c, s = np.cos(a), np.sin(a)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        R = np.eye(3)
        R[i, i] = R[j, j] = c
        R[i, j], R[j, i] = -s, s
        return R
    expected = rot(2, 0.3) @ rot(0, -0.2) @ rot(1, 0.4)
    np.testing.assert_allclose(d.xmat[1].reshape(3, 3), expected, atol=1e-12)


def test_feet_touch_ground_in_mid_stance(library):
    from gaitpredict.sim import reference

    m = skeleton.load_model()
    d = mujoco.MjData(m)
    qpos, _ = reference.reference_qpos_qvel(m, library[0], np.array([0.25]))
    d.qpos[:] = qpos[0]
    mujoco.mj_kinematics(m, d)
    r = skeleton.ModelConfig().foot_sphere_radius_m
    heel = d.geom("heel_lat_r").xpos[1] - r
    assert -0.025 < heel < 0.025  # calibrated on the mean of cycles 1-8, 15-35 % of the cycle


def test_stance_feet_stay_put_in_the_reference(library):
    """Both legs (the left one rebuilt from the right) plant their foot: in mid-stance the heel
    moves less than 2 cm over the floor, sideways or forward."""
    m = skeleton.load_model()
    d = mujoco.MjData(m)
    for curves in library[:8]:
        for side, window in (("r", (0.15, 0.35)), ("l", (0.65, 0.85))):
            ph = np.linspace(*window, 11)
            qpos = skeleton.qpos_from_coordinates(curves.targets(ph))
            pos = []
            for q in qpos:
                d.qpos[:] = q
                mujoco.mj_kinematics(m, d)
                pos.append(d.geom(f"heel_lat_{side}").xpos.copy())
            pos = np.array(pos)
            assert np.ptp(pos[:, 2]) < 0.02 and np.ptp(pos[:, 0]) < 0.02, (curves.name, side)


def test_load_model_gives_each_caller_its_own_model():
    a, b = skeleton.load_model(), skeleton.load_model()
    a.jnt_range[1] = (0.0, 0.0)
    assert a is not b and not np.array_equal(a.jnt_range, b.jnt_range)
    np.testing.assert_array_equal(skeleton.load_model().jnt_range, b.jnt_range)
