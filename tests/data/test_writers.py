import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.data import readers
from gaitpredict.data.writers import storage_table, write_csv, write_mot


@pytest.fixture()
def kinematics():
    rng = np.random.default_rng(2)
    t = np.arange(50) * 0.01
    q = rng.uniform(-1, 1, (50, 29))
    return t, q


def test_mot_roundtrip_exact(tmp_path, kinematics):
    t, q = kinematics
    path = write_mot(tmp_path / "p.mot", t, q)
    clip = readers.read_storage(path)
    assert clip.info.coordinate_names == C.COORDINATES
    np.testing.assert_array_equal(clip.time, t)
    written = storage_table(q)
    expected = written.copy()
    angles = [j for j, n in enumerate(C.COORDINATES) if n not in C.TRANSLATIONS]
    expected[:, angles] = np.deg2rad(written[:, angles])
    np.testing.assert_array_equal(clip.values, expected)  # bit for bit
    np.testing.assert_allclose(clip.values, q, atol=1e-14)


def test_csv_roundtrip(tmp_path, kinematics):
    t, q = kinematics
    clip = readers.read_csv(write_csv(tmp_path / "p.csv", t, q))
    np.testing.assert_allclose(clip.values, q, atol=1e-14)


def test_opensim_reads_the_mot(tmp_path, kinematics):
    opensim = pytest.importorskip("opensim", reason="opensim from PyPI not installed")
    t, q = kinematics
    table = opensim.TimeSeriesTable(str(write_mot(tmp_path / "p.mot", t, q)))
    assert table.getNumRows() == 50 and table.getNumColumns() == 29
    assert list(table.getColumnLabels()) == list(C.COORDINATES)
    knee = table.getDependentColumn("knee_angle_r").to_numpy()
    np.testing.assert_allclose(knee, np.degrees(q[:, C.index("knee_angle_r")]), rtol=1e-12)
    assert table.getTableMetaDataAsString("inDegrees") == "yes"


@pytest.fixture(scope="module")
def walk():
    from gaitpredict.curves.curveset import default_library
    from gaitpredict.policy.mlp import shipped_policy
    from gaitpredict.sim.simulator import Simulator

    return Simulator().run(default_library()[0], cycles=3, policy=shipped_policy())


def test_grf_mot_roundtrip_and_sides(tmp_path, walk):
    from gaitpredict.data.writers import GRF_COLUMNS, write_opensim

    files = write_opensim(tmp_path, walk)
    lines = files["grf"].read_text().splitlines()
    header = lines[lines.index("endheader") + 1].split("\t")
    assert header == ["time", *GRF_COLUMNS]
    table = np.array([[float(v) for v in ln.split("\t")] for ln in lines[lines.index("endheader") + 2:]])
    assert table.shape == (walk.steps, 19)
    col = {n: table[:, k] for k, n in enumerate(header)}
    # the vertical forces are the rollout's, per foot; pressure points lie on the floor under the foot
    np.testing.assert_array_equal(col["ground_force_vy"], walk.grf_vertical_n[:, 0])
    np.testing.assert_array_equal(col["1_ground_force_vy"], walk.grf_vertical_n[:, 1])
    loaded = col["ground_force_vy"] > 20.0
    assert loaded.mean() > 0.3 and np.all(np.abs(col["ground_force_py"][loaded]) < 0.01)
    # the right foot's pressure point follows the right heel (z > 0 is the right side of the walk)
    assert np.mean(col["ground_force_pz"][loaded] - walk.qpos[loaded, 2]) > 0.0
    # the total vertical impulse carries the body's weight over the walk
    from gaitpredict.model.skeleton import load_model

    m = load_model()
    weight = float(np.sum(m.body_mass)) * 9.81
    mean_vertical = (col["ground_force_vy"] + col["1_ground_force_vy"]).mean()
    assert 0.9 * weight < mean_vertical < 1.1 * weight


def test_external_loads_xml_names_the_columns(tmp_path, walk):
    import xml.etree.ElementTree as ET

    from gaitpredict.data.writers import GRF_COLUMNS, write_opensim

    files = write_opensim(tmp_path, walk)
    root = ET.parse(files["external_loads"]).getroot()
    forces = root.findall(".//ExternalForce")
    assert [f.findtext("applied_to_body") for f in forces] == ["calcn_r", "calcn_l"]
    assert root.findtext(".//datafile") == files["grf"].name
    named = [f.findtext(key) + axis for f in forces for key in ("force_identifier", "point_identifier",
                                                               "torque_identifier") for axis in "xyz"]
    assert sorted(named) == sorted(GRF_COLUMNS)  # every column is applied, to one foot


def test_opensim_reads_the_grf_files(tmp_path, walk):
    opensim = pytest.importorskip("opensim", reason="opensim from PyPI not installed")
    from gaitpredict.data.writers import write_opensim

    files = write_opensim(tmp_path, walk)
    table = opensim.TimeSeriesTable(str(files["grf"]))
    assert table.getNumRows() == walk.steps and table.getNumColumns() == 18
    vy = table.getDependentColumn("1_ground_force_vy").to_numpy()
    np.testing.assert_allclose(vy, walk.grf_vertical_n[:, 1], rtol=1e-12)
    loads = opensim.ExternalLoads(str(files["external_loads"]), True)
    assert loads.getSize() == 2 and loads.get(0).get_applied_to_body() == "calcn_r"
    assert loads.getDataFileName() == files["grf"].name
