import numpy as np
import pytest

from gaitpredict.curves import fit, nurbs


def cox_de_boor(j: int, p: int, u: float, k: int) -> float:
    """Textbook B-spline basis N_{j,p}(u) on the uniform knots t_i = i / k (any integer i)."""
    t = lambda i: i / k  # noqa: E731
    if p == 0:
        return 1.0 if t(j) <= u < t(j + 1) else 0.0
    a = (u - t(j)) / (t(j + p) - t(j)) * cox_de_boor(j, p - 1, u, k)
    b = (t(j + p + 1) - u) / (t(j + p + 1) - t(j + 1)) * cox_de_boor(j + 1, p - 1, u, k)
    return a + b


def slow_point(positions, values, weights, u):
    """Rational curve point from the unrolled periodic control polygon, by Cox-de Boor."""
    k = len(positions)
    num_x = num_y = den = 0.0
    for c in range(-k, 3 * k):
        w = weights[c % k]
        n = cox_de_boor(c - 2, 3, u, k)
        num_x += w * n * (positions[c % k] + c // k)
        num_y += w * n * values[c % k]
        den += w * n
    return num_x / den, num_y / den


@pytest.fixture()
def curve():
    rng = np.random.default_rng(4)
    k = 8
    positions = np.sort(rng.uniform(0, 1, k))
    positions = 0.5 * positions + 0.5 * np.arange(k) / k  # keep them apart
    return positions, rng.normal(size=k), rng.uniform(0.5, 2.0, k)


def test_matches_cox_de_boor(curve):
    p, v, w = curve
    u = np.linspace(-0.3, 1.7, 37)
    x, y, *_ = nurbs.eval_u(p, v, w, u)
    slow = np.array([slow_point(p, v, w, ui) for ui in u])
    np.testing.assert_allclose(x, slow[:, 0], atol=1e-12)
    np.testing.assert_allclose(y, slow[:, 1], atol=1e-12)


def test_c2_across_the_seam(curve):
    p, v, w = curve
    eps = 1e-7
    a = nurbs.evaluate(p, v, w, np.array([1 - eps, 0.0, eps]))
    b = nurbs.evaluate(p, v, w, np.array([1.0]))
    for order in range(3):
        np.testing.assert_allclose(a[order][0], a[order][1], atol=1e-4 * (1 + 1e3 * order))
        np.testing.assert_allclose(a[order][1], b[order][0], atol=1e-9)
    # derivatives agree with finite differences
    ph = np.linspace(0, 1, 50, endpoint=False)
    h = 1e-5
    y1, y0 = nurbs.evaluate(p, v, w, ph + h)[0], nurbs.evaluate(p, v, w, ph - h)[0]
    y, dy, ddy = nurbs.evaluate(p, v, w, ph)
    np.testing.assert_allclose((y1 - y0) / (2 * h), dy, atol=1e-6)
    np.testing.assert_allclose((y1 - 2 * y + y0) / h**2, ddy, rtol=1e-3, atol=1e-2)


def test_phase_inversion_and_partition_of_unity(curve):
    p, v, w = curve
    ph = np.linspace(0, 1, 101, endpoint=False)
    u = nurbs.invert_phase(p, w, ph)
    np.testing.assert_allclose(nurbs.eval_u(p, v, w, u)[0], ph, atol=1e-12)
    B = nurbs.rational_design(p, w, ph)
    np.testing.assert_allclose(B.sum(axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(B @ v, nurbs.evaluate(p, v, w, ph)[0], atol=1e-14)


def test_uniform_unit_weights_is_plain_bspline():
    k = 8
    p, w = np.arange(k) / k, np.ones(k)
    u = np.linspace(0, 1, 33)
    np.testing.assert_allclose(nurbs.eval_u(p, np.zeros(k), w, u)[0], u, atol=1e-14)


def test_exact_reproduction(curve):
    p, v, w = curve
    ph = np.arange(100) / 100
    y = nurbs.evaluate(p, v, w, ph)[0]
    cost, values, terms = fit.placement_cost(p, w, ph, y, fit.FitConfig())
    np.testing.assert_allclose(values, v, atol=1e-10)
    assert terms["residual"] < 1e-20


def test_design_matrices_give_value_and_slope(curve):
    p, v, w = curve
    phase = np.linspace(0.0, 1.0, 97)
    B, D = nurbs.design_matrices(p, w, phase)
    y, dy, _ = nurbs.evaluate(p, v, w, phase)
    np.testing.assert_allclose(B @ v, y, atol=1e-12)
    np.testing.assert_allclose(D @ v, dy, atol=1e-9)


def test_derived_curves_match_a_full_rebuild(library):
    from gaitpredict.curves.modification import stiff_knee

    space = stiff_knee()
    lo, hi = space.bounds()
    mod = space.apply(library[0], np.random.default_rng(2).uniform(lo, hi))  # values only: matrix path
    rebuilt = mod.with_values(mod.values)  # same curves, table from scratch
    phase = np.random.default_rng(3).uniform(0.0, 2.0, 500)
    np.testing.assert_allclose(mod.targets(phase), rebuilt.targets(phase), atol=1e-12)
    shifted = stiff_knee(phase_shift=True)
    vec = np.zeros(shifted.size)
    vec[8::9] = 0.03  # every curve shifted: the positions moved, so the table is refilled exactly
    mod = shifted.apply(library[0], vec)
    np.testing.assert_allclose(mod.targets(phase), mod.evaluate(phase)[0], atol=1e-6)


def test_control_slice_finds_a_coordinate_in_the_vector():
    from gaitpredict.curves.modification import stiff_knee
    from gaitpredict.errors import ConfigError

    for shift in (False, True):
        space = stiff_knee(phase_shift=shift)
        labels = space.labels()[space.control_slice("knee_angle_r")]
        assert labels == [f"knee_angle_r[{k}]" for k in range(8)]
    with pytest.raises(ConfigError, match="ankle_angle_r is not one of its coordinates"):
        stiff_knee().control_slice("ankle_angle_r")


def test_coarse_coordinates_spread_their_offsets_over_the_control_points(library):
    from gaitpredict.curves.modification import CoordinateBounds, ModificationSpace, spread_matrix, stiff_knee
    from gaitpredict.errors import ConfigError

    full = stiff_knee()
    coarse = ModificationSpace(tuple(CoordinateBounds(c.name, c.low, c.high, 0 if c.name == "knee_angle_r" else 4)
                                     for c in full.coordinates), phase_shift=True)
    assert coarse.size == 5 * 5 + 9 and coarse.coarse("lumbar_bending") and not coarse.coarse("knee_angle_r")
    assert coarse.labels()[:4] == [f"pelvis_list[{k}/4]" for k in range(4)]
    assert coarse.labels()[coarse.control_slice("knee_angle_r")] == [f"knee_angle_r[{k}]" for k in range(8)]
    vec = np.zeros(coarse.size)
    vec[coarse.control_slice("lumbar_bending")] = [2.0, -2.0, 4.0, 0.0]
    vec[coarse.control_slice("knee_angle_r")] = np.arange(8.0)
    mod = coarse.apply(library[0], vec)
    j = library[0].coordinate_names.index("lumbar_bending")
    np.testing.assert_allclose(np.degrees(mod.values[j] - library[0].values[j]), [2, 0, -2, 1, 4, 2, 0, 1], atol=1e-12)
    k = library[0].coordinate_names.index("knee_angle_r")
    np.testing.assert_allclose(np.degrees(mod.values[k] - library[0].values[k]), np.arange(8.0), atol=1e-12)
    np.testing.assert_allclose(spread_matrix(8, 8), np.eye(8))
    np.testing.assert_allclose(spread_matrix(3, 8).sum(axis=1), 1.0)  # convex: offsets stay within bounds
    with pytest.raises(ConfigError, match="pelvis_list points expected 1..8"):
        ModificationSpace((CoordinateBounds("pelvis_list", -1.0, 1.0, 9),))
