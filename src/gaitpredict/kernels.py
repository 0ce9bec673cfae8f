"""The control interval's kernels: the policy's observation, its MLP, the curve-table
interpolation of the targets and the first pass over a block of gait events; and, compiled only,
the interval's physics steps (``step_interval``; without it ``mujoco.rollout`` steps, the same bits).

Compiled (``gaitpredict._native``, src/gaitpredict/_native.c) when the extension was built and
``GAITPREDICT_NO_NATIVE`` is not ``1`` when this module is imported; numpy otherwise. The numpy
formulations do the C code's operations in its order (it is compiled without contraction), so
both give the same bits (tests/test_kernels.py); they check their arguments as the compiled ones
do and raise the same errors. Their signatures and layouts are documented in _native.c.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from gaitpredict.sim import layout as L

_NJ, _OBS, _QJ, _VJ = L.NJ, L.OBS_SIZE, L.FREE_QPOS, L.FREE_QVEL
_O = L.OBSERVATION
_FALL_AND_LEGS = slice(L.SENS_FALL_START, L.SENS_LEGS + 1)  # the fall sensors and the leg-collision sensor


def _borrow(a, fmt: str, n: int, name: str, writable: bool = False) -> np.ndarray:
    """``a`` as a flat array, checked as the compiled kernels check a buffer: C-contiguous (and
    writable), ``n`` items (-1: any number) of the struct format ``fmt`` ("d", "f" or "B")."""
    try:
        view = memoryview(a)
    except TypeError:
        view = None
    if view is None or not view.c_contiguous or (writable and view.readonly):
        raise TypeError(f"{name}: expected a C-contiguous {'writable ' if writable else ''}array")
    f = view.format[1:] if view.format[:1] in ("=", "<", "@") else view.format
    size = view.nbytes // view.itemsize if view.itemsize else 0
    if f != fmt or (n >= 0 and size != n):
        found = f"found {size} of type '{f}'" if n >= 0 else f"found type '{f}'"
        raise ValueError(f"{name}: expected {f'{n} ' if n >= 0 else ''}values of type '{fmt}', {found}")
    return np.asarray(a).reshape(-1)


def _observe(qpos, qvel, R, ref, phase, refp, o) -> None:
    """The observations of n states (rows of qpos, qvel, pelvis orientation R (n x 9), targets,
    phases, reference pelvis or None) into o (n x obs size, ``layout.OBSERVATION``): ``observe_one``
    of _native.c on each row.
    Sines and cosines by ``math``, which calls the C library as _native.c does (numpy's vector
    versions may differ in the last bit)."""
    q = qpos[:, 3:7]
    fwd_x = q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] - q[:, 2] * q[:, 2] - q[:, 3] * q[:, 3]
    fwd_z = 2.0 * (q[:, 1] * q[:, 3] - q[:, 0] * q[:, 2])
    yaw = [math.atan2(-z, x) for z, x in zip(fwd_z.tolist(), fwd_x.tolist())]
    c, s = np.array([math.cos(y) for y in yaw]), np.array([math.sin(y) for y in yaw])
    joints = qpos[:, _QJ:_QJ + _NJ]
    o[:, _O["joint_angles"]] = joints
    o[:, _O["joint_speeds"]] = qvel[:, _VJ:_VJ + _NJ] * 0.1
    o[:, _O["target_error"]] = ref - joints
    height, up = o[:, _O["pelvis_height"]], o[:, _O["pelvis_up"]]
    height[:, 0] = qpos[:, 1]
    up[:, 0] = c * R[:, 1] - s * R[:, 7]  # the pelvis up axis in the heading frame
    up[:, 1] = R[:, 4]
    up[:, 2] = s * R[:, 1] + c * R[:, 7]
    v = o[:, _O["pelvis_velocity"]]
    v[:, 0] = c * qvel[:, 0] - s * qvel[:, 2]
    v[:, 1] = qvel[:, 1]
    v[:, 2] = s * qvel[:, 0] + c * qvel[:, 2]
    w = o[:, _O["pelvis_angular_velocity"]]
    for i in range(3):  # angular velocity in the world frame
        w[:, i] = 0.2 * (R[:, 3 * i] * qvel[:, 3] + R[:, 3 * i + 1] * qvel[:, 4] + R[:, 3 * i + 2] * qvel[:, 5])
    arg = [2.0 * math.pi * p for p in phase.tolist()]
    o[:, _O["phase"]] = np.array([[math.sin(a), math.cos(a)] for a in arg]).reshape(-1, 2)
    if refp is None:
        o[:, _O["pelvis_up_error"]] = 0.0
        o[:, _O["pelvis_height_error"]] = 0.0
    else:
        o[:, _O["pelvis_up_error"]] = refp[:, 0:3] - up
        o[:, _O["pelvis_height_error"]] = refp[:, 3:4] - height


def observation(qpos, qvel, pelvis_xmat, ref_q, phase, ref_pelvis, out) -> None:
    """The policy observation of one state into ``out`` (obs size,) (``Simulator.observation``)."""
    args = (_borrow(qpos, "d", _QJ + _NJ, "qpos"), _borrow(qvel, "d", _VJ + _NJ, "qvel"),
            _borrow(pelvis_xmat, "d", 9, "pelvis_xmat"), _borrow(ref_q, "d", _NJ, "ref_q"))
    refp = None if ref_pelvis is None else _borrow(ref_pelvis, "d", 4, "ref_pelvis")[None]
    o = _borrow(out, "d", _OBS, "out", writable=True)
    _observe(*(a[None] for a in args), np.array([float(phase)]), refp, o[None])


def observation_rows(state, qpos_adr, qvel_adr, xmat, ref_q, phase, ref_pelvis, out) -> None:
    """The observations of the n simulations of a MuJoCo batch from their state rows and body
    orientations (the pelvis body 1) into ``out`` (n x obs size)."""
    state, xmat, phase = _borrow(state, "d", -1, "state"), _borrow(xmat, "d", -1, "xmat"), _borrow(phase, "d", -1, "phase")
    n = phase.shape[0]
    nstate, nx = (state.shape[0] // n, xmat.shape[0] // n) if n else (0, 0)
    ref, refp = _borrow(ref_q, "d", n * _NJ, "ref_q"), _borrow(ref_pelvis, "d", n * 4, "ref_pelvis")
    o = _borrow(out, "d", n * _OBS, "out", writable=True)
    qpos_adr, qvel_adr = int(qpos_adr), int(qvel_adr)
    if (n * nstate != state.shape[0] or min(qpos_adr, qvel_adr) < 0 or qpos_adr + _QJ + _NJ > nstate
            or qvel_adr + _VJ + _NJ > nstate or nx < 18 or n * nx != xmat.shape[0]):
        raise ValueError("observation_rows: state (n x nstate) and xmat (n x nbody x 9) do not match")
    rows = state.reshape(n, nstate)
    _observe(rows[:, qpos_adr:qpos_adr + _QJ + _NJ], rows[:, qvel_adr:qvel_adr + _VJ + _NJ], xmat.reshape(n, nx)[:, 9:18],
             ref.reshape(n, _NJ), phase, refp.reshape(n, 4), o.reshape(n, _OBS))


#: The float32 rational tanh of _native.c (Eigen's fast float tanh): clip bound, numerator and
#: denominator coefficients, highest degree first.
_TANH_LIM = np.float32(7.90531110763549805)
_TANH_P = tuple(np.float32(c) for c in (-2.76076847742355e-16, 2.00018790482477e-13, -8.60467152213735e-11,
                                        5.12229709037114e-08, 1.48572235717979e-05, 6.37261928875436e-04,
                                        4.89352455891786e-03))
_TANH_Q = tuple(np.float32(c) for c in (1.19825839466702e-06, 1.18534705686654e-04, 2.26843463243900e-03,
                                        4.89352518554385e-03))


def _tanh_f32(x: np.ndarray) -> np.ndarray:
    """``tanh_f32`` of _native.c (within 4e-7 of the exact tanh), every operation in float32."""
    x = np.minimum(np.maximum(x, -_TANH_LIM), _TANH_LIM)
    x2 = x * x
    p, q = _TANH_P[0], _TANH_Q[0]
    for c in _TANH_P[1:]:
        p = p * x2 + c
    for c in _TANH_Q[1:]:
        q = q * x2 + c
    return x * p / q


def _column_sums(terms: np.ndarray) -> np.ndarray:
    """Each column of ``terms`` (n x m, float32) summed down its rows in order from zero, as the C
    layer loop sums (a matrix product sums in another order). numpy reduces a C-contiguous array
    over axis 0 row by row when m > 1 (its pairwise summation runs along a contiguous axis only;
    tested with layers of 1 to 256 outputs); one column is accumulated, which is ordered by definition."""
    if terms.shape[1] > 1:
        return np.add.reduce(terms, axis=0, initial=np.float32(0.0))
    return np.add.accumulate(np.concatenate([np.zeros((1, 1), np.float32), terms]), axis=0)[-1]


def mlp(obs, mean, std, params, sizes, out) -> None:
    """The deterministic MLP policy's action of one observation into ``out``: a tanh MLP on the
    observation normalised and clipped to +-10, in float32 (``_column_sums``, ``_tanh_f32``).
    ``params``: every layer's W (n_in x n_out, row-major) then b; ``sizes``: (n_obs, hidden..., n_act)."""
    if not isinstance(sizes, tuple) or len(sizes) < 2:
        raise ValueError("sizes: expected at least (n_obs, n_act)")
    dims = [int(d) for d in sizes]
    nparam = sum((a + 1) * b for a, b in zip(dims, dims[1:]))
    obs, mean, std = (_borrow(a, "d", dims[0], k) for a, k in ((obs, "obs"), (mean, "mean"), (std, "std")))
    p = _borrow(params, "f", nparam, "params")
    o = _borrow(out, "d", dims[-1], "out", writable=True)
    x = np.clip((obs - mean) / std, -10.0, 10.0).astype(np.float32)
    for layer, (n_in, n_out) in enumerate(zip(dims, dims[1:])):
        x = _column_sums(x[:, None] * p[:n_in * n_out].reshape(n_in, n_out)) + p[n_in * n_out:(n_in + 1) * n_out]
        p = p[(n_in + 1) * n_out:]
        if layer < len(dims) - 2:
            x = _tanh_f32(x)
    o[:] = x


def hermite(y, dy, phase, tx_column, stride_length, out) -> None:
    """``CurveSet.targets``: the cubic Hermite interpolation of a periodic table (n + 1 rows x
    ncoord: values and phase derivatives at k / n) at unwrapped ``phase`` into ``out`` (m x
    ncoord), column ``tx_column`` (-1: none) advancing ``stride_length`` per cycle."""
    yf, dyf, ph = _borrow(y, "d", -1, "y"), _borrow(dy, "d", -1, "dy"), _borrow(phase, "d", -1, "phase")
    o, shape, tx = _borrow(out, "d", -1, "out", writable=True), np.shape(y), int(tx_column)
    if len(shape) != 2 or shape[0] < 2 or dyf.shape != yf.shape or o.shape[0] != ph.shape[0] * shape[1] or tx >= shape[1]:
        raise ValueError("hermite: expected y, dy (n+1 x ncoord), phase (m,) and out (m x ncoord)")
    y, dy, n = yf.reshape(shape), dyf.reshape(shape), shape[0] - 1
    s = np.mod(ph, 1.0) * n
    i = np.minimum(s.astype(np.int64), n - 1)
    t = (s - i)[:, None]
    h = 1.0 / n
    t2, t3 = t * t, t * t * t
    q = o.reshape(-1, shape[1])
    q[:] = ((2.0 * t3 - 3.0 * t2 + 1.0) * y[i] + (t3 - 2.0 * t2 + t) * h * dy[i]
            + (-2.0 * t3 + 3.0 * t2) * y[i + 1] + (t3 - t2) * h * dy[i + 1])
    if tx >= 0:
        q[:, tx] += float(stride_length) * ph


def _first_pass(sens, state, sub, nq, nv, first_times, in_contact, dt, contact_n, max_speed, min_height):
    """``first_pass`` of _native.c on m simulations' blocks (sens m x L x ns, state m x L x nx, L a
    multiple of ``sub``; first_times (m), in_contact (m x 2) bool): whether anything but contact
    changes may be in each (m), and each row's foot loads and contact changes (m x L x 2)."""
    loaded = sens[:, :, L.SENS_VERTICAL] < -contact_n
    changed = loaded != np.concatenate([in_contact[:, None], loaded[:, :-1]], axis=1)
    back = state[:, :, 0] < first_times[:, None] + (np.arange(state.shape[1]) + 0.5) * dt  # MuJoCo reset the state
    ends = state[:, sub - 1::sub]  # every interval's end
    other = (back.any(axis=1) | (sens[:, :, _FALL_AND_LEGS] != 0.0).any(axis=(1, 2))
             | ~np.isfinite(ends[:, :, 1:1 + nq + nv]).all(axis=(1, 2))
             | (np.abs(ends[:, :, 1 + nq:1 + nq + nv]) > max_speed).any(axis=(1, 2)) | (ends[:, :, 2] < min_height).any(axis=1))
    return other, loaded, changed


def _blocks(sens, state, ndim: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The sensor and state blocks as arrays of ``ndim`` dimensions, checked as buffers; None
    when either has other dimensions."""
    _borrow(sens, "d", -1, "sens")
    _borrow(state, "d", -1, "state")
    sens, state = np.asarray(sens), np.asarray(state)
    return (sens, state) if sens.ndim == state.ndim == ndim else None


def scan_block(sens, state, sub, nq, nv, first_time, dt, contact_n, in_contact_r, in_contact_l, max_speed,
               min_height) -> tuple[bool, list[tuple[int, int, int]]]:
    """(other_events, contact_changes) of a block of whole control intervals (``GaitEvents.scan``):
    the (row, foot, loaded) of each foot-contact change and whether anything else may be in it."""
    blocks, sub, nq, nv = _blocks(sens, state, 2), int(sub), int(nq), int(nv)
    if (blocks is None or sub <= 0 or blocks[0].shape[0] != blocks[1].shape[0] or blocks[0].shape[0] % sub
            or blocks[0].shape[1] <= _FALL_AND_LEGS.stop - 1 or nq <= 2 or nv <= 0 or blocks[1].shape[1] < 1 + nq + nv):
        raise ValueError("scan_block: expected sens and state blocks of whole intervals")
    feet = np.array([[bool(in_contact_r), bool(in_contact_l)]])
    other, loaded, changed = _first_pass(blocks[0][None], blocks[1][None], sub, nq, nv, np.array([float(first_time)]),
                                         feet, dt, contact_n, max_speed, min_height)
    rows, foot = np.nonzero(changed[0])
    return bool(other[0]), [(r, f, int(loaded[0, r, f])) for r, f in zip(rows.tolist(), foot.tolist())]


def quiet_intervals(sens, state, sub, nq, nv, first_times, in_contact, dt, contact_n, max_speed, min_height) -> list[bool]:
    """The first pass over one interval of each of n simulations (sens n x sub x ns, state n x
    sub x nx): True where it has no contact change and nothing else to look at."""
    blocks, sub, nq, nv = _blocks(sens, state, 3), int(sub), int(nq), int(nv)
    times = _borrow(first_times, "d", -1, "first_times")
    n = times.shape[0]
    feet = _borrow(in_contact, "B", 2 * n, "in_contact").reshape(n, 2) != 0
    if (blocks is None or blocks[0].shape[:2] != (n, sub) or blocks[1].shape[:2] != (n, sub)
            or blocks[0].shape[2] <= _FALL_AND_LEGS.stop - 1 or nq <= 2 or nv <= 0 or blocks[1].shape[2] < 1 + nq + nv):
        raise ValueError("quiet_intervals: expected sens and state of one interval per simulation")
    other, _, changed = _first_pass(*blocks, sub, nq, nv, times, feet, dt, contact_n, max_speed, min_height)
    return (~other & ~changed.any(axis=(1, 2))).tolist()


_NAMES = ("hermite", "mlp", "observation", "observation_rows", "quiet_intervals", "scan_block")
#: The numpy formulations, whichever kernels are in use (the tests compare them with the compiled).
numpy_kernels = SimpleNamespace(**{k: globals()[k] for k in _NAMES})


def _load_compiled():
    if os.environ.get("GAITPREDICT_NO_NATIVE") == "1":
        return None
    try:
        from gaitpredict import _native
    except ImportError:  # not built (no C compiler at install)
        return None
    _native.configure(L.KERNEL_LAYOUT)  # the offsets it computes with
    return _native


def _bind_stepping(native) -> object | None:
    """The compiled interval stepper, bound to the MuJoCo library the mujoco package loaded; None
    (``physics.OwnData`` then steps with ``mujoco.rollout``, the same bits) where it cannot bind."""
    import mujoco

    if native is None:
        return None
    for lib in sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*")):
        try:
            native.bind_mujoco(str(lib))
            return native.step_interval
        except OSError:
            continue
    return None


#: The compiled module when it is in use, else None.
compiled = _load_compiled()
#: ``step_interval(model_address, data_address, ctrl, sensordata, targets, correction, held, rest,
#: state, sens, sig) -> bool``: one control interval's servo targets and physics steps on an MjData
#: (_native.c, ``physics.OwnData.step_targets``); None where not compiled or not bound.
step_interval = _bind_stepping(compiled)
if compiled is not None:
    hermite, mlp, observation, observation_rows, quiet_intervals, scan_block = (getattr(compiled, k) for k in _NAMES)
