"""Every plot function: a decodable image of the expected size, and the expected axes and lines
holding the data they were given (in the units they say)."""

import csv
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from PIL import Image

from gaitpredict import coordinates as C
from gaitpredict.report import plots

DPI = 110  # plots._save's resolution


@pytest.fixture()
def figures(monkeypatch):
    """The figures the plot functions close, kept open for inspection."""
    kept = []
    close = plots.plt.close
    monkeypatch.setattr(plots.plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    for f in kept:
        close(f)


def _png(path, size_in):
    with Image.open(path) as im:
        assert im.format == "PNG"
        im.verify()
    with Image.open(path) as im:
        assert im.size == (round(size_in[0] * DPI), round(size_in[1] * DPI))
        assert np.asarray(im.convert("L")).std() > 5  # something is drawn


def _lines(ax):
    return [ln for ln in ax.get_lines()]


def _write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def test_figure1_lines_per_panel(tmp_path, figures, library):
    from gaitpredict.predict.compensation import reference_cycle

    ref = reference_cycle(library[0])
    preds = np.stack([reference_cycle(library[k]) for k in (1, 2, 3)])
    preds[1, 40] = np.nan  # a failed prediction: skipped
    c1 = [reference_cycle(library[4])]
    names = ["knee_angle_r", "hip_flexion_r", "pelvis_ty", "ankle_angle_l", "lumbar_bending"]
    out = plots.plot_figure1(ref, preds, names, tmp_path / "f1.png", c1=c1,
                             limits={"knee_angle_r": [("at least -20", -20.0)]})
    _png(out, (3.6 * 4, 2.7 * 2))
    (fig,) = figures
    axes = fig.axes
    assert len(axes) == 8 and [ax.axison for ax in axes] == [True] * 5 + [False] * 3
    x = np.linspace(0, 100, 101)
    for ax, name in zip(axes, names):
        j = C.index(name)
        scale = 1.0 if name in C.TRANSLATIONS else 180 / np.pi
        lines = _lines(ax)
        assert ax.get_title() == name
        assert ax.get_ylabel() == ("m" if name in C.TRANSLATIONS else "deg")
        extra = 1 if name == "knee_angle_r" else 0  # the flexion limit
        assert len(lines) == 2 + 1 + 1 + extra  # two finite predictions, one C1, the reference
        preds_drawn = [ln for ln in lines if ln.get_color() == "tab:red"]
        assert len(preds_drawn) == 2
        for ln, k in zip(preds_drawn, (0, 2)):
            np.testing.assert_allclose(ln.get_xdata(), x)
            np.testing.assert_allclose(ln.get_ydata(), scale * preds[k][:, j])
        (green,) = [ln for ln in lines if ln.get_color() == "tab:green"]
        np.testing.assert_allclose(green.get_ydata(), scale * ref[:, j])
        (blue,) = [ln for ln in lines if ln.get_color() == "tab:blue"]
        np.testing.assert_allclose(blue.get_ydata(), scale * c1[0][:, j])
    limit = [ln for ln in _lines(axes[0]) if ln.get_linestyle() == "--"]
    assert len(limit) == 1 and np.all(np.asarray(limit[0].get_ydata()) == -20.0)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["prediction", "C1", "C0", "limit"]
    assert [t.get_text() for t in axes[0].texts] == ["at least -20"]


def test_convergence_and_svg(tmp_path, figures):
    rows = [{"generation": g, "best_objective": 100.0 / g, "gen_median": 200.0 / g, "gen_best_failure_term": 1.0 / g,
             "best_failure": 0.5 / g, "gen_best_constraints": 3.0 - g / 10, "best_constraints": 2.0 - g / 10}
            for g in range(1, 6)]
    csv_path = _write_csv(tmp_path / "generations.csv", rows)
    _png(plots.plot_convergence(csv_path, tmp_path / "conv.png"), (14, 3.6))
    fig = figures[-1]
    assert len(fig.axes) == 3 and fig.axes[0].get_yscale() == "log"
    keys = [("best_objective", "gen_median"), ("gen_best_failure_term", "best_failure"),
            ("gen_best_constraints", "best_constraints")]
    for ax, pair in zip(fig.axes, keys):
        lines = _lines(ax)
        assert len(lines) == 2
        for ln, key in zip(lines, pair):
            np.testing.assert_array_equal(ln.get_xdata(), [1, 2, 3, 4, 5])
            expected = [r[key] + (1e-6 if ax is fig.axes[0] else 0.0) for r in rows]
            np.testing.assert_allclose(ln.get_ydata(), expected)
    # the format follows the extension: an SVG of the figure's size in points
    svg = plots.plot_convergence(csv_path, tmp_path / "conv.svg")
    root = ET.parse(svg).getroot()
    assert root.tag.endswith("svg")
    assert float(root.get("width").removesuffix("pt")) == pytest.approx(14 * 72)
    assert float(root.get("height").removesuffix("pt")) == pytest.approx(3.6 * 72)
    assert len(root.findall(".//{http://www.w3.org/2000/svg}path")) > 10


def test_constraints_per_cycle(tmp_path, figures):
    knee = {"description": "knee_angle_r minimum at least -20 deg", "per_cycle": [-55.0, -40.0, -30.5, -22.0],
            "limit": -20.0, "reference": -60.0}
    hip = {"description": "hip_flexion_r peak at most 15 deg", "per_cycle": [20.0, 14.0], "limit": 15.0,
           "reference": 31.0}
    _png(plots.plot_constraints_per_cycle([knee, hip], tmp_path / "k.png"), (14, 3.4))
    axes = figures[-1].axes
    assert len(axes) == 2
    for ax, c in zip(axes, (knee, hip)):
        pred, ref, limit = _lines(ax)
        np.testing.assert_array_equal(pred.get_xdata(), np.arange(1, len(c["per_cycle"]) + 1))  # cycles from 1
        np.testing.assert_array_equal(pred.get_ydata(), c["per_cycle"])
        assert pred.get_marker() == "o" and ax.get_title() == c["description"]
        assert set(ref.get_ydata()) == {c["reference"]} and set(limit.get_ydata()) == {c["limit"]}


@pytest.mark.parametrize("measured", [None, np.ones(101), np.ones((3, 51))])
def test_grf(tmp_path, figures, measured):
    grid = np.linspace(0, 1, 101)
    sim = np.stack([np.sin(np.pi * grid), np.cos(np.pi * grid) ** 2], axis=1)
    _png(plots.plot_grf(sim, measured, tmp_path / "g.png"), (7, 3.4))
    (ax,) = figures[-1].axes
    lines = _lines(ax)
    n_measured = 0 if measured is None else np.atleast_2d(measured).shape[0]
    assert len(lines) == 2 + n_measured
    np.testing.assert_allclose(lines[0].get_ydata(), sim[:, 0])
    np.testing.assert_allclose(lines[1].get_ydata(), sim[:, 1])
    for ln in lines[2:]:
        assert ln.get_xdata()[0] == 0 and ln.get_xdata()[-1] == 100  # measured cycles span 0..100 %
    assert len(ax.get_legend().get_texts()) == 2 + (n_measured > 0)


def test_training_curves_continue_across_files(tmp_path, figures):
    def metrics(name, steps, ret):
        (tmp_path / name).mkdir()
        return _write_csv(tmp_path / name / "metrics.csv", [
            {"steps": s, "charts/episode_return": r, "charts/episode_length_s": r / 10, "charts/episode_cycles": r / 20}
            for s, r in zip(steps, ret)])

    a = metrics("run", [1e6, 2e6, 3e6], [1.0, 2.0, 3.0])
    b = metrics("finetune", [5e5, 1e6], [4.0, 5.0])
    _png(plots.plot_training([a, b], tmp_path / "t.png"), (14, 3.4))
    fig = figures[-1]
    assert len(fig.axes) == 3
    for ax, scale in zip(fig.axes, (1.0, 10.0, 20.0)):
        first, second = _lines(ax)
        np.testing.assert_allclose(first.get_xdata(), [1, 2, 3])  # millions of steps
        np.testing.assert_allclose(second.get_xdata(), [3.5, 4.0])  # after the first run's end
        np.testing.assert_allclose(second.get_ydata(), np.array([4.0, 5.0]) / scale)
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["run", "finetune"]
    _png(plots.plot_training(a, tmp_path / "one.png"), (14, 3.4))  # one file, no legend
    assert fig.axes[0].get_legend() is not None and figures[-1].axes[0].get_legend() is None


def test_cycles_one_panel_per_coordinate(tmp_path, figures, library):
    from gaitpredict.data.artefacts import ClipInfo, GaitCycle

    cycles = []
    for k in (0, 1):
        curves = library[k]
        phase = np.arange(100) / 100
        values = curves.evaluate(phase)[0]
        values[:, C.index("pelvis_tx")] -= curves.stride_length_m * phase  # GaitCycle: periodic deviation
        info = ClipInfo(source="test", subject="s", trial=f"trial{k}", coordinate_names=C.COORDINATES,
                        units=tuple("m" if n in C.TRANSLATIONS else "rad" for n in C.COORDINATES))
        cycles.append(GaitCycle(info, values, curves.stride_time_s, curves.stride_length_m, np.zeros(29)))
    _png(plots.plot_cycles(cycles, tmp_path / "c.png"), (18, 2.3 * 5))
    fig = figures[-1]
    used = [ax for ax in fig.axes if ax.axison]
    assert len(fig.axes) == 30 and len(used) == len(C.COORDINATES)
    for ax, name in zip(used, C.COORDINATES):
        assert ax.get_title() == name and len(_lines(ax)) == 2
    knee = used[C.index("knee_angle_r")]
    np.testing.assert_allclose(_lines(knee)[1].get_ydata(), np.degrees(cycles[1].column("knee_angle_r")))
    tx = _lines(used[C.index("pelvis_tx")])[0].get_ydata()  # steady progression added back
    np.testing.assert_allclose(tx, library[0].evaluate(np.arange(100) / 100)[0][:, C.index("pelvis_tx")], atol=1e-12)
    assert [t.get_text() for t in used[0].get_legend().get_texts()] == ["trial0", "trial1"]


def test_figure1_data_is_what_the_figure_plots(library):
    from gaitpredict.predict.compensation import reference_cycle

    ref = reference_cycle(library[0])
    preds = np.stack([reference_cycle(library[k]) for k in (1, 2, 3)])
    preds[1, 40] = np.nan  # a failed prediction: left out
    data = plots.figure1_data(ref, preds, ["knee_angle_r", "pelvis_ty"], "13th")
    assert data["cycle"] == "13th" and data["predictions"] == 2
    knee, height = data["coordinates"]["knee_angle_r"], data["coordinates"]["pelvis_ty"]
    assert knee["unit"] == "deg" and height["unit"] == "m"
    j = C.index("knee_angle_r")
    both = np.degrees(preds[[0, 2], :, j])
    np.testing.assert_allclose(knee["reference"], np.degrees(ref[:, j]), atol=1e-4)
    np.testing.assert_allclose(knee["mean"], both.mean(axis=0), atol=1e-4)
    np.testing.assert_allclose(knee["sd"], both.std(axis=0), atol=1e-4)
    np.testing.assert_allclose(knee["low"], both.min(axis=0), atol=1e-4)
    np.testing.assert_allclose(knee["high"], both.max(axis=0), atol=1e-4)
    none = plots.figure1_data(ref, preds[:0], ["knee_angle_r"], "first")
    assert none["predictions"] == 0 and "mean" not in none["coordinates"]["knee_angle_r"]
