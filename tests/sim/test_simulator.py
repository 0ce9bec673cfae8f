import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.curves.modification import CoordinateBounds, ModificationSpace
from gaitpredict.sim.simulator import GaitEvents, Rollout, SimConfig, Simulator


@pytest.fixture(scope="module")
def sim():
    return Simulator()


def test_bit_identical_runs(library):
    a = Simulator().run(library[1], cycles=2, policy=lambda o: 0.1 * np.tanh(o[:23]))
    b = Simulator().run(library[1], cycles=2, policy=lambda o: 0.1 * np.tanh(o[:23]))
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.grf_vertical_n, b.grf_vertical_n)
    assert a.summary() == b.summary()


def test_fall_detected(sim, library):
    collapse = np.zeros(23)  # knees bent, hips extended: the skeleton sits down
    for side in "rl":
        collapse[C.ACTUATED.index(f"knee_angle_{side}")] = -1.0
        collapse[C.ACTUATED.index(f"hip_flexion_{side}")] = -1.0
    r = sim.run(library[0], policy=lambda o: collapse)
    assert r.failure == "fall" and 0 < r.failure_time_s < 3.0
    low = Simulator(SimConfig(min_pelvis_height_m=0.95)).run(library[0])  # the pelvis-height rule
    assert low.failure == "fall" and low.failure_time_s < 0.1


def test_leg_collision_detected(sim, library):
    space = ModificationSpace((CoordinateBounds("hip_adduction_r", -30, 30),
                               CoordinateBounds("hip_adduction_l", -30, 30)))
    r = sim.run(space.apply(library[0], np.full(16, 18.0)))
    assert r.failure == "leg_collision" and r.failure_time_s < 0.5


def test_divergence_is_a_failure_not_an_exception(library):
    r = Simulator().run(library[0], policy=lambda o: np.full(23, np.nan))
    assert r.failure == "diverged"
    r = Simulator(SimConfig(max_speed=0.5)).run(library[0])
    assert r.failure == "diverged" and r.failure_time_s < 0.1


def test_gait_events_from_sensor_rows():
    cfg = SimConfig()
    dt = 0.002
    ev = GaitEvents(cfg, dt, 0.0)
    rows = np.zeros((896, 15))
    t = (np.arange(896) + 1) * dt
    right_on = (t % 1.0) < 0.6  # stance 60 %, strike at every whole second
    left_on = ((t + 0.5) % 1.0) < 0.6
    rows[:, 2] = -700.0 * right_on
    rows[:, 6] = -700.0 * left_on
    for k in range(0, 896, 16):
        failure, _ = ev.update(rows[k:k + 16], k, _FakeData(), np.ones(30))
        assert failure == ""
    assert ev.heel_strikes_s["r"] == pytest.approx([1.0], abs=dt)
    assert ev.heel_strikes_s["l"] == pytest.approx([0.5, 1.5], abs=dt)
    assert ev.cycles_completed == 1
    rows2 = np.zeros((16, 15))
    rows2[5, 14] = 1  # legs touching
    assert ev.update(rows2, 896, _FakeData(), np.ones(30)) == ("leg_collision", pytest.approx(902 * dt))


class _Warning:
    number = 0


class _FakeData:
    qvel = np.zeros(29)
    warning = {k: _Warning() for k in range(8)}


def test_rollout_roundtrip_and_cycles(tmp_path, sim, library):
    r = sim.run(library[0], cycles=1)
    r.save(tmp_path / "r.npz")
    back = Rollout.load(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.qpos, r.qpos)
    assert back.summary() == r.summary()
