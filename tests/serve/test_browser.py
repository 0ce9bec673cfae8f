"""The real page in headless Chromium (Debian's, WebGL through SwiftShader): it loads without console
errors, a short prediction is started from the form, progress events arrive (in a second tab too),
the 3D view draws pixels that change between frames, the plots appear and a download is a valid .mot;
a several-seeds run in the folder shows with the seeds' spread shaded on its plots."""

import io
import os
import shutil

import numpy as np
import pytest

from tests.serve.conftest import SHORT

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]


def launch(p):
    return p.chromium.launch(executable_path=CHROMIUM, args=ARGS)


def canvas_pixels(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.locator("#viewer").screenshot())).convert("RGB")).astype(int)


def start_from_form(page, values: dict) -> None:
    page.click("#form summary:has-text('Search')")  # the search's section starts folded
    for key, value in values.items():
        page.fill(f'#form [data-key="{key}"]', str(value))
    page.click("#start")


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium not installed (make system-deps)")
def test_page_predicts_and_shows_the_gait(live, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    with playwright.sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        errors = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(live.url)
        page.wait_for_selector("body[data-ready='1']", timeout=60000)
        assert page.locator('#form [data-key="condition.stops.0.min_deg"]').input_value() == "-20"
        assert page.locator("#form input[type=range]").count() > 0  # the brace angle is a slider
        assert errors == [], errors
        # listen to the same event stream as the page, to count what arrives
        page.evaluate("""() => { window.seen = []; const es = new EventSource('/api/events');
                                 es.onmessage = (m) => window.seen.push(JSON.parse(m.data)); }""")
        start_from_form(page, SHORT)
        page.wait_for_function("() => document.querySelector('#message').textContent.includes('started')", timeout=30000)
        run_id = page.locator("#message").text_content().split(":")[0]
        # a second tab shows the same job's progress
        other = browser.new_page(viewport={"width": 1400, "height": 1000})
        other.goto(live.url)
        other.wait_for_function(f"() => document.querySelector('#progress').textContent.includes('{run_id}')", timeout=60000)
        other.close()
        page.wait_for_function("() => document.querySelectorAll('#fig1 svg').length >= 6", timeout=240000)
        seen = page.evaluate("() => window.seen")
        mine = [e for e in seen if e["run"] == run_id]
        assert any(e["state"] == "running" and e.get("generation", 0) >= 1 and "best_objective" in e for e in mine), mine
        assert mine[-1]["state"] == "finished" and mine[-1]["generation"] == 2
        # the plots: reference and prediction curves, with the brace's stop as a marker line
        assert page.locator("#fig1 svg path.series").count() >= 12
        assert page.locator("#grf svg").count() == 2
        # the 3D view: non-blank, and moving
        page.wait_for_timeout(500)
        a = canvas_pixels(page)
        assert len(np.unique(a.reshape(-1, 3), axis=0)) > 50, "the 3D view is blank"
        for _ in range(12):  # software WebGL on a loaded machine may skip frames: look for a while
            page.wait_for_timeout(400)
            b = canvas_pixels(page)
            if (np.abs(a - b).sum(axis=2) > 30).sum() > 100:
                break
        assert (np.abs(a - b).sum(axis=2) > 30).sum() > 100, "the 3D view does not move"
        # tinted geoms of both walkers are drawn (prediction red, reference green)
        assert ((a[..., 0] > 150) & (a[..., 1] < 120)).sum() > 50 and ((a[..., 1] > 120) & (a[..., 0] < 120)).sum() > 50
        assert errors == [], errors
        # a download from the page's own link is a .mot the strict reader accepts
        href = page.locator('#downloads a[href$="prediction.mot"]').get_attribute("href")
        response = page.request.get(live.url + href)
        assert response.ok
        path = tmp_path / "prediction.mot"
        path.write_bytes(response.body())
        from gaitpredict.data.readers import read_storage

        clip = read_storage(path)
        assert clip.values.shape[0] > 10 and "knee_angle_r" in clip.info.coordinate_names
        report = page.request.get(live.url + page.locator('#downloads a[href$="report.html"]').get_attribute("href"))
        assert report.ok and "<h1>Gait prediction" in report.text()  # written when first asked for
        shot = os.environ.get("GAITPREDICT_SCREENSHOT")
        page.screenshot(path=shot or str(tmp_path / "page.png"), full_page=False)
        # a several-seeds run written into the folder is listed; shown, its plots shade the seeds' spread
        from gaitpredict.cli import main

        assert main(["predict", "--scenario", "afo_right", "--seeds", "2", "--run-dir", str(live.runs / "multi"),
                     "--set", "cycles=3", "--set", "scored_cycles=2", "--set", "objective.heading.weight=0",
                     "--set", "search.popsize=4", "--set", "search.max_generations=1", "--no-robustness", "--no-report",
                     "--executor", "serial"]) == 0
        page.reload()
        page.wait_for_selector("body[data-ready='1']", timeout=60000)
        page.click("tr[data-run='multi'] button.show")
        page.wait_for_function("() => document.querySelectorAll('#fig1 svg path.band').length >= 6", timeout=60000)
        assert "2 searches (seeds 1, 2)" in page.locator("#summary").text_content()
        assert "(2 seeds)" in page.locator("tr[data-run='multi']").text_content()
        assert errors == [], errors
        browser.close()
