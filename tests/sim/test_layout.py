"""The layouts: the sensor columns agree with the model's sensors found by name, and every observation
slice of both kernel builds holds its definition, at the offsets the compiled kernels are given."""

import math

import mujoco
import numpy as np
import pytest

from gaitpredict import kernels
from gaitpredict.model import skeleton
from gaitpredict.model.skeleton import BodyChanges
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.sim import layout
from gaitpredict.sim.simulator import Simulator


def test_sensor_columns_match_the_sensors_by_name():
    for changes in (BodyChanges(), BodyChanges(soles_m=(0.0, 0.02), masses=(("tibia_r", 2.0, None),))):
        m = skeleton.load_model(skeleton.ModelConfig(), changes)
        for side in "rl":
            s = m.sensor(f"grf_{side}")
            assert (s.adr[0], s.dim[0]) == (layout.SENS_GRF[side], 4)  # found, fx, fy, fz
            assert layout.SENS_VERTICAL["rl".index(side)] == s.adr[0] + 2
            assert layout.SENS_FORCE["rl".index(side)] == [s.adr[0] + 1, s.adr[0] + 2, s.adr[0] + 3]
        fall = [m.sensor(f"fall_{b}").adr[0] for b in ("pelvis", "femur_r", "tibia_r", "femur_l", "tibia_l", "upper")]
        assert fall == list(range(layout.SENS_FALL.start, layout.SENS_FALL.stop)) and fall[0] == layout.SENS_FALL_START
        assert m.sensor("legs").adr[0] == layout.SENS_LEGS


# -- the observation: every named slice holds what its name says, in both kernel builds ---------------

try:
    from gaitpredict import _native as native
except ImportError:
    native = None
BUILDS = [kernels.numpy_kernels] + ([native] if native is not None else [])


@pytest.fixture(scope="module")
def walking(library):
    """A simulator 0.3 s into C0-1 with the shipped policy, with the observation's inputs now."""
    sim, policy = Simulator(), shipped_policy()
    sim.start(library[0], start_phase=0.2, max_seconds=1.0)
    for _ in range(15):
        sim.advance(sim.cfg.max_correction_rad * np.clip(policy(sim.observe()), -1, 1))
    assert not sim.failure
    return sim, sim.observation_inputs()


def _expected(sim, ref_q, phase, ref_pelvis) -> dict:
    """Each observation part computed from its definition, from the state alone."""
    qpos, qvel = sim.data.qpos, sim.data.qvel
    R = sim.data.xmat[1].reshape(3, 3)  # the pelvis's orientation in the last step (columns: its axes)
    now = np.empty(9)
    mujoco.mju_quat2Mat(now, qpos[3:7])  # ... and now: the heading is the forward axis on the floor now
    yaw = math.atan2(-now[6], now[0])
    to_heading = np.array([[math.cos(yaw), 0, -math.sin(yaw)], [0, 1, 0], [math.sin(yaw), 0, math.cos(yaw)]])
    up = to_heading @ R[:, 1]
    return {"joint_angles": qpos[7:], "joint_speeds": 0.1 * qvel[6:], "target_error": ref_q - qpos[7:],
            "pelvis_height": [qpos[1]], "pelvis_up": up, "pelvis_velocity": to_heading @ qvel[0:3],
            "pelvis_angular_velocity": 0.2 * R @ qvel[3:6],
            "phase": [math.sin(2 * math.pi * phase), math.cos(2 * math.pi * phase)],
            "pelvis_up_error": ref_pelvis[0:3] - up, "pelvis_height_error": [ref_pelvis[3] - qpos[1]]}


@pytest.mark.parametrize("build", BUILDS, ids=lambda b: "compiled" if b is native else "numpy")
def test_every_observation_slice_holds_its_definition(walking, build):
    sim, (ref_q, phase, ref_pelvis) = walking
    o = np.full(layout.OBS_SIZE, np.nan)
    build.observation(sim.data.qpos, sim.data.qvel, sim.data.xmat[1], ref_q, phase, ref_pelvis, o)
    expected = _expected(sim, ref_q, phase, ref_pelvis)
    assert list(expected) == list(layout.OBSERVATION)
    for name, part in layout.OBSERVATION.items():
        np.testing.assert_allclose(o[part], expected[name], rtol=0, atol=1e-12, err_msg=name)
    assert np.abs(o[layout.OBSERVATION["pelvis_up"]]).max() > 0.5 and np.abs(o[layout.OBSERVATION["joint_speeds"]]).max() > 0


@pytest.mark.skipif(native is None, reason="the compiled kernels are not built")
def test_the_compiled_kernels_compute_at_the_offsets_they_are_given(walking):
    sim, (ref_q, phase, ref_pelvis) = walking
    assert native.layout() == layout.KERNEL_LAYOUT
    standard = np.empty(layout.OBS_SIZE)
    native.observation(sim.data.qpos, sim.data.qvel, sim.data.xmat[1], ref_q, phase, ref_pelvis, standard)
    # the parts in reverse order in an observation of 90, 5 values left unwritten at the front
    widths = [w for _, w in layout.OBSERVATION_PARTS]
    starts, at = [], 90
    for w in widths:
        at -= w
        starts.append(at)
    moved = (*starts, 90, *layout.KERNEL_LAYOUT[len(widths) + 1:])
    try:
        with pytest.raises(ValueError, match="does not fit"):
            native.configure((*starts[:-1], 85, 80, *layout.KERNEL_LAYOUT[len(widths) + 1:]))
        assert native.layout() == layout.KERNEL_LAYOUT  # a rejected layout changes nothing
        native.configure(moved)
        o = np.full(90, -7.0)
        native.observation(sim.data.qpos, sim.data.qvel, sim.data.xmat[1], ref_q, phase, ref_pelvis, o)
    finally:
        native.configure(layout.KERNEL_LAYOUT)
    for (name, w), start in zip(layout.OBSERVATION_PARTS, starts):
        np.testing.assert_array_equal(o[start:start + w], standard[layout.OBSERVATION[name]], err_msg=name)
    assert (o[:5] == -7.0).all()


def test_a_model_with_its_sensors_elsewhere_is_refused():
    m = skeleton.load_model(skeleton.ModelConfig())
    layout.check_sensors(m)
    shifted = m.sensor_adr.copy()
    m.sensor_adr[m.sensor("legs").id] += 1
    with pytest.raises(ValueError, match="not in the simulator's layout"):
        layout.check_sensors(m)
    m.sensor_adr[:] = shifted
