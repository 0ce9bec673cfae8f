import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.curves.modification import CoordinateBounds, ModificationSpace
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.events import GaitEvents
from gaitpredict.sim.rollout import Rollout
from gaitpredict.sim.simulator import Simulator
from tests.conftest import assert_same_fields


@pytest.fixture(scope="module")
def sim():
    return Simulator()


def test_bit_identical_runs(library):
    def policy(o):
        return 0.1 * np.tanh(o[:23])

    a = Simulator().run(library[1], cycles=2, policy=policy)
    reused = Simulator()
    reused.run(library[1], cycles=2, policy=policy, start_phase=0.3)  # a run before it, on the same arrays
    for b in (Simulator().run(library[1], cycles=2, policy=policy), reused.run(library[1], cycles=2, policy=policy)):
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


def _state_rows(first: int, n: int, dt: float) -> np.ndarray:
    """Full physics state rows (time, qpos 30, qvel 29) of a pelvis held 1 m up."""
    rows = np.zeros((n, 60))
    rows[:, 0] = (first + 1 + np.arange(n)) * dt
    rows[:, 2] = 1.0
    return rows


def test_gait_events_from_sensor_rows():
    cfg = SimConfig()
    dt = 0.002
    ev = GaitEvents(cfg, dt, 0.0, 30, 29)
    rows = np.zeros((896, 15))
    t = (np.arange(896) + 1) * dt
    right_on = (t % 1.0) < 0.6  # stance 60 %, strike at every whole second
    left_on = ((t + 0.5) % 1.0) < 0.6
    rows[:, 2] = -700.0 * right_on
    rows[:, 6] = -700.0 * left_on
    for k in range(0, 896, 64):  # four 16-step intervals per scan
        failure, _, _ = ev.scan(rows[k:k + 64], _state_rows(k, 64, dt), k, 16, 1.0)
        assert failure == ""
    assert ev.heel_strikes_s["r"] == pytest.approx([1.0], abs=dt)
    assert ev.heel_strikes_s["l"] == pytest.approx([0.5, 1.5], abs=dt)
    assert ev.cycles_completed == 1
    rows2 = np.zeros((32, 15))
    rows2[21, 14] = 1  # legs touching in the second interval
    assert ev.scan(rows2, _state_rows(896, 32, dt), 896, 16, 1.0) == ("leg_collision", pytest.approx(918 * dt), 1)
    state = _state_rows(928, 32, dt)
    state[20:, 0] = dt * np.arange(1, 13)  # MuJoCo reset the state (bad accelerations): time went back
    assert ev.scan(np.zeros((32, 15)), state, 928, 16, 1.0) == ("diverged", pytest.approx(960 * dt), 1)
    state = _state_rows(960, 32, dt)
    state[31, 2] = 0.3  # pelvis on the floor at the end of the second interval
    assert ev.scan(np.zeros((32, 15)), state, 960, 16, 1.0) == ("fall", pytest.approx(992 * dt), 1)


def _event_cases(library):
    """(curves, policy, start phase) of runs that walk, fall and collide."""
    from gaitpredict.curves.modification import stiff_knee

    space = stiff_knee()
    lo, hi = space.bounds()
    rng = np.random.default_rng(5)
    cases = [(library[0], None, 0.0), (library[1], lambda o: 0.1 * np.tanh(o[:23]), 0.4)]
    cases += [(space.apply(library[2], rng.uniform(lo, hi) * 0.3), lambda o: -0.3 * np.tanh(o[46:69]), 0.0)]
    collapse = np.zeros(23)
    for name in ("knee_angle_r", "knee_angle_l", "hip_flexion_r", "hip_flexion_l"):
        collapse[C.ACTUATED.index(name)] = -1.0
    return cases + [(library[0], lambda o: collapse, 0.0), (library[3], shipped_policy(), 0.2)]  # a fall; 3 cycles


def test_scan_interval_does_not_change_the_outcome(library):
    """Scanning gait events every interval or every few intervals gives the same runs."""
    outcomes = set()
    for curves, policy, phase in _event_cases(library):
        runs = [Simulator(SimConfig(scan_intervals=k)).run(curves, policy=policy, start_phase=phase, cycles=3)
                for k in (1, 3, 8)]
        for r in runs[1:]:
            assert r.summary() == runs[0].summary()
            np.testing.assert_array_equal(r.qpos, runs[0].qpos)
        outcomes.add(runs[0].failure)
    assert outcomes == {"", "fall", "leg_collision"}


def test_first_pass_skips_only_blocks_without_failures(library, monkeypatch):
    """The compiled first pass lets the scan skip the failure analysis of blocks where none can
    be: analysing every block in full gives the same runs, heel strikes included."""
    from gaitpredict import kernels

    def runs():
        return [Simulator(SimConfig(scan_intervals=1)).run(c, policy=p, start_phase=ph, cycles=3)
                for c, p, ph in _event_cases(library)]

    quick = runs()
    scan_block = kernels.scan_block

    def always_full(*args):
        return True, scan_block(*args)[1]

    monkeypatch.setattr(kernels, "scan_block", always_full)
    for a, b in zip(quick, runs()):
        assert a.summary() == b.summary() and a.heel_strikes_s == b.heel_strikes_s


def test_first_pass_flags_every_event():
    from gaitpredict import kernels

    sim = Simulator()
    nq, nv, sub, dt = sim.model.nq, sim.model.nv, 16, sim.dt
    sens = np.zeros((2 * sub, sim.model.nsensordata))
    state = np.zeros((2 * sub, sim.nstate))
    state[:, 0] = (100 + 1 + np.arange(2 * sub)) * dt  # time after each step, from step 100
    state[:, 2] = 0.9  # pelvis height
    sens[:, [2, 6]] = -500.0  # both feet loaded

    def first_pass(sens=sens, state=state, feet=(True, True)):
        return kernels.scan_block(sens, state, sub, nq, nv, 100 * dt, dt, 20.0, *feet, 100.0, 0.55)

    assert first_pass() == (False, [])
    assert first_pass(feet=(True, False)) == (False, [(0, 1, True)])  # the left foot lands at once
    lift = sens.copy()
    lift[5:9, 6] = -5.0  # the left foot off the ground for four steps
    assert first_pass(lift) == (False, [(5, 1, False), (9, 1, True)])
    for edit in (lambda s, x: s.__setitem__((7, 9), 1.0),  # a fall sensor
                 lambda s, x: s.__setitem__((7, 14), 1.0),  # the leg-collision sensor
                 lambda s, x: x.__setitem__((2 * sub - 1, 1 + 10), np.nan),  # NaN at an interval's end
                 lambda s, x: x.__setitem__((sub - 1, 1 + nq + 3), 150.0),  # exploding speed
                 lambda s, x: x.__setitem__((sub - 1, 2), 0.5),  # pelvis too low
                 lambda s, x: x.__setitem__((20, 0), 0.0)):  # MuJoCo reset the time
        s, x = sens.copy(), state.copy()
        edit(s, x)
        assert first_pass(s, x) == (True, [])
    with pytest.raises(ValueError, match="whole intervals"):
        kernels.scan_block(sens[:20], state[:20], sub, nq, nv, 0.0, dt, 20.0, True, True, 100.0, 0.55)


def test_quiet_intervals_agree_with_the_first_pass():
    """The group version of the first pass: an interval is quiet exactly when the first pass finds
    no contact change and nothing else, each simulation with its own feet and start time."""
    from gaitpredict import kernels

    sim = Simulator()
    nq, nv, sub, dt = sim.model.nq, sim.model.nv, 16, sim.dt
    rng = np.random.default_rng(0)
    sens, state, firsts, feet = [], [], [], []
    for i in range(48):
        first = 100 + 16 * i
        se = np.zeros((sub, sim.model.nsensordata))
        se[:, [2, 6]] = -500.0  # both feet loaded
        x = np.zeros((sub, sim.nstate))
        x[:, 0] = (first + 1 + np.arange(sub)) * dt
        x[:, 2] = 0.9
        kind = i % 6
        if kind == 1:
            se[rng.integers(sub):, 6] = -5.0  # the left foot lifts
        elif kind == 2:
            se[rng.integers(sub), 8 + rng.integers(7)] = 1.0  # a fall or collision sensor
        elif kind == 3:
            x[-1, 1 + nq + rng.integers(nv)] = 500.0  # an exploding speed
        elif kind == 5:
            x[rng.integers(sub):, 0] = 0.0  # MuJoCo reset the state: time went back
        contact = (True, bool(rng.integers(2))) if kind == 4 else (True, True)
        sens.append(se), state.append(x), firsts.append(first * dt), feet.append(contact)
        expected = kernels.scan_block(se, x, sub, nq, nv, first * dt, dt, 20.0, *contact, 100.0, 0.55) == (False, [])
        got = kernels.quiet_intervals(se[None], x[None], sub, nq, nv, np.array([first * dt]),
                                      np.array([contact], np.uint8), dt, 20.0, 100.0, 0.55)
        assert got == [expected]
    many = kernels.quiet_intervals(np.array(sens), np.array(state), sub, nq, nv, np.array(firsts),
                                   np.array(feet, np.uint8), dt, 20.0, 100.0, 0.55)
    assert many == [(i % 6 == 0) or (i % 6 == 4 and feet[i][1]) for i in range(48)]
    with pytest.raises(ValueError, match="one interval per simulation"):
        kernels.quiet_intervals(np.array(sens)[:, :8].copy(), np.array(state)[:, :8].copy(), sub, nq, nv, np.array(firsts),
                                np.array(feet, np.uint8), dt, 20.0, 100.0, 0.55)


@pytest.mark.parametrize("start_phase", [0.0, 0.3])
def test_rollout_roundtrip_and_cycles(tmp_path, sim, library, start_phase):

    r = sim.run(library[0], cycles=2, policy=shipped_policy(), start_phase=start_phase)
    assert r.success and r.cycles_completed == 2
    r.save(tmp_path / "r.npz")
    back = Rollout.load(tmp_path / "r.npz")
    assert_same_fields(back, r)  # every field, with its type
    assert back.cycle_bounds() == r.cycle_bounds()
    assert back.summary() == r.summary()

    # the cycles, the heel strikes and the forces agree with one another
    dt, threshold = back.dt_s, SimConfig().contact_threshold_n
    bounds = back.cycle_bounds()
    assert len(bounds) == back.cycles_completed
    hs = {side: np.array(back.heel_strikes_s[side]) for side in "rl"}
    for t in hs.values():
        assert np.all(np.diff(t) > 0) and np.all((t > 0) & (t <= back.steps * dt + 1e-12))
    events = sorted([(t, "r") for t in hs["r"]] + [(t, "l") for t in hs["l"]])
    assert all(a[1] != b[1] for a, b in zip(events, events[1:]))  # right and left strikes alternate
    strike_steps = [int(round(t / dt)) - 1 for t in hs["r"]]
    for i in strike_steps:  # a right heel strike is the step the right foot becomes loaded
        assert back.grf_vertical_n[i, 0] > threshold >= back.grf_vertical_n[i - 1, 0]
    starts = [a for a, _ in bounds]
    ends = [b for _, b in bounds]
    assert starts[1:] == ends[:-1]  # one cycle ends where the next begins
    assert ends == strike_steps[-len(ends):]  # every cycle ends at a right heel strike
    if start_phase == 0.0:  # the walk starts at a right heel strike: cycle 1 starts at step 0
        assert starts[0] == 0 and len(strike_steps) == back.cycles_completed
    else:  # the first strike only starts cycle 1
        assert starts[0] == strike_steps[0] and len(strike_steps) == back.cycles_completed + 1
    durations = np.diff([starts[0], *ends]) * dt
    np.testing.assert_allclose(durations, back.period_s, rtol=0.15)
    assert back.steps >= ends[-1] + 1
    assert len(back.peak_knee_flexion_deg()) == back.cycles_completed


def test_pelvis_up_heading_closed_form():
    from scipy.spatial.transform import Rotation

    from gaitpredict.sim.reference import pelvis_up_heading

    euler = np.random.default_rng(0).uniform(-0.6, 0.6, (200, 3))
    R = Rotation.from_euler("ZXY", euler).as_matrix()
    yaw = np.arctan2(-R[:, 2, 0], R[:, 0, 0])
    c, s, up = np.cos(yaw), np.sin(yaw), R[:, :, 1]
    expected = np.stack([c * up[:, 0] - s * up[:, 2], up[:, 1], s * up[:, 0] + c * up[:, 2]], axis=1)
    np.testing.assert_allclose(pelvis_up_heading(euler), expected, atol=1e-12)


def test_corrections_ramp_over_their_interval(library):
    """With ``correction_ramp`` the servo targets move linearly from the last interval's correction
    to the new one, reaching it at the interval's last step; a new run starts from none. Held, the
    new correction applies from the first step."""
    sub = SimConfig().control_substeps
    first, second = np.full(23, 0.2), np.linspace(-0.3, 0.3, 23)
    share = (np.arange(sub) + 1)[:, None] / sub
    out = np.empty((sub, 23))
    ramped = Simulator()
    for _ in range(2):  # the second start forgets the first run's corrections
        ramped.start(library[0], max_seconds=1.0)
        ramped.controls(first, out)
        np.testing.assert_allclose(out - ramped.targets[:sub], share * first, atol=1e-15)
        ramped.controls(second, out)
        np.testing.assert_allclose(out - ramped.targets[:sub], first + share * (second - first), atol=1e-15)
    held = Simulator(SimConfig(correction_ramp=False))
    held.start(library[0], max_seconds=1.0)
    for c in (first, second):
        held.controls(c, out)
        np.testing.assert_allclose(out - held.targets[:sub], np.broadcast_to(c, out.shape), atol=1e-15)
    # no correction: the two holds step the same physics
    a = Simulator().run(library[0], cycles=1)
    b = Simulator(SimConfig(correction_ramp=False)).run(library[0], cycles=1)
    np.testing.assert_array_equal(a.qpos, b.qpos)


def test_heading_feedback_turns_the_hips_against_the_turn(library):
    """With ``steer_gain`` each interval's hip rotation targets move by the gain times the change of
    the walking direction since the start, right and left in opposite senses, nothing else moves;
    at the start (no turn yet) and with no gain, the targets are the reference's."""
    from gaitpredict.sim.rollout import heading_yaw

    sub, gain = SimConfig().control_substeps, 0.8
    out = np.empty((sub, 23))
    steered = Simulator(SimConfig(steer_gain=gain, correction_ramp=False))
    steered.start(library[0], max_seconds=1.0)
    steered.controls(np.zeros(23), out)
    np.testing.assert_array_equal(out, steered.targets[:sub])
    start = steered._qpos.copy()
    a = 0.1  # turn the pelvis about the vertical (y) axis: q = (cos a/2, 0, sin a/2, 0) * q0
    w0, x0, y0, z0 = start[3:7]
    c, s = np.cos(a / 2), np.sin(a / 2)
    steered._qpos[3:7] = (c * w0 - s * y0, c * x0 + s * z0, c * y0 + s * w0, c * z0 - s * x0)
    turn = float(heading_yaw(steered._qpos[None, :])[0] - heading_yaw(start[None, :])[0])
    assert abs(abs(turn) - a) < 0.02
    steered.controls(np.zeros(23), out)
    moved = out - steered.targets[:sub]
    r, left = C.ACTUATED.index("hip_rotation_r"), C.ACTUATED.index("hip_rotation_l")
    np.testing.assert_allclose(moved[:, r], -gain * turn, atol=1e-12)
    np.testing.assert_allclose(moved[:, left], gain * turn, atol=1e-12)
    assert not np.delete(moved, [r, left], axis=1).any()
    plain = Simulator(SimConfig(correction_ramp=False))
    plain.start(library[0], max_seconds=1.0)
    plain._qpos[3:7] = steered._qpos[3:7]
    plain.controls(np.zeros(23), out)
    np.testing.assert_array_equal(out, plain.targets[:sub])
