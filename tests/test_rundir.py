"""The run-directory helper: atomic writes keep the previous file on any failure."""

import os
import stat

import pytest

from gaitpredict import rundir
from gaitpredict.errors import GaitError


def test_a_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "prediction.mot"
    rundir.write_text(path, "complete\n")
    with pytest.raises(RuntimeError), rundir.atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("disk full, say")
    assert path.read_text() == "complete\n" and os.listdir(tmp_path) == ["prediction.mot"]
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~_umask()


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


def test_a_full_disk_is_one_line_and_keeps_the_previous_file(tmp_path):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    path = tmp_path / "x.json"
    rundir.write_json(path, {"a": 1})
    with pytest.raises(GaitError, match=r"x.json: cannot write .*previous file is kept"):
        with rundir.atomic_path(path) as tmp:
            with open("/dev/full", "w") as full:  # what writing on a full disk raises
                tmp.write_text("{")
                full.write("x" * 10)
                full.flush()
    assert path.read_text() == '{\n "a": 1\n}' and len(os.listdir(tmp_path)) == 1


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_a_read_only_run_directory_is_refused_before_any_work(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    run.chmod(0o500)
    try:
        with pytest.raises(GaitError, match="run directory is not writable"):
            rundir.check_writable(run)
    finally:
        run.chmod(0o700)


def test_a_run_recorded_before_the_subject_field_keeps_its_hash():
    old = {"env": {"sim": {"model": {"kp_hip": 600.0}}}, "seed": 1}
    new = {"env": {"sim": {"model": {"kp_hip": 600.0, "subject": "built-in"}}}, "seed": 1}
    assert rundir.problem_hash(old) == rundir.problem_hash(new)
    other = {"env": {"sim": {"model": {"kp_hip": 600.0, "subject": "opensim-gait2392"}}}, "seed": 1}
    assert rundir.problem_hash(other) != rundir.problem_hash(old)


def test_problem_hash_ignores_the_free_fields():
    a = rundir.problem_hash({"seed": 1, "max_minutes": 10}, free=("max_minutes",))
    assert a == rundir.problem_hash({"max_minutes": 90, "seed": 1}, free=("max_minutes",))
    assert a != rundir.problem_hash({"seed": 2, "max_minutes": 10}, free=("max_minutes",))
