"""A finished (tiny) prediction run, its HTML report, opened in headless Chromium."""

import shutil

import pytest

from gaitpredict.parallel.executors import SerialExecutor
from gaitpredict.predict import evaluate as E
from gaitpredict.predict import objective as O
from gaitpredict.predict.robustness import robustness
from gaitpredict.predict.run import PredictConfig, PredictionRun
from gaitpredict.report.html import write_report
from tests.conftest import write_zero_policy

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    policy = write_zero_policy(root / "zero.npz")
    scen = E.ScenarioConfig(policy=policy, objective=O.ObjectiveConfig(cycles=2))
    cfg = PredictConfig(scenario=scen, popsize=4, max_generations=1)
    run = PredictionRun(cfg, root / "run")
    run.finish(run.search(SerialExecutor(), progress=False))
    robustness(root / "run", SerialExecutor(), n=3)
    return root / "run"


def test_report_written_with_figures_and_video(finished_run, library):
    from gaitpredict.predict.compensation import reference_cycle

    out = write_report(finished_run, c1_cycles=[reference_cycle(library[5])])  # stands in for a C1 trial
    html = out.read_text()
    assert "blue C1" in html
    for part in ("Summary", "Figure 1", "What emerged", "video.webm", "prediction.mot", "robustness"):
        assert part in html
    assert (finished_run / "video.webm").stat().st_size > 1000
    assert (finished_run / "figures" / "figure1.png").is_file()


@pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium not installed (make system-deps)")
def test_report_loads_in_headless_chromium(finished_run, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    out = write_report(finished_run)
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
        video_error = page.evaluate("() => document.querySelector('video').error")
        page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
        browser.close()
    assert images and all(ok and w > 0 for ok, w in images), images
    assert video_error is None and not failed
    assert (tmp_path / "report.png").stat().st_size > 10_000
