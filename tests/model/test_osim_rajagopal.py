"""Rajagopal-family models: a coupled knee read as a fitted pin (its error checked against an
independent fit), the patella dropped with its mass in the femur, and the functions' definitions.
The models are gait2392-shaped ones written by ``test_osim.write_osim``, their right knee and
patella edited here into a Rajagopal-like walker knee."""

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from gaitpredict.errors import DataFormatError
from gaitpredict.model import osim, osim_functions
from tests.model.test_osim import write_osim

KNOTS = np.radians(np.arange(0.0, 121.0, 2.0))  # rad, the knee's spline knots
PIN_CENTRE = np.array([0.012, -0.018, 0.0])  # m, in the knee's joint frame: the circle's centre
PARENT_AT = np.array([0.0, -0.42, 0.0])  # m, write_osim's knee location in the femur


def simm(y) -> str:
    return (f'<SimmSpline name="function"><x>{" ".join(map(repr, KNOTS.tolist()))}</x>'
            f'<y>{" ".join(repr(float(v)) for v in y)}</y></SimmSpline>')


def axis_xml(name: str, coord: str | None, axis, function: str) -> str:
    return (f'<TransformAxis name="{name}"><coordinates>{coord or ""}</coordinates>'
            f'<axis>{" ".join(map(str, axis))}</axis>{function}</TransformAxis>')


LINEAR = '<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>'
ZERO = '<Constant name="function"><value>0</value></Constant>'


def rajagopal_osim(path, *, translations, rotation2=ZERO, child_offset=(0.0, 0.0, 0.0), orientation=(0, 0, 0),
                   patella=True, extra_constraint=""):
    """write_osim's model with the right knee a walker knee: flexion ``knee_angle_r`` (positive,
    0-120 deg) about -z of its joint frame, then ``rotation2`` about x; ``translations``: the
    function XML of the translations along x and y; a patella on the femur coupled to the knee."""
    root = ET.fromstring(write_osim(path).read_text())
    model = root.find("Model")
    knee = next(j for j in model.iter("CustomJoint") if j.get("name") == "j_tibia_r")
    knee.set("name", "walker_knee_r")
    coord = knee.find("coordinates/Coordinate")
    coord.set("name", "knee_angle_r")
    coord.find("range").text = f"0 {math.radians(120)!r}"
    for frame in knee.iter("PhysicalOffsetFrame"):
        frame.find("orientation").text = " ".join(map(str, orientation))
        if frame.get("name") == "tibia_r_offset":
            frame.find("translation").text = " ".join(map(str, child_offset))
    knee.remove(knee.find("SpatialTransform"))
    knee.append(ET.fromstring(
        "<SpatialTransform>" + axis_xml("rotation1", "knee_angle_r", (0, 0, -1), LINEAR)
        + axis_xml("rotation2", "knee_angle_r" if rotation2 != ZERO else None, (1, 0, 0), rotation2)
        + axis_xml("rotation3", None, (0, 1, 0), ZERO)
        + axis_xml("translation1", "knee_angle_r", (1, 0, 0), translations[0])
        + axis_xml("translation2", "knee_angle_r", (0, 1, 0), translations[1])
        + axis_xml("translation3", None, (0, 0, 1), ZERO) + "</SpatialTransform>"))
    if patella:
        model.find("BodySet/objects").append(ET.fromstring(
            '<Body name="patella_r"><mass>0.1</mass><mass_center>0.002 0.02 0</mass_center>'
            '<inertia>1e-5 2e-5 2e-5 0 0 0</inertia></Body>'))
        model.find("JointSet/objects").append(ET.fromstring(
            '<CustomJoint name="patellofemoral_r"><socket_parent_frame>femur_r_pf</socket_parent_frame>'
            '<socket_child_frame>patella_r_offset</socket_child_frame><coordinates><Coordinate name="knee_angle_r_beta">'
            '<default_value>0</default_value><range>-99999 99999</range></Coordinate></coordinates><frames>'
            '<PhysicalOffsetFrame name="femur_r_pf"><socket_parent>/bodyset/femur_r</socket_parent>'
            '<translation>0 -0.40 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>'
            '<PhysicalOffsetFrame name="patella_r_offset"><socket_parent>/bodyset/patella_r</socket_parent>'
            '<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame></frames>'
            "<SpatialTransform>" + axis_xml("rotation1", "knee_angle_r_beta", (0, 0, 1), simm(-0.8 * KNOTS))
            + axis_xml("rotation2", None, (1, 0, 0), ZERO) + axis_xml("rotation3", None, (0, 1, 0), ZERO)
            + axis_xml("translation1", "knee_angle_r_beta", (1, 0, 0), simm(0.05 - 0.03 * KNOTS))
            + axis_xml("translation2", None, (0, 1, 0), '<Constant name="function"><value>-0.01</value></Constant>')
            + axis_xml("translation3", None, (0, 0, 1), ZERO) + "</SpatialTransform></CustomJoint>"))
        model.append(ET.fromstring(
            '<ConstraintSet name="constraintset"><objects><CoordinateCouplerConstraint name="pf_con_r">'
            '<isEnforced>true</isEnforced><coupled_coordinates_function><LinearFunction><coefficients>1 0'
            '</coefficients></LinearFunction></coupled_coordinates_function>'
            '<independent_coordinate_names>knee_angle_r</independent_coordinate_names>'
            '<dependent_coordinate_name>knee_angle_r_beta</dependent_coordinate_name><scale_factor>1</scale_factor>'
            f'</CoordinateCouplerConstraint>{extra_constraint}</objects></ConstraintSet>'))
    path.write_text(ET.tostring(root, encoding="unicode"))
    return path


def circle(centre) -> tuple[str, str]:
    """Translations t(q) = (I - R(q)) centre, R the flexion's turn: the tibia turns about ``centre``."""
    ang = -KNOTS  # about -z
    tx = centre[0] - (np.cos(ang) * centre[0] - np.sin(ang) * centre[1])
    ty = centre[1] - (np.sin(ang) * centre[0] + np.cos(ang) * centre[1])
    return simm(tx), simm(ty)


def test_circle_arc_knee_is_a_pin_about_its_centre(tmp_path):
    offset = np.array([0.004, -0.003, 0.001])  # the joint frame off the tibia's origin, as Rajagopal's
    fig = osim.read_figures(rajagopal_osim(tmp_path / "arc.osim", translations=circle(PIN_CENTRE), child_offset=offset))
    pin = fig["knee_pins"]["walker_knee_r"]
    for rng in ("walking", "model_range"):
        for k in ("tibia_origin_max_mm", "ankle_centre_max_mm"):
            assert pin[rng][k] < 1e-3, (rng, k)  # the splines' interpolation of sin and cos only
        assert pin[rng]["rotation_max_deg"] < 1e-9
    # the pin's axis passes through the circle's centre; the tibia origin sits -offset from the
    # joint frame, so centre + d is the tibia origin at 0 deg
    c, d = np.array(pin["centre_in_femur_m"]), np.array(pin["tibia_origin_from_centre_m"])
    np.testing.assert_allclose(c[:2], (PARENT_AT + PIN_CENTRE)[:2], atol=1e-6)
    np.testing.assert_allclose(c + d, PARENT_AT - offset, atol=1e-6)
    assert fig["bodies"]["tibia_r"]["location_in_parent"] == pin["centre_in_femur_m"]
    assert fig["coordinate_map"]["knee_angle_r"] == ["knee_angle_r", -1.0]
    assert any("walker_knee_r" in n and "pin about its flexion axis" in n for n in fig["notes"])


def _exact_points(q, orientation, offset, tx, ty, r2, ankle):
    """Tibia origin and ankle centre in the femur at flexion q: homogeneous transforms, femur <- joint
    frame F <- moving frame M <- tibia, the SpatialTransform's turns body-fixed."""
    def T(R, p):
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = R, p
        return out
    Rf = Rotation.from_euler("XYZ", orientation).as_matrix()
    turn = Rotation.from_rotvec([0, 0, -q]).as_matrix() @ Rotation.from_rotvec([r2(q), 0, 0]).as_matrix()
    X = T(Rf, PARENT_AT) @ T(turn, [tx(q), ty(q), 0.0]) @ np.linalg.inv(T(Rf, offset))
    return X[:3, 3], X[:3, :3] @ ankle + X[:3, 3]


def test_non_circular_knee_error_matches_an_independent_fit(tmp_path):
    orientation, offset = (0.1, -0.2, 0.15), np.array([0.006, 0.002, -0.001])
    tx, ty, r2 = (lambda q: 0.004 * q), (lambda q: -0.006 * q), (lambda q: 0.05 * q)  # linear: SimmSplines are exact
    path = rajagopal_osim(tmp_path / "walker.osim", translations=(simm(tx(KNOTS)), simm(ty(KNOTS))),
                          rotation2=simm(r2(KNOTS)), child_offset=offset, orientation=orientation)
    fig = osim.read_figures(path)
    pin = fig["knee_pins"]["walker_knee_r"]
    ankle = np.array([0.0, -0.43, 0.0])  # write_osim's ankle location in the tibia
    axis = Rotation.from_euler("XYZ", orientation).as_matrix() @ np.array([0.0, 0.0, -1.0])
    qs = np.radians(np.arange(0.0, 75.25, 0.5))  # the walking range, every 0.5 deg
    exact = [_exact_points(q, orientation, offset, tx, ty, r2, ankle) for q in qs]

    def pin_points(x, q):
        R = Rotation.from_rotvec(axis * q).as_matrix()
        return x[:3] + R @ x[3:], x[:3] + R @ (x[3:] + ankle)

    def residuals(x):
        return np.concatenate([np.concatenate(pin_points(x, q)) - np.concatenate(e) for q, e in zip(qs, exact)])

    x = least_squares(residuals, np.zeros(6), xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    dist = np.array([[np.linalg.norm(p - e) for p, e in zip(pin_points(x, q), ex)] for q, ex in zip(qs, exact)])
    got = pin["walking"]
    assert got["tibia_origin_max_mm"] == pytest.approx(1000 * dist[:, 0].max(), rel=1e-5)
    assert got["ankle_centre_max_mm"] == pytest.approx(1000 * dist[:, 1].max(), rel=1e-5)
    assert got["tibia_origin_rms_mm"] == pytest.approx(1000 * np.sqrt(np.mean(dist[:, 0] ** 2)), rel=1e-5)
    assert got["ankle_centre_rms_mm"] == pytest.approx(1000 * np.sqrt(np.mean(dist[:, 1] ** 2)), rel=1e-5)
    assert got["rotation_max_deg"] == pytest.approx(math.degrees(r2(qs[-1])), rel=1e-6)
    assert got["ankle_centre_max_mm"] > 1.0  # a real error, not a circle
    # the MuJoCo skeleton is that pin: its ankle, in the femur's frame, where the fit puts it
    m = mujoco.MjModel.from_xml_string(osim.mjcf(fig))
    d = mujoco.MjData(m)
    for q in (0.3, 1.0):
        d.qpos[:] = m.qpos0
        d.qpos[m.joint("knee_angle_r").qposadr[0]] = -q  # gait2392's sign
        mujoco.mj_kinematics(m, d)
        Rf, pf = d.xmat[m.body("femur_r").id].reshape(3, 3), d.xpos[m.body("femur_r").id]
        np.testing.assert_allclose(Rf.T @ (d.xpos[m.body("talus_r").id] - pf), pin_points(x, q)[1], atol=2e-5)
    assert any("walker_knee_r" in n and f"ankle centre up to {got['ankle_centre_max_mm']:.1f} mm" in n
               for n in fig["notes"])


def test_patella_dropped_its_mass_in_the_femur(tmp_path):
    fig = osim.read_figures(rajagopal_osim(tmp_path / "p.osim", translations=circle(PIN_CENTRE)))
    assert "patella_r" not in fig["bodies"]
    assert "knee_angle_r_beta" not in fig["coordinate_map"]
    assert any("patella_r dropped" in n and "pf_con_r" in n and "femur_r" in n for n in fig["notes"])
    total = 5.0 * 11 + 30.0 + 0.1
    assert fig["total_mass_kg"] == pytest.approx(total)
    assert sum(b["mass"] for b in fig["bodies"].values()) == pytest.approx(total)
    femur = fig["bodies"]["femur_r"]
    assert femur["mass"] == pytest.approx(5.1)
    # at knee_angle_r = 0 the patella's centre of mass is frame + translation + its own (no turn)
    patella_com = np.array([0.0, -0.40, 0.0]) + np.array([0.05, -0.01, 0.0]) + np.array([0.002, 0.02, 0.0])
    np.testing.assert_allclose(femur["mass_center"], (5.0 * np.array([0, -0.1, 0]) + 0.1 * patella_com) / 5.1,
                               atol=1e-12)
    r_f, r_p = np.array([0, -0.1, 0]) - femur["mass_center"], patella_com - femur["mass_center"]
    izz = 0.1 + 5.0 * (r_f[0] ** 2 + r_f[1] ** 2) + 2e-5 + 0.1 * (r_p[0] ** 2 + r_p[1] ** 2)
    assert femur["inertia_xx_yy_zz"][2] == pytest.approx(izz, rel=1e-12)
    m = mujoco.MjModel.from_xml_string(osim.mjcf(fig))
    assert float(m.body_mass.sum()) == pytest.approx(total, abs=1e-3)


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace('<SimmSpline name="function"><x>0.0', '<StepFunction name="function"><x>0.0', 1)
     .replace("</SimmSpline>", "</StepFunction>", 1),
     "walker_knee_r \\(CustomJoint\\), translation1: transform function StepFunction is not supported"),
    (lambda t: t.replace("</objects></ConstraintSet>", '<WeldConstraint name="glue"/></objects></ConstraintSet>'),
     "constraint glue \\(WeldConstraint\\): not supported"),
    (lambda t: t.replace("<dependent_coordinate_name>knee_angle_r_beta", "<dependent_coordinate_name>hip_flex_r"),
     "constraint pf_con_r \\(CoordinateCouplerConstraint\\): not supported"),
    (lambda t: t.replace("<isEnforced>true</isEnforced>", "<isEnforced>false</isEnforced>"),
     "joint patellofemoral_r: coordinate knee_angle_r_beta is not coupled to a knee"),
    (lambda t: t.replace('<coordinates>knee_angle_r</coordinates><axis>1 0 0</axis>',
                         '<coordinates>hip_flex_r</coordinates><axis>1 0 0</axis>', 1),
     "coordinate 'hip_flex_r' is not one of the joint's"),
])
def test_bad_rajagopal_models_are_one_line_errors(tmp_path, edit, message):
    p = rajagopal_osim(tmp_path / "bad.osim", translations=circle(PIN_CENTRE))
    p.write_text(edit(p.read_text()))
    with pytest.raises(DataFormatError, match=message) as e:
        osim.read_figures(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_model_build_prints_the_pin_and_patella_notes(tmp_path, capsys):
    from gaitpredict.cli import main

    p = rajagopal_osim(tmp_path / "r.osim", translations=circle(PIN_CENTRE), child_offset=(0.004, -0.003, 0.001))
    assert main(["model", "build", str(p), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "85.10 kg in the .osim, 85.10 kg in MuJoCo" in out
    assert "note: joint walker_knee_r: the coupled knee" in out and "note: body patella_r dropped" in out


def test_splines_evaluate_as_opensim():
    opensim = pytest.importorskip("opensim")
    x = np.array([0.0, 0.3, 0.7, 1.2, 1.6, 2.1])
    y = np.array([0.0, 0.05, 0.02, -0.03, 0.01, 0.04])
    for ours, theirs in ((osim_functions.fmm_spline, opensim.SimmSpline),
                         (osim_functions.piecewise_linear, opensim.PiecewiseLinearFunction)):
        ref = theirs()
        for a, b in zip(x, y):
            ref.addPoint(float(a), float(b))
        f = ours(x, y)
        for q in (-0.4, 0.0, 0.1, 0.9, 1.6, 2.1, 2.5):  # beyond the ends: along the end slopes
            assert f(q) == pytest.approx(ref.calcValue(opensim.Vector(1, q)), abs=1e-12), (theirs.__name__, q)


def test_natural_spline_has_straight_ends():
    x = np.array([0.0, 0.4, 1.0, 1.5, 2.2])
    y = np.sin(x)
    f = osim_functions.natural_spline(x, y)
    h = 1e-4
    for end in (x[0] + 2 * h, x[-1] - 2 * h):  # second differences vanish at the ends
        assert abs(f(end + h) - 2 * f(end) + f(end - h)) / h ** 2 < 1e-2
    assert [f(v) for v in x] == pytest.approx(y.tolist(), abs=1e-12)
