"""The control-interval kernels (gaitpredict.kernels): the numpy formulations give the compiled
kernels' bits and errors on the inputs of a real walk; a walk, a group and the CLI give the same
results without the compiled module (GAITPREDICT_NO_NATIVE=1); the package builds without a C
compiler; the vector (AVX2) and plain builds agree."""

import os
import platform
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

import gaitpredict
from gaitpredict import kernels
from gaitpredict.policy.mlp import NumpyPolicy, shipped_policy
from gaitpredict.sim.simulator import Simulator

try:
    from gaitpredict import _native as native
except ImportError:
    native = None
needs_native = pytest.mark.skipif(native is None, reason="the compiled kernels are not built")
numpy_kernels = kernels.numpy_kernels
ROOT = Path(__file__).resolve().parents[1]


def same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype == np.float64 and a.shape == b.shape
    np.testing.assert_array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.fixture(scope="module")
def walk(library):
    """Two cycles of C0-1 with the shipped policy: each control interval's observation inputs and
    observation, and the run's sensor and state logs."""
    sim, policy, seen = Simulator(), shipped_policy(), []

    def recording(obs):
        ref_q, phase, ref_pelvis = sim.observation_inputs()
        seen.append((sim._qpos.copy(), sim._qvel.copy(), sim._pelvis_xmat.copy(), ref_q.copy(), phase,
                     ref_pelvis.copy(), obs.copy()))
        return policy(obs)

    r = sim.run(library[0], cycles=2, policy=recording)
    assert r.success and len(seen) > 60
    return sim, policy, seen, sim.sens_log[:r.steps].copy(), sim.state_log[:r.steps].copy()


@needs_native
def test_observation(walk):
    seen = walk[2]
    for qpos, qvel, xmat, ref_q, phase, ref_pelvis, _ in seen:
        for refp in (ref_pelvis, None):
            a, b = np.empty(85), np.empty(85)
            native.observation(qpos, qvel, xmat, ref_q, phase, refp, a)
            numpy_kernels.observation(qpos, qvel, xmat, ref_q, phase, refp, b)
            same_bits(a, b)
    # the batch version: state rows with qpos and qvel at offsets, the pelvis body 1 of each
    n, rng = len(seen), np.random.default_rng(0)
    state, xmat = rng.normal(size=(n, 70)), rng.normal(size=(n, 3, 9))
    state[:, 2:32], state[:, 35:64] = [s[0] for s in seen], [s[1] for s in seen]
    xmat[:, 1] = [s[2] for s in seen]
    args = (np.array([s[3] for s in seen]), np.array([s[4] for s in seen]), np.array([s[5] for s in seen]))
    a, b = np.empty((n, 85)), np.empty((n, 85))
    native.observation_rows(state, 2, 35, xmat, *args, a)
    numpy_kernels.observation_rows(state, 2, 35, xmat, *args, b)
    same_bits(a, b)
    same_bits(a[-1], seen[-1][6])  # what the run observed


def _mlp_both(policy: NumpyPolicy, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.empty((len(obs), policy._sizes[-1])), np.empty((len(obs), policy._sizes[-1]))
    for o, x, y in zip(obs, a, b):
        native.mlp(o, policy._mean, policy._std, policy._packed, policy._sizes, x)
        numpy_kernels.mlp(o, policy._mean, policy._std, policy._packed, policy._sizes, y)
    return a, b


@needs_native
def test_mlp(walk):
    policy, rng = walk[1], np.random.default_rng(1)
    far = policy.obs_mean + 50.0 * policy.obs_std * rng.normal(size=(40, 85))  # clipped, saturated tanh
    same_bits(*_mlp_both(policy, np.concatenate([[s[6] for s in walk[2]], far])))
    nan = policy.obs_mean.copy()
    nan[5] = np.nan
    assert all(np.isnan(a).all() for a in _mlp_both(policy, nan[None]))


@needs_native
@pytest.mark.parametrize("sizes", [(7, 33, 5, 70, 3), (9, 1, 4), (40, 300, 1)])
def test_mlp_any_layer_sizes(sizes):
    """Partial register blocks in C; layers of one output, whose sum numpy orders differently."""
    rng = np.random.default_rng(2)
    p = NumpyPolicy(rng.normal(size=sizes[0]), rng.uniform(0.5, 2, sizes[0]),
                    tuple(rng.normal(0, 1 / np.sqrt(a), (a, b)).astype(np.float32) for a, b in zip(sizes, sizes[1:])),
                    tuple(rng.normal(size=b).astype(np.float32) for b in sizes[1:]), {})
    same_bits(*_mlp_both(p, rng.normal(0, 3, (60, sizes[0]))))


@needs_native
def test_hermite(library):
    rng = np.random.default_rng(3)
    # on and between the table's points, negative and far unwrapped phases
    phase = np.concatenate([np.arange(-600, 8000) / 512, rng.uniform(-3.0, 16.0, 4000), [-1.0, -0.0, 15.0]])
    for cs, tx in ((library[0], 3), (library[5], 3), (library[5], -1)):
        y, dy = cs._table
        a, b = np.empty((len(phase), y.shape[1])), np.empty((len(phase), y.shape[1]))
        native.hermite(y, dy, phase, tx, cs.stride_length_m, a)
        numpy_kernels.hermite(y, dy, phase, tx, cs.stride_length_m, b)
        same_bits(a, b)


def _edited_blocks(sens, state, sub, nq):
    """Blocks of the walk's logs, each one as run and with an event of each kind the first pass
    flags (a fall sensor, a leg collision, NaN, an exploding speed, the pelvis low, time reset)."""
    edits = (lambda s, x: None, lambda s, x: s.__setitem__((7, 9), 1.0), lambda s, x: s.__setitem__((20, 14), 1.0),
             lambda s, x: x.__setitem__((2 * sub - 1, 12), np.nan), lambda s, x: x.__setitem__((sub - 1, 1 + nq + 4), 150.0),
             lambda s, x: x.__setitem__((3 * sub - 1, 2), 0.3), lambda s, x: x.__setitem__((30, 0), 0.0))
    for a in range(0, len(sens) - 4 * sub, 3 * sub):
        for edit in edits:
            s, x = sens[a:a + 4 * sub].copy(), state[a:a + 4 * sub].copy()
            edit(s, x)
            yield a, s, x


@needs_native
def test_first_pass(walk):
    sim, sens, state = walk[0], walk[3], walk[4]
    sub, nq, nv, dt, rng = sim.cfg.control_substeps, sim.model.nq, sim.model.nv, sim.dt, np.random.default_rng(4)
    found = set()
    for a, s, x in _edited_blocks(sens, state, sub, nq):
        feet = tuple(bool(f) for f in rng.integers(0, 2, 2))
        args = (s, x, sub, nq, nv, a * dt, dt, 20.0, *feet, 100.0, 0.55)
        got, expected = numpy_kernels.scan_block(*args), native.scan_block(*args)
        assert got == expected and type(got[0]) is bool and [type(v) for c in got[1] for v in c] == [int] * 3 * len(got[1])
        found.add((got[0], bool(got[1])))
        # the same blocks as one interval each of many simulations
        m = len(s) // sub
        times, contact = (a + sub * np.arange(m)) * dt, rng.integers(0, 2, (m, 2)).astype(np.uint8)
        args = (s.reshape(m, sub, -1), x.reshape(m, sub, -1), sub, nq, nv, times, contact, dt, 20.0, 100.0, 0.55)
        assert numpy_kernels.quiet_intervals(*args) == native.quiet_intervals(*args)
    assert found == {(False, False), (False, True), (True, False), (True, True)}  # every outcome met


_STATE, _XMAT, _REFS = np.zeros((4, 267)), np.zeros((4, 21, 9)), (np.zeros((4, 23)), np.zeros(4), np.zeros((4, 4)))
_SENS, _ROWS = np.zeros((32, 20)), np.zeros((32, 60))
_BAD_CALLS = {
    "observation size": ("observation", (np.zeros(30), np.zeros(29), np.zeros(9), np.zeros(22), 0.0, None, np.zeros(85))),
    "observation strided": ("observation", (np.zeros(30), np.zeros(29), np.zeros(9), np.zeros(23), 0.0, None,
                                            np.zeros(170)[::2])),
    "observation read-only": ("observation", (np.zeros(30), np.zeros(29), np.zeros(9), np.zeros(23), 0.0, None,
                                              np.broadcast_to(np.zeros(1), (85,)))),
    "observation float32": ("observation", (np.zeros(30, np.float32), np.zeros(29), np.zeros(9), np.zeros(23), 0.0,
                                            None, np.zeros(85))),
    "rows mismatch": ("observation_rows", (np.zeros((4, 40)), 1, 31, _XMAT, *_REFS, np.zeros((4, 85)))),
    "rows xmat": ("observation_rows", (_STATE, 1, 31, _XMAT[:3], *_REFS, np.zeros((4, 85)))),
    "rows ref_q": ("observation_rows", (_STATE, 1, 31, _XMAT, np.zeros((3, 23)), *_REFS[1:], np.zeros((4, 85)))),
    "mlp obs": ("mlp", (np.zeros(84), np.zeros(85), np.ones(85), np.zeros(86 * 23, np.float32), (85, 23), np.zeros(23))),
    "mlp params": ("mlp", (np.zeros(85), np.zeros(85), np.ones(85), np.zeros(86 * 23), (85, 23), np.zeros(23))),
    "mlp sizes": ("mlp", (np.zeros(85), np.zeros(85), np.ones(85), np.zeros(1, np.float32), (85,), np.zeros(23))),
    "hermite out": ("hermite", (np.zeros((5, 3)), np.zeros((5, 3)), np.zeros(4), -1, 1.0, np.zeros((4, 2)))),
    "hermite table": ("hermite", (np.zeros(15), np.zeros(15), np.zeros(4), -1, 1.0, np.zeros(60))),
    "scan partial": ("scan_block", (_SENS[:20], _ROWS[:20], 16, 30, 29, 0.0, 0.002, 20.0, True, True, 100.0, 0.55)),
    "scan list": ("scan_block", (_SENS.tolist(), _ROWS, 16, 30, 29, 0.0, 0.002, 20.0, True, True, 100.0, 0.55)),
    "quiet shape": ("quiet_intervals", (_SENS.reshape(2, 16, 20)[:, :8].copy(), _ROWS.reshape(2, 16, 60)[:, :8].copy(),
                                        16, 30, 29, np.zeros(2), np.ones((2, 2), np.uint8), 0.002, 20.0, 100.0, 0.55)),
    "quiet contact": ("quiet_intervals", (_SENS.reshape(2, 16, 20), _ROWS.reshape(2, 16, 60), 16, 30, 29, np.zeros(2),
                                          np.ones((2, 2), bool), 0.002, 20.0, 100.0, 0.55)),
}


@needs_native
@pytest.mark.parametrize("case", _BAD_CALLS)
def test_bad_arguments_raise_the_same_errors(case):
    name, args = _BAD_CALLS[case]
    errors = []
    for module in (native, numpy_kernels):
        with pytest.raises((TypeError, ValueError)) as info:
            getattr(module, name)(*args)
        errors.append((info.type, str(info.value)))
    assert errors[0] == errors[1]


def _python(code: str, *, compiled: bool, cwd: Path) -> str:
    """Run ``code`` in a fresh interpreter on this checkout, with or without the compiled kernels."""
    env = {k: v for k, v in os.environ.items() if k != "GAITPREDICT_NO_NATIVE"}
    if not compiled:
        env["GAITPREDICT_NO_NATIVE"] = "1"
    env["PYTHONPATH"] = os.pathsep.join([str(Path(gaitpredict.__file__).parents[1]), env.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


_WALKS = """
import numpy as np
from gaitpredict import kernels
from gaitpredict.curves.curveset import default_library
from gaitpredict.policy.mlp import shipped_policy
from gaitpredict.sim.config import SimConfig
from gaitpredict.sim.group import SimulatorGroup
from gaitpredict.sim.simulator import Simulator

print("compiled" if kernels.compiled else "numpy")
library, policy = default_library(), shipped_policy()
Simulator().run(library[0], cycles=4, policy=policy).save("walk.npz")
group = SimulatorGroup(SimConfig(), 2)
sims = group.members  # a group: all rows observed and first-passed in one call each
for sim, cs in zip(sims, library[:2]):
    sim.start(cs, max_seconds=1.5)
obs = np.empty((2, sims[0].obs_size))
while not any(s.exhausted or s.failure for s in sims):
    group.observe(obs)
    group.advance(0.5 * np.clip([policy(o) for o in obs], -1, 1))
for i, sim in enumerate(sims):
    sim.rollout().save(f"group{i}.npz")
"""


@needs_native
def test_walks_are_the_same_without_compiled_kernels(tmp_path):
    """C0-1 walked four cycles by the shipped policy, and a group of two: the same rollouts, to the
    bit, with the numpy kernels as with the compiled ones."""
    from gaitpredict.sim.rollout import Rollout

    runs = {}
    for kind in ("compiled", "numpy"):
        (tmp_path / kind).mkdir()
        assert _python(_WALKS, compiled=kind == "compiled", cwd=tmp_path / kind).split() == [kind]
        runs[kind] = [Rollout.load(tmp_path / kind / f) for f in ("walk.npz", "group0.npz", "group1.npz")]
    assert runs["compiled"][0].success and runs["compiled"][0].cycles_completed == 4
    for a, b in zip(runs["compiled"], runs["numpy"]):
        same_bits(a.qpos, b.qpos)
        same_bits(a.grf_n, b.grf_n)
        assert a.heel_strikes_s == b.heel_strikes_s and (a.failure, a.failure_time_s) == (b.failure, b.failure_time_s)
        assert a.summary() == b.summary()


def _boxes_on_a_floor(memory: str):
    """Ten free boxes falling onto a plane and two motor-driven pendulums, in an arena of
    ``memory``, and their MjData."""
    import mujoco

    boxes = "".join(f'<body pos="{i * 0.05} 0 .03"><freejoint/><geom type="box" size=".02 .02 .02"/></body>'
                    for i in range(10))
    arms = "".join(f'<body pos="{i} 1 1"><joint name="j{i}"/><geom type="capsule" fromto="0 0 0 .3 0 0" size=".02"/>'
                   f'</body>' for i in range(2))
    m = mujoco.MjModel.from_xml_string(
        f'<mujoco><size memory="{memory}"/><worldbody><geom type="plane" size="5 5 .1"/>{boxes}{arms}</worldbody>'
        '<actuator><motor joint="j0"/><motor joint="j1"/></actuator></mujoco>')
    d = mujoco.MjData(m)
    d.qvel[2] = -0.5
    return m, d


@needs_native
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the stepper binds libmujoco.so (Linux)")
def test_the_stepper_binds_where_the_extension_is_built():
    assert kernels.step_interval is not None and Simulator().physics.stepper is not None


@pytest.mark.skipif(kernels.step_interval is None, reason="the compiled stepper is not built or bound")
@pytest.mark.parametrize("ramp", [False, True])
def test_compiled_stepping_is_mj_step_and_returns_mujoco_errors(ramp):
    """The compiled interval stepper gives the bits of ``Simulator.controls``' targets (ramped or
    held) and mj_step in a loop, and holds the new correction; a correction that is not finite
    steps nothing; a MuJoCo error inside it (an arena too small for the contacts) comes back as a
    RuntimeError with MuJoCo's message and the process goes on; logs of the wrong size are refused."""
    import mujoco

    full, sub = int(mujoco.mjtState.mjSTATE_FULLPHYSICS), 40
    m, d = _boxes_on_a_floor("1M")
    ref = mujoco.MjData(m)
    mujoco.mj_copyData(ref, m, d)
    nx, rng = mujoco.mj_stateSize(m, full), np.random.default_rng(0)
    targets, correction, held = rng.normal(size=(sub, 2)), rng.normal(size=2), rng.normal(size=2)
    rest = (sub - 1 - np.arange(sub)) / sub if ramp else None
    expected_ctrl = targets + correction
    if ramp:
        expected_ctrl += rest[:, None] * (held - correction)
    state, sens, held_before = np.empty((sub, nx)), np.empty((sub, 0)), held.copy()
    args = (m._address, d._address, d.ctrl, d.sensordata)
    assert kernels.step_interval(*args, targets, correction, held, rest, state, sens, full) is True
    expected = np.empty(nx)
    for row, c in zip(state, expected_ctrl):
        ref.ctrl[:] = c
        mujoco.mj_step(m, ref)
        mujoco.mj_getState(m, ref, expected, full)
        same_bits(row, expected)
    assert ref.ncon > 0
    same_bits(held, correction if ramp else held_before)
    before = state.copy()
    assert kernels.step_interval(*args, targets, np.array([np.nan, 0.0]), held, rest, state, sens, full) is False
    same_bits(state, before)
    with pytest.raises(ValueError, match="whole steps"):
        kernels.step_interval(*args, targets, correction, held, rest, np.empty(nx + 1), sens, full)
    small, ds = _boxes_on_a_floor("16K")
    with pytest.raises(RuntimeError, match="MuJoCo: mj_stackAlloc: out of memory"):
        kernels.step_interval(small._address, ds._address, ds.ctrl, ds.sensordata, targets, correction, held, rest,
                              state, sens, full)
    mujoco.mj_resetData(m, d)
    assert kernels.step_interval(*args, targets[:1], correction, held, rest[:1] if ramp else None, state[:1],
                                 sens[:1], full)


def test_cli_without_compiled_kernels(tmp_path):
    out = _python("from gaitpredict.cli import main; raise SystemExit(main(['curves', 'presets']))", compiled=False,
                  cwd=tmp_path)
    assert "stiff_knee: 48 parameters" in out


def _build(tmp_path: Path, **env) -> subprocess.CompletedProcess:
    """``setup.py build_ext`` of this checkout into ``tmp_path`` with ``env`` added."""
    return subprocess.run([sys.executable, "setup.py", "build_ext", "--build-lib", str(tmp_path / "lib"),
                           "--build-temp", str(tmp_path / "tmp")], cwd=ROOT, env={**os.environ, **env},
                          capture_output=True, text=True, timeout=300)


def test_builds_without_a_compiler(tmp_path):
    done = _build(tmp_path, CC=str(tmp_path / "no-such-cc"))
    assert done.returncode == 0, done.stderr
    warnings = [line for line in (done.stdout + done.stderr).splitlines() if "warning" in line.lower()]
    assert len(warnings) == 1 and 'extension "gaitpredict._native" failed' in warnings[0]
    assert not list((tmp_path / "lib").rglob("_native*"))


@pytest.mark.skipif(not (shutil.which((sysconfig.get_config_var("CC") or "?").split()[0]) and platform.machine() == "x86_64"
                         and sys.platform == "linux"), reason="the vector build is GCC on x86-64 Linux")
@needs_native
def test_vector_and_plain_builds_agree(tmp_path, walk):
    """The MLP's loops built for AVX2 and plain x86-64 (picked at load time) against a build of the
    plain loops only (-DGAITPREDICT_PLAIN), on the walk's observations."""
    import importlib.util

    done = _build(tmp_path, CFLAGS=os.environ.get("CFLAGS", "") + " -DGAITPREDICT_PLAIN")
    assert done.returncode == 0, done.stderr
    path, = (tmp_path / "lib").rglob("_native*")
    spec = importlib.util.spec_from_file_location("gaitpredict._native", path)
    plain = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plain)
    policy, rng = walk[1], np.random.default_rng(5)
    obs = np.concatenate([[s[6] for s in walk[2]], policy.obs_mean + 50.0 * policy.obs_std * rng.normal(size=(40, 85))])
    a, b = np.empty((len(obs), 23)), np.empty((len(obs), 23))
    for o, x, y in zip(obs, a, b):
        native.mlp(o, policy._mean, policy._std, policy._packed, policy._sizes, x)
        plain.mlp(o, policy._mean, policy._std, policy._packed, policy._sizes, y)
    same_bits(a, b)
