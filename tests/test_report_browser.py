"""The report and the viewer in a real browser: Debian's chromium driven by Playwright for Python.

On a simulated boulevard survey after ``mobilemap run``: the report opened as file:// logs no
console error, fetches nothing and shows every section its products allow with the LAZ's point
count; the viewer, served by :func:`mobilemap.report.server.serve`, draws its WebGL canvas, its
legend holds the colours the points are drawn with, and a click on a known point shows the
covariance the LAZ holds for the point picked, whose ellipsoid is drawn.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not CHROMIUM.exists(), reason="no /usr/bin/chromium (apt-get install -y chromium; CI does)"
    ),
]
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
]


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    from mobilemap.pipeline.run import run_project
    from mobilemap.sim.project import simulate_project

    out = tmp_path_factory.mktemp("boulevard")
    simulate_project(out, "boulevard", seed=2, duration_s=100, camera=False, reference=False)
    run_project(out, method="ekf-rts")
    return out


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python missing")
    profile = tempfile.mkdtemp(prefix="mm-chromium-")
    with sync_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile,
            executable_path=str(CHROMIUM),
            headless=True,
            args=ARGS,
            viewport={"width": 1280, "height": 900},
        )
        yield ctx
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


def _watch(page) -> dict[str, list[str]]:
    seen: dict[str, list[str]] = {"errors": [], "failed": [], "requests": []}
    page.on("console", lambda m: seen["errors"].append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: seen["errors"].append(str(e)))
    page.on("requestfailed", lambda r: seen["failed"].append(r.url))
    page.on("request", lambda r: seen["requests"].append(r.url))
    return seen


def test_report_renders_every_section(project, browser) -> None:
    import laspy

    from mobilemap.report import write_report

    res = write_report(project)
    html = res.path.read_text()
    assert "http://" not in html.replace('href="#', "") and "https://" not in html
    page = browser.new_page()
    seen = _watch(page)
    page.goto(res.path.as_uri(), wait_until="load")
    page.wait_for_timeout(500)
    got = page.evaluate(
        """() => ({heads: [...document.querySelectorAll('h2')].map(h => h.textContent),
                   imgs: [...document.querySelectorAll('img')].filter(i => i.complete
                          && i.naturalWidth >= 100 && i.naturalHeight >= 60).length,
                   text: document.body.innerText})"""
    )
    page.close()
    assert seen["errors"] == [] and seen["failed"] == []
    assert all(u.startswith(("file:", "data:")) for u in seen["requests"]), seen["requests"]
    for want in (
        "Project and sensors",
        "Calibration",
        "Synchronisation",
        "Trajectory",
        "Cloud",
        "Accounting of the run",
    ):
        assert want in got["heads"], got["heads"]
    assert got["imgs"] >= 7  # shot sd, sync, plan, sigmas, comparison, sigma_3d, density, ...
    n = laspy.open(project / "products" / "cloud.laz").header.point_count
    spaced = f"{n:,}".replace(",", "\u202f")
    assert spaced in got["text"]
    assert "mean_mahalanobis2" in got["text"]  # errors against truth beside the sigmas


@pytest.fixture(scope="module")
def served(project, tmp_path_factory):
    from mobilemap.report.server import serve
    from mobilemap.report.viewer import export_viewer

    site = tmp_path_factory.mktemp("site")
    export_viewer(project, site)
    urls: list[str] = []
    t = threading.Thread(
        target=serve,
        args=(site, project / "products"),
        kwargs={"port": 0, "ready": urls.append},
        daemon=True,
    )
    t.start()
    for _ in range(100):
        if urls:
            break
        time.sleep(0.05)
    return urls[0], site


def _open_viewer(browser, url: str):
    page = browser.new_page()
    seen = _watch(page)
    page.goto(url, wait_until="load")
    page.wait_for_function("() => window.mmViewer && window.mmViewer.ready", timeout=60000)
    page.wait_for_timeout(300)
    return page, seen


def test_viewer_draws_and_its_legend_matches(served, browser) -> None:
    url, _ = served
    page, seen = _open_viewer(browser, url)
    assert page.evaluate("() => mmViewer.error") is None
    ctx = page.evaluate(
        "() => { const c = document.querySelector('#mm-view canvas');"
        " return !!(c.getContext('webgl2') || c.getContext('webgl')); }"
    )
    assert ctx
    png = page.locator("#mm-view canvas").screenshot()
    import io

    from matplotlib import image

    img = (image.imread(io.BytesIO(png))[..., :3] * 255).round().astype(np.int64)
    key = (img[..., 0] << 16) | (img[..., 1] << 8) | img[..., 2]
    vals, counts = np.unique(key, return_counts=True)
    assert 1 - counts.max() / key.size >= 0.02 and vals.size >= 50
    # the legend's ramp, read back from its canvas, holds each drawn point's colour
    for mode in ("sigma_3d", "elevation", "true_error"):
        page.evaluate(f"() => mmViewer.setMode('{mode}')")
        leg = page.evaluate(
            """() => { const el = document.getElementById('mm-legend');
               const c = el.querySelector('canvas');
               const d = c.getContext('2d').getImageData(0, 0, c.width, 1).data;
               return {mode: el.dataset.mode, min: +el.dataset.min, max: +el.dataset.max,
                       px: Array.from(d)}; }"""
        )
        assert leg["mode"] == mode
        ramp = np.array(leg["px"]).reshape(-1, 4)[:, :3] / 255.0
        pts = page.evaluate(
            f"""() => mmViewer.drawnSample(40).map(p => ({{
                 v: mmViewer.valueAt(p.node, p.index, '{mode}'),
                 c: mmViewer.colourAt(p.node, p.index)}}))"""
        )
        assert len(pts) == 40
        for p in pts:
            u = np.clip((p["v"] - leg["min"]) / (leg["max"] - leg["min"]), 0, 1)
            want = ramp[int(round(u * (len(ramp) - 1)))]
            assert np.allclose(p["c"], want, atol=0.035), (mode, p, want)
    page.evaluate("() => mmViewer.setMode('classification')")
    cats = page.evaluate(
        """() => Object.fromEntries([...document.querySelectorAll('#mm-legend .mm-cat')]
              .map(s => [s.dataset.value, s.dataset.colour]))"""
    )
    pts = page.evaluate(
        """() => mmViewer.drawnSample(20).map(p => ({v: mmViewer.valueAt(p.node, p.index,
              'classification'), c: mmViewer.colourAt(p.node, p.index)}))"""
    )
    for p in pts:
        h = cats[str(int(p["v"]))]
        want = [int(h[k : k + 2], 16) / 255 for k in (1, 3, 5)]
        assert np.allclose(p["c"], want, atol=1e-3)
    page.close()
    assert seen["errors"] == [] and seen["failed"] == []
    assert all(u.startswith(url) or u.startswith("data:") for u in seen["requests"])


def test_click_shows_the_covariance_the_laz_holds(served, browser, project) -> None:
    import laspy

    url, _ = served
    las = laspy.read(project / "products" / "cloud.laz")
    sid = np.asarray(las["shot_id"], np.int64)
    row = {int(s): i for i, s in enumerate(sid)}
    page, seen = _open_viewer(browser, url)
    # a known point: one the viewer draws, seen from 15 m straight above
    known = page.evaluate("() => mmViewer.drawnSample(200)")[137]
    page.evaluate(f"() => mmViewer.lookAt({known['x']}, {known['y']}, {known['z']}, 15)")
    page.wait_for_function("() => mmViewer.ready", timeout=60000)
    page.wait_for_timeout(300)
    before = page.locator("#mm-view canvas").screenshot()
    at = page.evaluate(f"() => mmViewer.screenOf({known['x']}, {known['y']}, {known['z']})")
    page.mouse.click(at["x"], at["y"])
    page.wait_for_function("() => !document.getElementById('mm-pick').hidden", timeout=20000)
    pick = json.loads(page.evaluate("() => document.getElementById('mm-pick').dataset.pick"))
    i = row[int(pick["shot_id"])]
    for k in ("sigma_x", "sigma_y", "sigma_z", "cov_xy", "cov_xz", "cov_yz", "sigma_3d"):
        assert pick[k] == pytest.approx(float(las[k][i]), rel=1e-6, abs=1e-12), k
    assert [pick["x"], pick["y"], pick["z"]] == pytest.approx(
        [float(las.x[i]), float(las.y[i]), float(las.z[i])], abs=1e-6
    )
    assert pick["gps_time"] == pytest.approx(float(las.gps_time[i]), abs=1e-6)
    # shown as GPS seconds: the LAZ holds adjusted standard GPS time (GPS s - 1e9)
    assert pick["gps_s"] == pytest.approx(float(las.gps_time[i]) + 1e9, abs=1e-5)
    # the point picked is under the click (the known one unless another projects as close)
    here = page.evaluate(f"() => mmViewer.screenOf({pick['x']}, {pick['y']}, {pick['z']})")
    assert np.hypot(here["x"] - at["x"], here["y"] - at["y"]) < 1.5
    # its ellipsoid (1 sigma x 10 by default, in #ff3366) is drawn
    after = page.locator("#mm-view canvas").screenshot()
    import io

    from matplotlib import image

    a = (image.imread(io.BytesIO(after))[..., :3] * 255).round()
    b = (image.imread(io.BytesIO(before))[..., :3] * 255).round()
    marker = np.all(np.abs(a - [255, 51, 102]) < 40, axis=-1) & ~np.all(
        np.abs(b - [255, 51, 102]) < 40, axis=-1
    )
    assert marker.sum() > 50
    text = page.locator("#mm-pick-table").inner_text()
    assert str(int(pick["shot_id"])) in text and "sigma_3d" in text
    page.close()
    assert seen["errors"] == []
