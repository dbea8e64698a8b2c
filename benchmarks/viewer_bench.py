"""The viewer's level of detail on a 10-minute survey's worth of points, and the decimation on load.

Prints ``<name> <value> <unit>`` lines:

- ``viewer_export_s`` s: a synthetic street cloud of ``--points`` points (default 700,000, about
  a 10-minute survey) written as LAZ, read back and cut into the octree the page loads
  (:func:`mobilemap.report.viewer_data.read_viewer_points` + ``write_viewer_data``);
  ``viewer_nodes`` and ``viewer_depth``: its nodes and levels;
- ``viewer_decimated_read`` Mpts/s: the same file read with ``max_points`` a tenth of it (the
  decimation on load of a big cloud: chunks of 1 M points, each kept with probability max/N);
  ``viewer_100M_open_estimate`` s: 100 M points at that rate;
- with /usr/bin/chromium and Playwright: ``viewer_ready_s`` s from the page's load to every node
  of the view loaded, ``viewer_points_drawn`` (the default budget is 1.5 M), ``viewer_frame_ms``
  ms per frame while orbiting (20 frames, each read back: SwiftShader, the CPU renderer of
  headless chromium without GPU; a GPU draws these in a few ms) and ``viewer_frame_moving_ms``
  with the budget of a moving camera set to 150,000 points (the page adapts it to the frame
  rate while the user drags, then draws the full budget when the camera stops).
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from mobilemap.io.las import write_las
from mobilemap.records import Cloud
from mobilemap.report.server import serve
from mobilemap.report.viewer_data import read_viewer_points, write_static, write_viewer_data


def street(n: int, seed: int = 0) -> Cloud:
    """A 600 m street: the road and two facades, each point with a covariance."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 600, n)
    side = rng.integers(0, 3, n)  # 0 road, 1 and 2 facades
    y = np.where(side == 0, rng.uniform(-7, 7, n), np.where(side == 1, -9.0, 9.0))
    z = np.where(side == 0, rng.normal(0, 0.02, n), rng.uniform(0, 18, n)) + 40.0
    sig = rng.uniform(0.01, 0.08, (n, 3))
    return Cloud(
        xyz_m=np.column_stack([x + 651000.0, y + 6861000.0, z]),
        t_gps_s=1.0e9 + np.sort(rng.uniform(0, 600, n)),
        shot_id=np.arange(n, dtype=np.uint32),
        intensity=rng.integers(0, 60000, n).astype(np.uint16),
        cov6_m2=np.column_stack([sig**2, np.zeros((n, 3))]),
        sigma_3d_m=np.linalg.norm(sig, axis=1),
        classification=np.where(side == 0, 2, 6).astype(np.uint8),
        crs_wkt="",
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=700_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        laz = Path(tmp) / "cloud.laz"
        write_las(laz, street(args.points))
        t0 = time.perf_counter()
        pts = read_viewer_points(laz)
        site = Path(tmp) / "site"
        doc = write_viewer_data(pts, site / "data", title="bench")
        write_static(site, "bench")
        print(f"viewer_export_s {time.perf_counter() - t0:.2f} s")
        print(f"viewer_nodes {len(doc['nodes'])} nodes")
        print(f"viewer_depth {max(n['depth'] for n in doc['nodes']) + 1} levels")
        t0 = time.perf_counter()
        dec = read_viewer_points(laz, max_points=args.points // 10)
        dt = time.perf_counter() - t0
        print(f"viewer_decimated_read {args.points / dt / 1e6:.2f} Mpts/s ({len(dec)} kept)")
        print(f"viewer_100M_open_estimate {100e6 / (args.points / dt):.0f} s")
        browser(site)


def browser(site: Path) -> None:
    if not Path("/usr/bin/chromium").exists():
        print("viewer_ready_s skipped: no /usr/bin/chromium")
        return
    from playwright.sync_api import sync_playwright

    urls: list[str] = []
    threading.Thread(
        target=serve,
        args=(site, site),
        kwargs={"port": 0, "ready": urls.append},
        daemon=True,
    ).start()
    while not urls:
        time.sleep(0.05)
    with sync_playwright() as pw, tempfile.TemporaryDirectory() as prof:
        ctx = pw.chromium.launch_persistent_context(
            prof,
            executable_path="/usr/bin/chromium",
            headless=True,
            args=["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader"],
            viewport={"width": 1280, "height": 900},
        )
        page = ctx.new_page()
        t0 = time.perf_counter()
        page.goto(urls[0], wait_until="load")
        page.wait_for_function("() => window.mmViewer && mmViewer.ready", timeout=300000)
        print(f"viewer_ready_s {time.perf_counter() - t0:.2f} s")
        print(f"viewer_points_drawn {page.evaluate('() => mmViewer.visibleCount')} points")
        full = page.evaluate("() => mmViewer.benchFrames(20)")
        print(f"viewer_frame_ms {full['ms']:.1f} ms ({full['points']} points drawn)")
        page.evaluate("() => mmViewer.setMovingBudget(150000)")
        mov = page.evaluate("() => mmViewer.benchFrames(20, true)")
        print(f"viewer_frame_moving_ms {mov['ms']:.1f} ms ({mov['points']} points drawn)")
        ctx.close()


if __name__ == "__main__":
    main()
