"""A finished (tiny) prediction run, its HTML report checked against the run's artefacts, its
videos decoded, and the report opened in headless Chromium."""

import base64
import io
import json
import re
import shutil
from html.parser import HTMLParser

import numpy as np
import pytest

from gaitpredict import coordinates as C
from gaitpredict.parallel.executors import SerialExecutor
from gaitpredict.predict import evaluate as E
from gaitpredict.predict import objective as O
from gaitpredict.predict.robustness import robustness
from gaitpredict.predict.run import PredictConfig, PredictionRun
from gaitpredict.report.html import write_report
from gaitpredict.sim.rollout import Rollout
from tests.conftest import write_zero_policy

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SEED = 7  # unlike every other small number in the summary, so a row showing the wrong field is seen


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    policy = write_zero_policy(root / "zero.npz")
    scen = E.ScenarioConfig(policy=policy, objective=O.ObjectiveConfig(cycles=2, scored_cycles=2))
    cfg = PredictConfig(scenario=scen, popsize=4, max_generations=1, seed=SEED)
    run = PredictionRun(cfg, root / "run")
    run.finish(run.search(SerialExecutor(), progress=False))
    robustness(root / "run", SerialExecutor(), n=3)
    # The open-loop walks all fail (every count is 0): give the counts distinct values, so that a
    # report that shows one in the other's place is caught. The report reads the file only.
    path = root / "run" / "robustness.json"
    rob = json.loads(path.read_text())
    rob.update(walked=2, constraints_held=1)
    path.write_text(json.dumps(rob))
    return root / "run"


@pytest.fixture(scope="module")
def report(finished_run, library):
    """The report (written once: rendering its video takes most of this file's time)."""
    from gaitpredict.predict.compensation import reference_cycle

    out = write_report(finished_run, c1_cycles=[reference_cycle(library[5])])  # stands in for a C1 trial
    return out, _parse(out.read_text())


class _Page(HTMLParser):
    """Tables (under the heading before each: rows of cell texts) and images (src) of a page."""

    def __init__(self):
        super().__init__()
        self.tables, self.headings, self.images, self.videos = {}, [], [], []
        self._heading, self._in_h2, self._rows, self._cell = "", False, None, None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "h2":
            self._in_h2, self._heading = True, ""
        elif tag == "table":
            self._rows = []
        elif tag == "tr" and self._rows is not None:
            self._rows.append([])
        elif tag in ("td", "th") and self._rows is not None:
            self._cell = ""
        elif tag == "img":
            self.images.append(a)
        elif tag == "video":
            self.videos.append(a)

    def handle_endtag(self, tag):
        if tag == "h2":
            self._in_h2 = False
            self.headings.append(self._heading)
        elif tag in ("td", "th") and self._cell is not None:
            self._rows[-1].append(self._cell)
            self._cell = None
        elif tag == "table":
            self.tables[self._heading.split(" (")[0].split(":")[0]] = self._rows
            self._rows = None

    def handle_data(self, data):
        if self._in_h2:
            self._heading += data
        if self._cell is not None:
            self._cell += data


def _parse(text: str) -> _Page:
    page = _Page()
    page.feed(text)
    return page


def _sig6(text: str, value: float) -> None:
    """``text`` is ``value`` written with 6 significant digits (no more, no fewer than needed)."""
    assert float(text) == pytest.approx(value, rel=5.1e-6, abs=1e-300), (text, value)
    digits = re.sub(r"e.*$", "", text).replace("-", "").replace(".", "").lstrip("0")
    assert len(digits) <= 6, text


def test_summary_rows_hold_the_run_values(finished_run, report):
    _, page = report
    pred = json.loads((finished_run / "prediction.json").read_text())
    rob = json.loads((finished_run / "robustness.json").read_text())
    config = json.loads((finished_run / "config.json").read_text())
    rows = page.tables["Summary"]
    assert rows[0] == ["item", "value"]
    summary = dict(rows[1:])
    assert len(summary) == len(rows) - 1  # no item twice

    assert summary["reference cycle"] == "C0-1"
    assert summary["policy"] == str(finished_run.parent / "zero.npz")
    assert summary["scenario"] == "knee_brace: Knee brace: right-knee flexion stopped at 20 deg"
    assert summary["modification space"] == (f"{len(pred['vector'])} parameters (pelvis_list, pelvis_ty, lumbar_bending, "
                                             "hip_adduction_l, hip_adduction_r, knee_angle_r)")
    stored, resim = summary["objective (stored / re-simulated)"].split(" / ")
    _sig6(stored, pred["objective"])
    _sig6(resim, pred["objective_reevaluated"])
    assert {k[5:] for k in summary if k.startswith("term ")} == set(pred["terms"])
    for k, v in pred["terms"].items():
        _sig6(summary[f"term {k}"], v)
    assert summary["gait cycles walked"] == f"{pred['cycles_completed']} of 2"

    (knee,) = pred["constraints"]
    row = summary["constraint: knee_angle_r minimum at least -20 deg (tolerance 1 deg)"]
    if knee["mean_scored"] is None:  # no cycle completed
        assert row == "n/a"
    else:
        m = re.fullmatch(r"(-?\d+\.\d\d) deg \(mean of the last 2 cycles; reference (-?\d+\.\d\d)\): (.*)", row)
        assert m, row
        assert float(m[1]) == pytest.approx(knee["mean_scored"], abs=0.0051)
        reference = E.load_reference("C0-1")  # the C0 minimum from the exact curves, not the report's table
        low = np.degrees(reference.evaluate(np.linspace(0, 1, 101))[0][:, C.index("knee_angle_r")].min())
        assert float(m[2]) == pytest.approx(low, abs=0.051)
        assert m[3] == ("met" if knee["violation"] == 0 else f"NOT met, {knee['violation']:.2f} deg beyond")

    assert summary["robustness"] == (f"{rob['walked']}/{rob['n']} walked 2 cycles (start phase +-"
                                     f"{round(100 * rob['jitter'])} %); every constraint held in "
                                     f"{rob['constraints_held']}")
    assert summary["robust objective phases"] == str(config["robust_phases"])
    assert summary["generations / evaluations"] == f"{pred['generations']} / {pred['evaluations']}"
    assert summary["search time"] == f"{round(pred['search_wall_s'])} s"
    assert summary["seed"] == str(SEED)
    run_info = json.loads((finished_run / "run.json").read_text())
    assert summary["git"] == str(run_info.get("git", "?"))
    assert json.loads(summary["versions"]) == run_info.get("versions", {})


def test_realism_and_compensation_rows(finished_run, report):
    _, page = report
    real = json.loads((finished_run / "prediction.json").read_text())["realism"]
    rows = page.tables["Realism of the predicted walk"]
    assert rows[0] == ["measure", "worst cycle", "mean", "limit", "holds"]
    by_measure = {r[0]: r for r in rows[1:]}
    assert list(by_measure) == list(real["worst"])  # every measure once, in order
    for k, (_, worst, mean, _, holds) in by_measure.items():
        w = real["worst"][k]
        if isinstance(w, list):
            assert [float(x) for x in worst.split("-")] == pytest.approx(w, abs=0.0051)
        else:
            assert float(worst) == pytest.approx(w, abs=0.0051) and len(worst.split(".")[1]) == 2
        if k in real["mean"]:
            assert float(mean) == pytest.approx(real["mean"][k], abs=0.0051)
        else:
            assert mean == "-"
        assert holds == {True: "yes", False: "NO"}.get(real["checks"].get(k), "-")
    verdict = [h for h in page.headings if h.startswith("Realism")]
    assert verdict == ["Realism of the predicted walk (last 2 cycles; not human-like)"] and not real["human_like"]

    comp = page.tables["What emerged"]
    assert comp[0][:2] == ["coordinate", "unit"]
    names = [r[0] for r in comp[1:]]
    assert sorted(names) == sorted(n for n in C.COORDINATES if n != "pelvis_tx")
    for r in comp[1:]:
        assert r[1] == ("m" if r[0] in C.TRANSLATIONS else "deg")
        cells = dict(zip(comp[0], r))
        # the change columns are the differences of the columns beside them (each rounded to 0.01)
        assert float(cells["range change"]) == pytest.approx(
            float(cells["range pred"]) - float(cells["range C0"]), abs=0.0151)
        assert float(cells["mean change"]) == pytest.approx(
            float(cells["mean pred"]) - float(cells["mean C0"]), abs=0.0151)


def test_embedded_figures_are_the_run_images(finished_run, report):
    from PIL import Image

    out, page = report
    html_text = out.read_text()
    assert "blue C1" in html_text and "prediction.mot" in html_text
    data = []
    for img in page.images:
        m = re.fullmatch(r"data:(image/(png|gif));base64,(.*)", img["src"], re.S)
        assert m, img["src"][:40]
        raw = base64.b64decode(m[3], validate=True)
        with Image.open(io.BytesIO(raw)) as im:
            assert im.format == m[2].upper()
            im.verify()
        data.append((m[2], raw, img["alt"]))
    figures = ["figure1", "convergence", "constraints_per_cycle", "grf"]
    assert [k for k, _, _ in data] == ["png"] * len(figures) + ["gif"]
    for name, (_, raw, _) in zip(figures, data):
        assert raw == (finished_run / "figures" / f"{name}.png").read_bytes(), name
        with Image.open(io.BytesIO(raw)) as im:
            assert im.width > 300 and im.height > 200
            px = np.asarray(im.convert("L"))
            assert px.std() > 5  # a drawn figure, not a blank canvas
    assert data[0][2].startswith("Figure 1") and data[-1][2] == "animated preview"
    fig1 = json.loads((finished_run / "figures" / "figure1.json").read_text())  # the figure's data
    assert "knee_angle_r" in fig1["coordinates"] and len(fig1["coordinates"]["knee_angle_r"]["reference"]) == 101
    assert data[-1][1] == (finished_run / "video.gif").read_bytes()
    assert page.videos and page.videos[0]["src"] == "video.webm"


def test_videos_decode_show_the_rollout_and_the_body_moves(finished_run, report):
    import imageio.v3 as iio
    from PIL import Image

    rollout = Rollout.load(finished_run / "best_rollout.npz")
    shown_s = min(rollout.steps * rollout.dt_s, 8.0)  # the report shows at most 8 s
    fps = 30
    steps_per_frame = round(1.0 / (fps * rollout.dt_s))  # whole physics steps nearest 1/30 s
    expected = -(-min(rollout.steps, round(8.0 / rollout.dt_s)) // steps_per_frame)
    assert abs(expected - shown_s * fps) <= max(1.0, 0.03 * shown_s * fps)  # about real time

    clips = {}
    for name in ("video.webm", "video.mp4"):
        frames = iio.imread(finished_run / name, index=None, plugin="FFMPEG")
        assert frames.shape == (expected, 400, 2 * 480, 3), (name, frames.shape)
        assert iio.immeta(finished_run / name, plugin="FFMPEG")["fps"] == fps
        clips[name] = frames.astype(float)
    webm, mp4 = clips["video.webm"], clips["video.mp4"]
    # both files encode the same frames (up to compression) ...
    same = np.abs(webm - mp4).mean(axis=(1, 2, 3))
    assert same.max() < 6.0, same.max()
    # ... and the frames change over the walk: in the prediction (left) and the reference (right)
    for half in (slice(0, 480), slice(480, 960)):
        moved = np.abs(webm[-1, :, half] - webm[0, :, half]).mean()
        assert moved > 4 * same.max() and moved > 1.0, moved
        steps = np.abs(np.diff(webm[:, :, half], axis=0)).mean(axis=(1, 2, 3))
        assert np.mean(steps > same.max() / 4) > 0.5  # most frames differ from the one before
    # the two tracks are different bodies: the prediction falls, the reference walks on
    assert np.abs(webm[-1, :, :480] - webm[-1, :, 480:]).mean() > 1.0

    with Image.open(finished_run / "video.gif") as gif:
        assert gif.size == (480, 200) and gif.n_frames == -(-expected // 2)
        durations = []
        for k in range(gif.n_frames):
            gif.seek(k)
            durations.append(gif.info["duration"])
    # the preview plays in real time like the videos (GIF delays are whole 10 ms)
    assert sum(durations) / 1000 == pytest.approx(expected / fps, rel=0.1), (sum(durations), expected / fps)


@pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium not installed (make system-deps)")
def test_report_loads_in_headless_chromium(report, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    out, _ = report
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        failed = []
        page.on("requestfailed", lambda r: failed.append(r.url))
        page.goto(out.as_uri())
        page.wait_for_function("() => document.querySelector('video').readyState >= 1", timeout=20000)
        images = page.evaluate("() => Array.from(document.images).map(i => [i.complete, i.naturalWidth])")
        video = page.evaluate("() => [document.querySelector('video').error, document.querySelector('video').duration,"
                              " document.querySelector('video').videoWidth]")
        page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
        browser.close()
    assert len(images) == 5 and all(ok and w > 0 for ok, w in images), images
    rollout = Rollout.load(out.parent / "best_rollout.npz")
    assert video[0] is None and not failed
    assert video[1] == pytest.approx(min(rollout.steps * rollout.dt_s, 8.0), rel=0.1) and video[2] == 960
    assert (tmp_path / "report.png").stat().st_size > 10_000
