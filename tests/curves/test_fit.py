import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.curves import fit, nurbs
from gaitpredict.curves.curveset import CurveSet, default_library, select
from gaitpredict.curves.modification import preset, stiff_knee
from gaitpredict.errors import ConfigError, GaitError
from tests.conftest import assert_same_fields


def test_placement_beats_least_squares_and_is_deterministic(falisse_cycles):
    c = falisse_cycles[0]
    y = c.column("knee_angle_r")
    cfg = fit.FitConfig(max_evaluations=600)
    a = fit.fit_curve(c.phase, y, cfg)
    b = fit.fit_curve(c.phase, y, cfg)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.values, b.values)
    lsq = fit.least_squares_uniform(c.phase, y, 8)
    err_lsq = np.abs(nurbs.uniform_design(8, c.phase) @ lsq - y).max()
    err_opt = np.abs(nurbs.evaluate(a.positions, a.values, a.weights, c.phase)[0] - y).max()
    assert err_opt < 0.5 * err_lsq


def test_library_loads_offline(monkeypatch, tmp_path):
    monkeypatch.setenv("GAITPREDICT_DATA", str(tmp_path / "empty"))
    lib = default_library()
    assert [s.name for s in lib] == [f"C0-{i}" for i in range(1, 12)]
    for s in lib:
        assert s.coordinate_names == C.COORDINATES and s.n_control == 8
        assert 0.95 < s.stride_time_s < 1.15


def test_library_reproduces_cycles(falisse_cycles, library):
    for cyc, curves in zip(falisse_cycles, library):
        err = np.degrees(fit.max_abs_error(curves, cyc))
        angles = [i for i, n in enumerate(C.COORDINATES) if n in C.ANGLES]
        assert err[angles].max() < 2.0


def test_fast_targets_match_exact(library):
    s = library[0]
    ph = np.random.default_rng(0).uniform(-1, 3, 500)
    np.testing.assert_allclose(s.targets(ph), s.evaluate(ph)[0], atol=1e-6)


def _assert_same_curveset(back: CurveSet, orig: CurveSet) -> None:
    assert_same_fields(back, orig)  # every field, with its type
    ph = np.random.default_rng(3).uniform(-1, 3, 300)
    for got, want in zip(back.evaluate(ph), orig.evaluate(ph)):  # positions and velocities, exact path
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(back.evaluate(ph, period_s=0.8)[1], orig.evaluate(ph, period_s=0.8)[1])
    np.testing.assert_allclose(back.targets(ph), orig.targets(ph), atol=1e-12)  # the fast path


def test_curveset_roundtrip(tmp_path, library):
    orig = library[2]
    orig.save(tmp_path / "c.npz")
    back = CurveSet.load(tmp_path / "c.npz")
    _assert_same_curveset(back, orig)
    assert back.n_control == orig.n_control
    assert back.curve("knee_angle_r")[0].tolist() == orig.curve("knee_angle_r")[0].tolist()


def test_modified_curveset_roundtrip(tmp_path, library):
    """A modified set (moved control points, changed values, its own table reused from the
    original's) saves what it evaluates to, not the original's curves."""
    orig = library[2]
    j, k = C.index("knee_angle_r"), C.index("hip_flexion_l")
    positions, values = orig.positions.copy(), orig.values.copy()
    positions[j, 1:-1] += 0.01  # moved interior knots
    values[j] += 0.05
    values[k] -= 0.03  # values only
    mod = orig.derived(name="modified", positions=positions, values=values, changed=[j, k])
    mod.targets(np.zeros(1))  # the reused table is built before saving
    mod.save(tmp_path / "m.npz")
    back = CurveSet.load(tmp_path / "m.npz")
    assert back.name == "modified"
    _assert_same_curveset(back, mod)
    ph = np.linspace(0, 1, 200)
    assert np.abs(back.evaluate(ph)[0][:, j] - orig.evaluate(ph)[0][:, j]).max() > 0.04  # not the original
    # a freshly loaded set's table agrees with the reused one, and with the exact curves
    np.testing.assert_allclose(back.targets(ph), mod.targets(ph), atol=1e-9)
    np.testing.assert_allclose(back.targets(ph), back.evaluate(ph)[0], atol=1e-6)


def test_select():
    lib = list(range(11))
    assert select(lib, "1-3,11") == [0, 1, 2, 10]
    with pytest.raises(GaitError):
        select(lib, "0-3")


def test_stiff_knee_preset_maps_to_periodic_curves(library):
    space = stiff_knee()
    assert space.size == 48 and preset("stiff_knee", phase_shift=True).size == 54
    lo, hi = space.bounds()
    vec = np.random.default_rng(1).uniform(lo, hi)
    mod = space.apply(library[0], vec)
    j = C.index("knee_angle_r")
    np.testing.assert_allclose(mod.values[j] - library[0].values[j], np.deg2rad(vec[40:48]))
    ends = nurbs.evaluate(*mod.curve("knee_angle_r"), np.array([0.0, 1.0 - 1e-9]))
    for order in ends:  # value, slope and curvature meet across the seam
        assert order[0] == pytest.approx(order[1], rel=1e-5, abs=1e-4)
    untouched = C.index("hip_flexion_r")
    np.testing.assert_array_equal(mod.values[untouched], library[0].values[untouched])
    with pytest.raises(ConfigError):
        space.apply(library[0], vec[:10])


def test_compiled_targets_are_the_numpy_hermite_formula(library):
    """``targets`` (compiled) gives the bits of the cubic Hermite formula in numpy, negative and
    many-cycle phases included."""
    s = library[4]
    y, dy = s._table
    n = s.TABLE_SAMPLES
    phase = np.concatenate([np.random.default_rng(2).uniform(-0.5, 16.0, 3000), [-0.0, 0.0, 1.0, -1.0, 2.9999999]])
    u = np.mod(phase, 1.0) * n
    i = np.minimum(u.astype(np.int64), n - 1)
    t = (u - i)[:, None]
    h, t2, t3 = 1.0 / n, t * t, t * t * t
    q = ((2 * t3 - 3 * t2 + 1) * y[i] + (t3 - 2 * t2 + t) * h * dy[i]
         + (-2 * t3 + 3 * t2) * y[i + 1] + (t3 - t2) * h * dy[i + 1])
    q[:, s.coordinate_names.index("pelvis_tx")] += s.stride_length_m * phase
    np.testing.assert_array_equal(s.targets(phase), q)
