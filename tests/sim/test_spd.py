"""SPD (Tan, Liu & Turk 2011) as MuJoCo servos with implicit damping."""

import mujoco
import numpy as np

from gaitpredict.model import skeleton

KP, KD, DT = 400.0, 30.0, 0.002

PENDULUM = f"""<mujoco><option timestep="{DT}" integrator="implicitfast" gravity="0 0 -9.81"/>
<worldbody><body><joint name="j" type="hinge" axis="0 1 0"/>
<geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="2"/></body></worldbody>
<actuator><general joint="j" gaintype="fixed" biastype="affine" gainprm="{KP}"
 biasprm="0 {-KP} {-(KD + KP * DT)}"/></actuator></mujoco>"""


def spd_torque(q, qd, qdd, target, kp, kd, dt):
    """Tan et al.: tau = -kp (q + dt qd - target) - kd (qd + dt qdd)."""
    return -kp * (q + dt * qd - target) - kd * (qd + dt * qdd)


def test_servo_torque_matches_spd_formula():
    m = mujoco.MjModel.from_xml_string(PENDULUM)
    d = mujoco.MjData(m)
    d.qpos[0], d.qvel[0] = 0.4, -1.5
    for step in range(200):
        target = 0.3 * np.sin(step * DT * 6)
        d.ctrl[0] = target
        q, qd = d.qpos[0], d.qvel[0]
        mujoco.mj_step(m, d)
        qdd = (d.qvel[0] - qd) / DT  # the acceleration the implicit step produced
        tau = spd_torque(q, qd, qdd, target, KP, KD, DT)
        # the servo force MuJoCo applied, with its damping integrated implicitly:
        applied = KP * target - KP * q - (KD + KP * DT) * (qd + DT * qdd)
        np.testing.assert_allclose(applied, tau, rtol=0, atol=KP * DT * DT * abs(qdd) + 1e-9)


def test_stable_tracking_pelvis_held(library):
    """Kinematically driven: pelvis welded in the air, every joint tracks the reference stably."""
    xml = skeleton.build_mjcf().replace('<freejoint name="pelvis"/>', "")
    xml = xml.replace('<body name="pelvis" pos="0 0.95 0">', '<body name="pelvis" pos="0 1.5 0">')
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    curves = library[0]
    n = int(5.0 / m.opt.timestep)
    phases = np.arange(n + 1) * m.opt.timestep / curves.stride_time_s
    targets = curves.targets(phases)[:, 6:]
    d.qpos[:] = targets[0]
    err = []
    for i in range(n):
        d.ctrl[:] = targets[i]
        mujoco.mj_step(m, d)
        err.append(np.abs(d.qpos - targets[i + 1]).max())
    err = np.degrees(np.array(err))
    assert np.all(np.isfinite(err))
    assert err.max() < 25.0  # swinging limbs lag their targets but never blow up
    assert err[-500:].max() <= 1.2 * err[500:1000].max()  # no growth over time
