"""Ground reaction force files: read in the shapes OpenSim's tools write, on small files written here."""

import numpy as np
import pytest

from gaitpredict.data.grf import read_grf
from gaitpredict.errors import DataFormatError

T = 1.1  # stride (s)


def _forces(t, shift):
    """A foot's vertical force (N): 700 N in stance (60 % of the stride from phase ``shift``), else 0."""
    phase = (t / T - shift) % 1.0
    return np.where(phase < 0.6, 700.0, 0.0)


def write_grf(path, *, prefixes=("ground_force_", "1_ground_force_"), z=(0.1, -0.1), rows=None, scale=1.0,
              extra=""):
    """A two-plate GRF .mot: the first plate under the right foot (strikes at 0.2, 1.3, 2.4 s), the
    second under the left (half a stride later), centres of pressure at ``z``."""
    t = np.round(np.arange(0.0, 2.6, 0.005), 6)
    cols, data = ["time"], [t]
    for pre, shift, zz in zip(prefixes, (0.2 / T, 0.2 / T + 0.5), z):
        f = scale * _forces(t, shift)
        cols += [f"{pre}v{a}" for a in "xyz"] + [f"{pre}p{a}" for a in "xyz"]
        data += [0.05 * f, f, 0 * f, 0.3 + 0 * f, 0 * f, zz + 0 * f]
    for pre in prefixes:
        torque = pre.replace("force", "torque")
        cols += [f"{torque}{a}" for a in "xyz"]
        data += [0 * t] * 3
    body = np.stack(data, axis=1)
    if rows is not None:
        body = body[rows]
    lines = [path.name, "version=1", f"nRows={len(body)}", f"nColumns={len(cols)}", "inDegrees=yes",
             "endheader", "\t".join(cols)] + ["\t".join(f"{v:.6g}" for v in r) + extra for r in body]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_loads(path, bodies=("calcn_r", "calcn_l"), idents=("ground_force_v", "1_ground_force_v")):
    forces = "".join(f'<ExternalForce name="f{k}"><applied_to_body> {b} </applied_to_body>'
                     f'<force_identifier> {i} </force_identifier></ExternalForce>'
                     for k, (b, i) in enumerate(zip(bodies, idents)))
    path.write_text(f'<?xml version="1.0"?><OpenSimDocument><ExternalLoads name="x"><objects>{forces}'
                    '</objects></ExternalLoads></OpenSimDocument>')
    return path


def test_sides_by_centre_of_pressure_and_heel_strikes(tmp_path):
    g = read_grf(write_grf(tmp_path / "walk_grf.mot"))
    assert g.force_n.shape == (520, 2, 3)
    np.testing.assert_allclose(g.heel_strikes_s("r"), [0.2, 1.3, 2.4], atol=0.006)
    # the left foot is loaded at 0 s: no strike there (no swing seen before it)
    np.testing.assert_allclose(g.heel_strikes_s("l"), [0.75, 1.85], atol=0.006)
    assert g.vertical_n("r").max() == 700.0
    assert any("centre of pressure" in n and "ground_force_v* (further to +z) is the right foot" in n for n in g.notes)
    # the plates the other way round: the sides follow the centres of pressure, not the order
    swapped = read_grf(write_grf(tmp_path / "swapped.mot", z=(-0.1, 0.1)))
    np.testing.assert_allclose(swapped.heel_strikes_s("r"), [0.75, 1.85], atol=0.006)


def test_sides_from_the_loads_xml_and_from_names(tmp_path):
    mot = write_grf(tmp_path / "walk_grf.mot", z=(-0.1, 0.1))  # positions say the first plate is left ...
    g = read_grf(mot, loads=write_loads(tmp_path / "loads.xml"))  # ... the .xml says it is the right foot
    np.testing.assert_allclose(g.heel_strikes_s("r"), [0.2, 1.3, 2.4], atol=0.006)
    assert g.notes == ()
    named = read_grf(write_grf(tmp_path / "named.mot", prefixes=("l_ground_force_", "r_ground_force_"), z=(0.1, -0.1)))
    np.testing.assert_allclose(named.heel_strikes_s("l"), [0.2, 1.3, 2.4], atol=0.006)
    assert named.notes == ()


def test_trailing_tabs_are_accepted(tmp_path):
    g = read_grf(write_grf(tmp_path / "tabs.mot", extra="\t"))
    assert g.time.size == 520


@pytest.mark.parametrize("kwargs,loads,message,where", [
    ({"prefixes": ("a_", "b_")}, None, "no force columns", "bad.mot:7"),
    ({"prefixes": ("ground_force_", "ground_force_b_")}, None, "no side in their names", None),
    ({}, {"bodies": ("calcn_r", "pelvis")}, "expected a foot body", "bad.xml"),
    ({}, {"idents": ("ground_force_v", "9_ground_force_v")}, "has no columns", "bad.xml"),
    ({}, {"bodies": ("calcn_r", "toes_r")}, "no force for the left foot", "bad.xml"),
    ({"scale": 0.01}, None, "never exceed", "bad.mot"),
    ({"rows": [0, 2, 1, 3]}, None, "time must increase", "bad.mot:10"),
])
def test_bad_files_are_one_line_errors(tmp_path, kwargs, loads, message, where):
    mot = write_grf(tmp_path / "bad.mot", **kwargs)
    xml = write_loads(tmp_path / "bad.xml", **loads) if loads else None
    if where is None:  # two unnamed plates are told apart by position; a third is not
        text = mot.read_text().splitlines()
        head = text[6].split("\t")
        body = [r.split("\t") for r in text[7:]]
        head += [f"2_ground_force_v{a}" for a in "xyz"]
        text = text[:6] + ["\t".join(head)] + ["\t".join(r + r[1:4]) for r in body]
        text[3] = f"nColumns={len(head)}"
        mot.write_text("\n".join(text) + "\n")
        message, where = "3 forces", "bad.mot"
    with pytest.raises(DataFormatError) as e:
        read_grf(mot, loads=xml)
    assert message in str(e.value) and "\n" not in str(e.value)
    assert f"/{where}" in str(e.value)


def test_missing_component_and_malformed_xml(tmp_path):
    mot = write_grf(tmp_path / "walk.mot")
    text = mot.read_text().replace("1_ground_force_vz", "1_ground_force_qz")
    (tmp_path / "novz.mot").write_text(text)
    with pytest.raises(DataFormatError, match="force 1_ground_force_v: missing column"):
        read_grf(tmp_path / "novz.mot")
    (tmp_path / "broken.xml").write_text("<ExternalLoads><objects>")
    with pytest.raises(DataFormatError, match=r"broken.xml:1: malformed XML"):
        read_grf(mot, loads=tmp_path / "broken.xml")
