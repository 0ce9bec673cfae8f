import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.data import readers
from gaitpredict.report.export import storage_table, write_csv, write_mot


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
