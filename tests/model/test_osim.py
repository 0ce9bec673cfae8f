"""Segment figures read from OpenSim models: the committed subject1 figures regenerated from
subject1.osim, OpenSim's subject01, and small hand-written models in a test's folder."""

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.cli import main
from gaitpredict.data import preprocess, readers
from gaitpredict.errors import DataFormatError
from gaitpredict.model import osim, osim_functions, osim_xml, skeleton

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"


def _cache_file(dataset: str, name: str) -> Path:
    root = Path(os.environ.get("GAITPREDICT_DATA") or SHARED)
    p = root / dataset / name
    if not p.is_file():
        pytest.skip(f"{dataset}/{name} not in the cache {root} (run: gaitpredict data fetch {dataset})")
    return p


def assert_same(a, b, path="figures"):
    """Equal as JSON trees, floats to 1e-12 relative (the file's digits against json's)."""
    if isinstance(a, dict):
        assert set(a) == set(b), f"{path}: keys {set(a) ^ set(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15), path
    else:
        assert a == b, path


def test_subject1_figures_regenerated_equal_committed():
    fig = osim.read_figures(_cache_file("falisse2019", "subject1.osim"))
    committed = skeleton.subject_figures()
    assert_same(fig["bodies"], committed["bodies"])
    assert_same(fig["contacts"], committed["contacts"])
    assert fig["total_mass_kg"] == pytest.approx(committed["total_mass_kg"], rel=1e-12)
    assert fig["notes"] == []
    assert all(v == [k, 1.0] for k, v in fig["coordinate_map"].items())
    # and the MuJoCo model written from them is the skeleton's
    assert osim.mjcf(fig).replace("gaitpredict_subject1_Scaled", "gaitpredict_subject1") == skeleton.build_mjcf()


def _osim_masses(path: Path) -> dict[str, float]:
    root = ET.parse(path).getroot()
    return {b.get("name"): float(b.find("mass").text) for b in root.iter("Body")}


def test_opensim_subject01_masses_and_segments(tmp_path):
    path = _cache_file("opensim-gait2392", "subject01_simbody.osim")
    summary = osim.build(path, tmp_path / "s01")
    fig = osim.read_figures(path)
    masses = _osim_masses(path)
    assert sum(masses.values()) == pytest.approx(72.6, abs=1e-9)
    assert fig["total_mass_kg"] == pytest.approx(72.6, abs=1e-9)
    assert sum(b["mass"] for b in fig["bodies"].values()) == pytest.approx(72.6, abs=1e-9)
    assert summary["mujoco_mass_kg"] == pytest.approx(72.6, abs=1e-3)  # MJCF writes 6 significant digits
    for name, m in masses.items():
        if name != "torso":  # the torso gives its arms their mass
            assert fig["bodies"][name]["mass"] == m
    # segment lengths: thigh from gait2392's knee spline at 0 deg (x -0.0048, y -0.39565 between the
    # knots) times the model's scale 1.14724; shank and pelvis-hip from the file's frames
    b = fig["bodies"]
    assert np.linalg.norm(b["tibia_r"]["location_in_parent"]) == pytest.approx(1.14724 * 0.39568, abs=5e-4)
    shank = [float(v) for v in _v4_offset(path, "ankle_r", "tibia_r_offset")]
    np.testing.assert_allclose(b["talus_r"]["location_in_parent"], shank)
    assert b["femur_l"]["location_in_parent"][2] == -b["femur_r"]["location_in_parent"][2] < 0
    assert any("knee_r" in n and "pin joint" in n for n in fig["notes"])
    assert any("no arms" in n for n in fig["notes"])
    m = mujoco.MjModel.from_xml_path(summary["mjcf"])
    assert m.nv == 29 and m.nu == 23


def _v4_offset(path, joint, frame):
    root = ET.parse(path).getroot()
    for j in root.iter("CustomJoint"):
        if j.get("name") == joint:
            for f in j.iter("PhysicalOffsetFrame"):
                if f.get("name") == frame:
                    return f.find("translation").text.split()
    raise AssertionError(joint)


# -- a small hand-written OpenSim 4 model ---------------------------------------------------------

#: child: (parent, location in parent, [(coordinate, axis, range)]); axis None = a WeldJoint.
LEGS = {
    "pelvis": ("ground", (0, 0, 0), None),
    "femur_{s}": ("pelvis", (-0.07, -0.07, 0.085), [("hip_flex_{s}", (0, 0, 1), (-2, 2)),
                                                    ("hip_add_{s}", ("{m}1", 0, 0), (-1, 1)),
                                                    ("hip_rot_{s}", (0, "{m}1", 0), (-1, 1))]),
    "tibia_{s}": ("femur_{s}", (0, -0.42, 0), [("knee_flex_{s}", (0, 0, -1), (-0.17, 2.1))]),
    "talus_{s}": ("tibia_{s}", (0, -0.43, 0), [("ankle_{s}", ("{m}0.1", "{m}0.17", 0.98), (-1, 1))]),
    "calcn_{s}": ("talus_{s}", (-0.05, -0.04, 0.008), [("subtalar_{s}", ("{m}0.79", "{m}0.6", -0.12), (-1, 1))]),
    "toes_{s}": ("calcn_{s}", (0.18, -0.002, 0.001), []),
    "torso": ("pelvis", (-0.1, 0.08, 0), []),
}


def _fmt(v, side):
    return str(v).replace("{m}", "-" if side == "l" else "")


def write_osim(path, *, mass=5.0, joint_type="CustomJoint", drop_body=None, extra_axis=None):
    """A gait2392-shaped OpenSim 4 model with its own coordinate names; returns the path."""
    bodies, joints = [], []
    pelvis_coords = [("pelvis_tilt", "rotational", (0, 0, 1)), ("pelvis_list", "rotational", (1, 0, 0)),
                     ("pelvis_rotation", "rotational", (0, 1, 0)), ("pelvis_tx", "translational", (1, 0, 0)),
                     ("pelvis_ty", "translational", (0, 1, 0)), ("pelvis_tz", "translational", (0, 0, 1))]
    for key, (parent, loc, coords) in LEGS.items():
        for side in ("r", "l") if "{s}" in key else ("",):
            name, par = key.format(s=side), parent.format(s=side)
            if name == drop_body:
                continue
            zloc = list(loc)
            if side == "l":
                zloc[2] = -zloc[2]
            m = 30.0 if name == "torso" else mass
            bodies.append(f'<Body name="{name}"><mass>{m}</mass><mass_center>0 -0.1 0</mass_center>'
                          f'<inertia>0.1 0.02 0.1 0 0 0</inertia></Body>')
            if name == "pelvis":
                cs = [(c, kind, ax, (-3, 3)) for c, kind, ax in pelvis_coords]
            else:
                cs = [(c.format(s=side), "rotational", tuple(_fmt(a, side) for a in ax), r) for c, ax, r in coords]
            if extra_axis and name == "femur_r":
                cs[0] = (cs[0][0], "rotational", extra_axis, cs[0][3])
            jtype = joint_type if name == "tibia_r" else ("WeldJoint" if not cs else "CustomJoint")
            coord_xml = "".join(f'<Coordinate name="{c}"><default_value>0</default_value><range>{r[0]} {r[1]}</range>'
                                f'<motion_type>{kind}</motion_type></Coordinate>' for c, kind, _, r in cs)
            rot = [(c, ax) for c, kind, ax, _ in cs if kind == "rotational"]
            tra = [(c, ax) for c, kind, ax, _ in cs if kind == "translational"]
            axes = ""
            if jtype == "CustomJoint":
                def ta(n, c, ax):
                    fn = ('<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>' if c
                          else '<Constant name="function"><value>0</value></Constant>')
                    return (f'<TransformAxis name="{n}"><coordinates>{c or ""}</coordinates>'
                            f'<axis>{" ".join(map(str, ax))}</axis>{fn}</TransformAxis>')
                free_r = [(None, a) for a in ((0, 0, 1), (1, 0, 0), (0, 1, 0))][len(rot):]
                free_t = [(None, a) for a in ((1, 0, 0), (0, 1, 0), (0, 0, 1))][len(tra):]
                axes = "<SpatialTransform>" + "".join(ta(f"rotation{i + 1}", c, a) for i, (c, a) in enumerate(rot + free_r)) \
                    + "".join(ta(f"translation{i + 1}", c, a) for i, (c, a) in enumerate(tra + free_t)) + "</SpatialTransform>"
            pref = "/ground" if par == "ground" else f"/bodyset/{par}"
            joints.append(
                f'<{jtype} name="j_{name}"><socket_parent_frame>{par}_offset</socket_parent_frame>'
                f'<socket_child_frame>{name}_offset</socket_child_frame><coordinates>{coord_xml}</coordinates>'
                f'<frames><PhysicalOffsetFrame name="{par}_offset"><socket_parent>{pref}</socket_parent>'
                f'<translation>{" ".join(map(str, zloc))}</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame>'
                f'<PhysicalOffsetFrame name="{name}_offset"><socket_parent>/bodyset/{name}</socket_parent>'
                f'<translation>0 0 0</translation><orientation>0 0 0</orientation></PhysicalOffsetFrame></frames>'
                f'{axes}</{jtype}>')
    text = ('<?xml version="1.0" encoding="UTF-8" ?><OpenSimDocument Version="40000"><Model name="mine">'
            '<Ground name="ground"/><BodySet name="bodyset"><objects>' + "".join(bodies) + '</objects></BodySet>'
            '<JointSet name="jointset"><objects>' + "".join(joints) + '</objects></JointSet></Model></OpenSimDocument>')
    path.write_text(text)
    return path


def test_own_coordinate_names_mapped_by_bodies_and_axes(tmp_path):
    fig = osim.read_figures(write_osim(tmp_path / "mine.osim"))
    b = fig["bodies"]
    # knee_flex_r turns about -z: it is gait2392's knee_angle_r with the sign flipped
    assert fig["coordinate_map"]["knee_flex_r"] == ["knee_angle_r", -1.0]
    assert b["tibia_r"]["rotation_axes"] == [{"coordinate": "knee_angle_r", "axis": [0.0, 0.0, 1.0]}]
    assert b["tibia_r"]["coordinates"]["knee_angle_r"] == [-2.1, 0.17]
    assert fig["coordinate_map"]["hip_add_l"] == ["hip_adduction_l", 1.0]  # -x on the left is canonical
    assert fig["coordinate_map"]["subtalar_l"] == ["subtalar_angle_l", 1.0]
    assert [a["coordinate"] for a in b["femur_r"]["rotation_axes"]] == ["hip_flexion_r", "hip_adduction_r", "hip_rotation_r"]
    # welded lumbar: canonical hinges added; no arms: borrowed, their mass from the torso
    assert [a["coordinate"] for a in b["torso"]["rotation_axes"]] == list(C.LUMBAR)
    total = 5.0 * 11 + 30.0
    assert fig["total_mass_kg"] == total and sum(v["mass"] for v in fig["bodies"].values()) == pytest.approx(total)
    assert b["torso"]["mass"] < 30.0
    m = mujoco.MjModel.from_xml_string(osim.mjcf(fig))
    assert float(m.body_mass.sum()) == pytest.approx(total, abs=1e-3)
    assert m.nv == 29 and [m.joint(i).name for i in range(1, m.njnt)] == list(C.ACTUATED)


def test_ik_file_written_for_the_model_is_mapped_through_it(tmp_path):
    fig = osim.read_figures(write_osim(tmp_path / "mine.osim"))
    mot = tmp_path / "mine_ik.mot"
    t = np.arange(0, 0.3, 0.01)
    mot.write_text("Coordinates\nversion=1\nnRows=30\nnColumns=3\ninDegrees=yes\nendheader\ntime\tknee_flex_r\thip_flex_r\n"
                   + "".join(f"{ti:.2f}\t{40 + ti:.4f}\t{10:.4f}\n" for ti in t))
    clip = readers.read_storage(mot, coordinate_map=osim.coordinate_map(fig))
    np.testing.assert_allclose(clip.column("knee_angle_r"), -np.radians(40 + t))
    assert any("knee_angle_r" in n and "sign flipped" in n for n in clip.info.notes)
    assert preprocess.to_model_names(clip).keys() == {"knee_angle_r", "hip_flexion_r"}


def test_pin_knee_is_read(tmp_path):
    fig = osim.read_figures(write_osim(tmp_path / "pin.osim", joint_type="PinJoint"))
    assert fig["bodies"]["tibia_r"]["rotation_axes"][0]["coordinate"] == "knee_angle_r"


@pytest.mark.parametrize("kwargs,message", [
    ({"joint_type": "BallJoint"}, "joint j_tibia_r \\(BallJoint\\): joint type BallJoint is not supported"),
    ({"drop_body": "calcn_l"}, "missing: calcn_l"),
    ({"mass": "nan"}, "body pelvis: <mass> expected finite numbers, found 'nan'"),
    ({"extra_axis": (0.7, 0.7, 0.14)}, "coordinate hip_flex_r turns about"),
])
def test_bad_models_are_one_line_errors(tmp_path, kwargs, message):
    p = write_osim(tmp_path / "bad.osim", **kwargs)
    with pytest.raises(DataFormatError, match=message) as e:
        osim.read_figures(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_malformed_xml_and_cli(tmp_path, capsys):
    p = tmp_path / "cut.osim"
    p.write_text(write_osim(tmp_path / "ok.osim").read_text()[:500])
    assert main(["model", "build", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "malformed XML" in err and str(p) in err and "Traceback" not in err
    assert main(["model", "build", str(tmp_path / "ok.osim"), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "85.00 kg" in out and (tmp_path / "o" / "model.xml").is_file() and (tmp_path / "o" / "figures.json").is_file()


def test_a_model_mujoco_refuses_is_one_line_and_out_must_be_a_folder(tmp_path, capsys):
    massless = write_osim(tmp_path / "massless.osim", mass=0.0)  # MuJoCo: moving bodies need mass
    assert main(["model", "build", str(massless), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not compile" in err and str(massless) in err and not (tmp_path / "o").exists()
    (tmp_path / "taken").write_text("keep me")
    assert main(["model", "build", str(write_osim(tmp_path / "ok.osim")), "--out", str(tmp_path / "taken")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not a directory" in err and (tmp_path / "taken").read_text() == "keep me"


def test_a_long_comment_parses_in_linear_time(tmp_path):
    import time

    text = write_osim(tmp_path / "ok.osim").read_text()
    at = text.index("<BodySet")
    p = tmp_path / "long.osim"
    p.write_text(text[:at] + "<!--" + "x" * (16 * 2**20) + "-->" + text[at:])  # 16 MB in one token
    t0 = time.process_time()
    osim_xml.xml_root(p, "an OpenSim model (.osim)")
    assert time.process_time() - t0 < 5.0  # chunked, expat 2.5 took about 30 s


def test_fmm_spline_matches_a_cubic():
    # Forsythe-Malcolm-Moler end conditions reproduce a cubic exactly
    x = np.array([-2.0, -1.2, -0.5, 0.1, 0.9, 2.0])
    f = osim_functions.fmm_spline(x, x ** 3 - 2 * x)
    for q in (-1.7, -0.3, 0.0, 0.5, 1.9):
        assert f(q) == pytest.approx(q ** 3 - 2 * q, abs=1e-12)
    assert math.isclose(f(0.1), 0.1 ** 3 - 0.2)


def test_cli_data_show_maps_a_file_through_its_model(tmp_path, capsys):
    from tests.data.test_readers_variants import walk_deg, write_mot

    fig = osim.read_figures(write_osim(tmp_path / "mine.osim"))
    own = [k for k in fig["coordinate_map"]]
    canon = [fig["coordinate_map"][k][0] for k in own]
    t = np.arange(0, 3.4, 0.01)
    v = walk_deg(t, canon) * np.array([fig["coordinate_map"][k][1] for k in own])
    mot = write_mot(tmp_path / "mine_ik.mot", own, t, v)
    assert main(["data", "show", str(mot)]) == 2  # its names are not gait2392's
    assert "unknown coordinate" in capsys.readouterr().err
    assert main(["data", "show", str(mot), "--model", str(tmp_path / "mine.osim")]) == 0
    out = capsys.readouterr().out
    assert "mine_ik-1" in out and "55.0" in out  # peak knee flexion of the synthetic walk, in gait2392's sign
