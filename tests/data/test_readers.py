import numpy as np
import pytest

from gaitpredict.cli import main
from gaitpredict.data import readers
from gaitpredict.errors import DataFormatError

HEADER_V1 = "walk\nversion=1\nnRows={n}\nnColumns=4\ninDegrees={deg}\nendheader\n"
HEADER_V2 = "DataType=double\nversion=3\nOpenSimVersion=4.4\ninDegrees={deg}\nendheader\n"


def mot(tmp_path, body: str, *, header=HEADER_V1, n=3, deg="yes", name="trial.mot"):
    p = tmp_path / name
    p.write_text(header.format(n=n, deg=deg) + body)
    return p


GOOD = "time\tknee_angle_r\tpelvis_ty\thip_flexion_l\n0.00\t-10\t0.9\t20\n0.01\t-12\t0.91\t21\n0.02\t-14\t0.92\t22\n"


def test_reads_v1_degrees(tmp_path):
    clip = readers.read_storage(mot(tmp_path, GOOD))
    assert clip.info.coordinate_names == ("knee_angle_r", "pelvis_ty", "hip_flexion_l")
    np.testing.assert_allclose(clip.column("knee_angle_r"), np.deg2rad([-10, -12, -14]))
    np.testing.assert_allclose(clip.column("pelvis_ty"), [0.9, 0.91, 0.92])  # translations stay metres
    assert clip.info.sample_rate_hz == pytest.approx(100.0)


def test_reads_v2_header_spaces_and_radians(tmp_path):
    body = GOOD.replace("\t", "   ").replace("-10", "-0.1").replace("-12", "-0.2").replace("-14", "-0.3")
    body = body.replace(" 20\n", " 0.2\n").replace(" 21\n", " 0.3\n").replace(" 22\n", " 0.4\n")
    clip = readers.read_storage(mot(tmp_path, body, header=HEADER_V2, deg="no"))
    np.testing.assert_allclose(clip.column("knee_angle_r"), [-0.1, -0.2, -0.3])


def test_csv_reader(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("# units=deg\ntime,knee_angle_r,pelvis_tx\n0,-5,0\n0.5,-6,0.6\n")
    clip = readers.read_csv(p)
    np.testing.assert_allclose(clip.column("knee_angle_r"), np.deg2rad([-5, -6]))


@pytest.mark.parametrize("case,body,kw,message", [
    ("truncated", GOOD + "0.03\t-1\n", {"n": 4}, "expected 4 values, found 2"),
    ("nrows", GOOD, {"n": 5}, "nrows=5 but the body has 3"),
    ("non_numeric", GOOD.replace("-12", "abc"), {}, "expected a number, found 'abc'"),
    ("nan", GOOD.replace("-12", "NaN"), {}, "expected a finite number"),
    ("inf", GOOD.replace("-12", "inf"), {}, "expected a finite number"),
    ("duplicate", GOOD.replace("hip_flexion_l", "knee_angle_r"), {}, "duplicate column 'knee_angle_r'"),
    ("unknown", GOOD.replace("hip_flexion_l", "hip_flexon_l"), {}, "unknown coordinate 'hip_flexon_l'"),
    ("time_order", GOOD.replace("0.02\t", "0.005\t"), {}, "time must increase"),
    ("degrees_as_radians", GOOD, {"deg": "no"}, "values look like degrees"),
    ("one_sample", GOOD.split("0.01")[0], {"n": 1}, "at least two samples"),
])
def test_malformed_storage(tmp_path, case, body, kw, message):
    p = mot(tmp_path, body, **kw)
    with pytest.raises(DataFormatError, match=message) as e:
        readers.read_storage(p)
    assert str(p) in str(e.value)


def test_missing_endheader(tmp_path):
    p = tmp_path / "x.mot"
    p.write_text("walk\nversion=1\n" + GOOD)
    with pytest.raises(DataFormatError, match="no 'endheader'"):
        readers.read_storage(p)


def test_error_names_line_and_column(tmp_path):
    p = mot(tmp_path, GOOD.replace("-12", "abc"))
    with pytest.raises(DataFormatError) as e:
        readers.read_storage(p)
    assert ":9 (column 2)" in str(e.value)


def test_empty_file(tmp_path):
    p = tmp_path / "e.mot"
    p.write_text("")
    with pytest.raises(DataFormatError, match="empty"):
        readers.read_storage(p)


def test_binary_file(tmp_path):
    p = tmp_path / "b.mot"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" * 10)
    with pytest.raises(DataFormatError, match="binary file"):
        readers.read_storage(p)


def test_cli_reports_one_line_and_nonzero(tmp_path, capsys):
    p = mot(tmp_path, GOOD.replace("-12", "abc"))
    assert main(["data", "show", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "expected a number" in err and "Traceback" not in err
