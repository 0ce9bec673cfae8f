"""The file shapes people have: OpenSim 4 state columns, models without arms or lumbar joint,
other model families' names and signs, a header one row off, a file holding one cycle.

Every file is written here, small, in the shape of the real one (no third-party copies)."""

import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.cli import main
from gaitpredict.data import preprocess, readers
from gaitpredict.errors import DataFormatError, GaitError

#: gait2392 coordinates of OpenSim's gait tutorial IK file (no arms; mtp present, locked).
TUTORIAL_COLUMNS = (C.PELVIS + tuple(f"{c}_r" for c in C.LEG) + ("mtp_angle_r",)
                    + tuple(f"{c}_l" for c in C.LEG) + ("mtp_angle_l",) + C.LUMBAR)


def walk_deg(t: np.ndarray, names, *, period=1.1, speed=1.3) -> np.ndarray:
    """A synthetic walk (n x len(names)): angles in deg, translations in m; right heel strike
    (foot furthest forward) near phase 0.03 of each stride, left half a stride later."""
    out = np.zeros((t.size, len(names)))
    for j, name in enumerate(names):
        side_shift = 0.5 if name.endswith("_l") else 0.0
        ph = 2 * np.pi * (t / period - side_shift)
        base = name.removesuffix("_r").removesuffix("_l")
        out[:, j] = {
            "pelvis_tx": speed * t, "pelvis_ty": 0.95 + 0.01 * np.cos(2 * ph), "pelvis_tz": 0.0 * t,
            "hip_flexion": 10 + 20 * np.cos(ph), "knee_angle": -30 + 25 * np.cos(ph - 2 * np.pi * 0.1),
            "ankle_angle": 5 * np.sin(ph), "lumbar_extension": -5 + np.cos(2 * ph),
        }.get(base, 2 * np.sin(ph + j))
    return out


def write_mot(path, names, t, values, *, deg=True, nrows=None):
    head = (f"Coordinates\nversion=1\nnRows={len(t) if nrows is None else nrows}\nnColumns={len(names) + 1}\n"
            f"inDegrees={'yes' if deg else 'no'}\nendheader\n")
    rows = "\n".join("\t".join(f"{v:.8f}" for v in (ti, *vi)) for ti, vi in zip(t, values))
    path.write_text(head + "\t".join(("time", *names)) + "\n" + rows + "\n")
    return path


def tutorial_like(tmp_path, **kw):
    t = np.arange(0.5, 4.0, 1 / 60)
    return write_mot(tmp_path / "subject01_walk1_ik.mot", TUTORIAL_COLUMNS, t, walk_deg(t, TUTORIAL_COLUMNS), **kw)


def test_no_arm_columns_filled_from_library_and_marked(tmp_path):
    cycles = preprocess.cycles_from_clip(readers.read_storage(tutorial_like(tmp_path)))
    assert len(cycles) == 2
    arms = tuple(f"{c}_{s}" for s in "rl" for c in C.ARM)
    mean = preprocess.library_mean_cycle(100)
    for c in cycles:
        assert set(c.info.filled_coordinates) == set(arms)
        for n in arms:
            np.testing.assert_array_equal(c.column(n), mean[:, C.index(n)])
            assert any(n in note and "library" in note for note in c.info.notes)
        # the file's own columns are kept, not filled
        assert np.ptp(np.degrees(c.column("lumbar_extension"))) == pytest.approx(2.0, abs=0.2)


def test_no_lumbar_and_no_arms(tmp_path):
    names = tuple(n for n in TUTORIAL_COLUMNS if not n.startswith("lumbar"))
    t = np.arange(0, 3.4, 0.01)
    c = preprocess.cycles_from_clip(readers.read_storage(write_mot(tmp_path / "legs.mot", names, t, walk_deg(t, names))))[0]
    assert set(C.LUMBAR) <= set(c.info.filled_coordinates)
    np.testing.assert_array_equal(c.column("lumbar_bending"), preprocess.library_mean_cycle(100)[:, C.index("lumbar_bending")])


def test_missing_leg_coordinate_is_still_an_error(tmp_path):
    names = tuple(n for n in TUTORIAL_COLUMNS if n != "subtalar_angle_l")
    t = np.arange(0, 3.4, 0.01)
    clip = readers.read_storage(write_mot(tmp_path / "x.mot", names, t, walk_deg(t, names)))
    with pytest.raises(GaitError, match="missing column.*subtalar_angle_l"):
        preprocess.cycles_from_clip(clip, rebuild_left=False)


def test_opensim4_full_path_states(tmp_path):
    coords = ("pelvis_tx", "hip_flexion_r", "knee_angle_r")
    joints = {"pelvis_tx": "ground_pelvis", "hip_flexion_r": "hip_r", "knee_angle_r": "knee_r"}
    names = []
    for c in coords:
        names += [f"/jointset/{joints[c]}/{c}/value", f"/jointset/{joints[c]}/{c}/speed"]
    names += ["/forceset/soleus_r/activation"]
    t = np.arange(0, 0.5, 0.01)
    v = np.radians(walk_deg(t, [n.split("/")[3] if n.startswith("/jointset") else "x" for n in names]))
    clip = readers.read_storage(write_mot(tmp_path / "states.sto", names, t, v, deg=False))
    assert clip.info.coordinate_names == coords
    np.testing.assert_allclose(clip.column("knee_angle_r"), v[:, 4])
    notes = " | ".join(clip.info.notes)
    assert "3 speed column(s) dropped" in notes and "/jointset/knee_r/knee_angle_r/speed" in notes
    assert "muscle states" in notes


def test_opensim3_states_columns(tmp_path):
    names = ["knee_angle_r", "knee_angle_r_u", "soleus_r.activation", "soleus_r.fiber_length"]
    t = np.arange(0, 0.5, 0.01)
    clip = readers.read_storage(write_mot(tmp_path / "s3.sto", names, t, np.radians(walk_deg(t, names)), deg=False))
    assert clip.info.coordinate_names == ("knee_angle_r",)


def test_unknown_full_path_is_an_error(tmp_path):
    t = np.arange(0, 0.1, 0.01)
    p = write_mot(tmp_path / "bad.sto", ["/jointset/hip_r/hip_flexon_r/value"], t, np.zeros((t.size, 1)))
    with pytest.raises(DataFormatError, match="unknown coordinate 'hip_flexon_r'.*did you mean 'hip_flexion_r'"):
        readers.read_storage(p)
    p = write_mot(tmp_path / "bad2.sto", ["/bodyset/pelvis/pos"], t, np.zeros((t.size, 1)))
    with pytest.raises(DataFormatError, match="unknown state column"):
        readers.read_storage(p)


def test_rajagopal_file_beta_dropped_knee_flipped(tmp_path):
    names = ["hip_flexion_r", "knee_angle_r", "knee_angle_r_beta", "arm_flex_r", "elbow_flex_r", "pro_sup_r"]
    t = np.arange(0, 1.0, 0.01)
    v = walk_deg(t, names)
    v[:, 1] = -v[:, 1]  # Rajagopal's knee angle is positive in flexion
    clip = readers.read_storage(write_mot(tmp_path / "raj.mot", names, t, v))
    assert clip.info.coordinate_names == ("hip_flexion_r", "knee_angle_r", "arm_flex_r", "elbow_flex_r")
    np.testing.assert_allclose(clip.column("knee_angle_r"), np.radians(-v[:, 1]))
    notes = " | ".join(clip.info.notes)
    assert "knee_angle_r_beta" in notes and "coupled" in notes and "pro_sup_r" in notes
    assert "positive in flexion" in notes


def test_knee_positive_in_flexion_without_marker_is_flipped(tmp_path):
    names = ["knee_angle_r", "knee_angle_l"]
    t = np.arange(0, 1.0, 0.01)
    v = -walk_deg(t, names)
    clip = readers.read_storage(write_mot(tmp_path / "k.mot", names, t, v))
    np.testing.assert_allclose(clip.column("knee_angle_l"), np.radians(-v[:, 1]))
    gait2392 = readers.read_storage(write_mot(tmp_path / "g.mot", names, t, -v))  # already negative: kept
    np.testing.assert_allclose(gait2392.column("knee_angle_l"), np.radians(-v[:, 1]))
    assert not any("flexion" in n for n in gait2392.info.notes)


@pytest.mark.parametrize("declared", [120, 118])
def test_nrows_one_off_is_a_warning(tmp_path, declared):
    t = np.arange(119) / 60
    names = ["knee_angle_r"]
    clip = readers.read_storage(write_mot(tmp_path / "crouch1.mot", names, t, walk_deg(t, names), nrows=declared))
    assert clip.values.shape == (119, 1)
    assert any(n.startswith("warning:") and f"nRows={declared}" in n for n in clip.info.notes)


def test_nrows_two_off_is_an_error(tmp_path):
    t = np.arange(119) / 60
    p = write_mot(tmp_path / "x.mot", ["knee_angle_r"], t, np.zeros((119, 1)), nrows=121)
    with pytest.raises(DataFormatError, match="nrows=121 but the body has 119"):
        readers.read_storage(p)


def test_file_with_a_single_cycle(tmp_path):
    period = 1.1
    t0 = 0.03 * period  # the synthetic right heel strike
    t = t0 + np.linspace(0, period, 67)
    clip = readers.read_storage(write_mot(tmp_path / "one.mot", TUTORIAL_COLUMNS, t, walk_deg(t, TUTORIAL_COLUMNS)))
    assert preprocess.single_cycle(clip)
    (cycle,) = preprocess.cycles_from_clip(clip)
    assert cycle.stride_time_s == pytest.approx(period)
    assert cycle.stride_length_m == pytest.approx(1.3 * period, rel=1e-6)
    assert any("single gait cycle" in n for n in cycle.info.notes)
    # half a cycle, or a cycle cut mid-swing, is not taken for one
    half = readers.read_storage(write_mot(tmp_path / "h.mot", TUTORIAL_COLUMNS, t[:34], walk_deg(t[:34], TUTORIAL_COLUMNS)))
    assert not preprocess.single_cycle(half)
    mid = t + 0.5 * period
    shifted = readers.read_storage(write_mot(tmp_path / "m.mot", TUTORIAL_COLUMNS, mid, walk_deg(mid, TUTORIAL_COLUMNS)))
    with pytest.raises(GaitError, match="heel strike"):
        preprocess.cycles_from_clip(shifted)


def test_columns_mapped_through_a_model(tmp_path):
    cmap = {"knee_flex_r": ("knee_angle_r", -1.0), "hip_flex_r": ("hip_flexion_r", 1.0)}
    t = np.arange(0, 0.5, 0.01)
    v = np.column_stack([40 + 10 * t, 20 * t])
    clip = readers.read_storage(write_mot(tmp_path / "mine.mot", ["knee_flex_r", "hip_flex_r"], t, v),
                                coordinate_map=cmap)
    assert clip.info.coordinate_names == ("knee_angle_r", "hip_flexion_r")
    np.testing.assert_allclose(clip.column("knee_angle_r"), np.radians(-v[:, 0]))
    with pytest.raises(DataFormatError, match="unknown coordinate 'knee_flex_r'"):
        readers.read_storage(tmp_path / "mine.mot")


def test_cli_data_show_prints_the_notes(tmp_path, capsys):
    assert main(["data", "show", str(tutorial_like(tmp_path, nrows=211))]) == 0
    out = capsys.readouterr().out
    assert "note: warning: header declares nRows=211" in out
    assert "note: not in the file" in out and "arm_flex_r" in out
    assert "mtp_angle_r" in out
