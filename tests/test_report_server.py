"""The viewer's server: its routes, what it refuses (traversal, links out), loopback, Ctrl-C."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mobilemap.report.server import LOOPBACK, Refused, resolve_request, serve


@pytest.fixture()
def site(tmp_path) -> tuple[Path, Path, Path]:
    """(project, products, site): a secret beside products/, links out of it."""
    proj = tmp_path / "proj"
    prod = proj / "products"
    s = prod / "viewer"
    (s / "static").mkdir(parents=True)
    (s / "data").mkdir()
    (s / "index.html").write_text("<html><script>1</script></html>")
    (s / "static" / "viewer.js").write_text("// js")
    (s / "data" / "cloud.json").write_text("{}")
    (prod / "calibration.toml").write_text("[boresight]\n")
    (proj / "project.toml").write_text("SECRET = 1\n")
    (prod / "link.toml").symlink_to("../project.toml")
    (prod / "up").symlink_to("..")
    (prod / "inside.toml").symlink_to("calibration.toml")
    return proj, prod, s


def _routes(prod: Path, s: Path) -> dict[str, Path]:
    return {"static": s / "static", "data": s / "data", "products": prod}


def test_resolve_serves_the_routes(site) -> None:
    _, prod, s = site
    r = _routes(prod, s)
    idx = (s / "index.html").resolve()
    assert resolve_request("/", r, idx) == idx
    assert resolve_request("/index.html?x=1", r, idx) == idx
    assert resolve_request("/static/viewer.js", r, idx) == (s / "static" / "viewer.js").resolve()
    assert resolve_request("/products/calibration.toml", r, idx).name == "calibration.toml"
    # a link that stays inside products/ is served
    assert resolve_request("/products/inside.toml", r, idx).name == "calibration.toml"


@pytest.mark.parametrize(
    ("path", "status"),
    [
        ("/../project.toml", 400),
        ("/%2e%2e/project.toml", 400),
        ("/products/..%2f..%2fproject.toml", 400),
        ("/products/%2E%2E/project.toml", 400),
        ("/products//etc/passwd", 400),
        ("//etc/passwd", 400),
        ("/products/a%5c..%5cproject.toml", 400),
        ("/products/x%00", 400),
        ("/products/link.toml", 403),
        ("/products/up/project.toml", 403),
        ("/etc/passwd", 404),
        ("/products/nothing.toml", 404),
        ("/products/viewer", 404),  # a folder is not listed
        ("/data/../../project.toml", 400),
        ("/products", 404),
    ],
)
def test_resolve_refuses(site, path, status) -> None:
    _, prod, s = site
    with pytest.raises(Refused) as exc:
        resolve_request(path, _routes(prod, s), (s / "index.html").resolve())
    assert exc.value.status == status


def _get(port: int, path: str, host: str = "") -> tuple[int, bytes]:
    host = host or f"127.0.0.1:{port}"
    with socket.create_connection((LOOPBACK, port), timeout=5) as c:
        c.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n".encode())
        data = b""
        while b := c.recv(65536):
            data += b
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split()[1]), body


def test_live_server_answers_and_refuses(site) -> None:
    proj, prod, s = site
    got: list[str] = []
    t = threading.Thread(
        target=serve, args=(s, prod), kwargs={"port": 0, "ready": got.append}, daemon=True
    )
    t.start()
    for _ in range(100):
        if got:
            break
        time.sleep(0.05)
    port = int(got[0].rsplit(":", 1)[1].strip("/"))
    assert got[0].startswith("http://127.0.0.1:")
    st, body = _get(port, "/")
    assert st == 200 and b"<script>" in body
    assert _get(port, "/products/calibration.toml") == (200, b"[boresight]\n")
    assert _get(port, "/products/calibration.toml", f"localhost:{port}")[0] == 200
    # another site's name resolving to 127.0.0.1 (DNS rebinding) is not answered
    st, body = _get(port, "/products/calibration.toml", f"evil.example:{port}")
    assert st == 403 and b"boresight" not in body
    for bad in (
        "/../project.toml",
        "/%2e%2e/project.toml",
        "/products/link.toml",
        "/products/up/project.toml",
        f"/{proj / 'project.toml'}",
    ):
        st, body = _get(port, bad)
        assert st in (400, 403, 404) and b"SECRET" not in body, bad


def test_cli_view_listens_on_loopback_and_stops_on_sigint(tmp_path) -> None:
    from mobilemap.io.las import write_las
    from mobilemap.records import Cloud

    proj = tmp_path / "p"
    (proj / "products").mkdir(parents=True)
    (proj / "project.toml").write_text('version = 1\nname = "t"\ngps_week = 2000\n')
    rng = np.random.default_rng(1)  # test data only
    n = 2000
    write_las(
        proj / "products" / "cloud.laz",
        Cloud(
            xyz_m=rng.uniform(0, 50, (n, 3)) + [651000.0, 6861000.0, 0.0],
            shot_id=np.arange(n, dtype=np.uint32),
            cov6_m2=np.tile([1e-4, 1e-4, 4e-4, 0.0, 0.0, 0.0], (n, 1)),
            sigma_3d_m=np.full(n, 0.0245),
            crs_wkt="",
        ),
    )
    s = socket.socket()
    s.bind((LOOPBACK, 0))
    port = s.getsockname()[1]
    s.close()
    exe = Path(sys.executable).with_name("mobilemap")
    p = subprocess.Popen(
        [str(exe), "view", str(proj), "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        # started with SIGINT ignored, as a background job of a script (or a pytest-xdist
        # worker) starts it: Ctrl-C must stop it all the same
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        for _ in range(300):
            try:
                socket.create_connection((LOOPBACK, port), timeout=0.5).close()
                break
            except OSError:
                time.sleep(0.1)
        st, body = _get(port, "/")
        assert st == 200 and b"viewer.js" in body
        st, _ = _get(port, "/data/cloud.json")
        assert st == 200
        # listening sockets on this port: loopback only (/proc/net/tcp, little-endian hex)
        rows = [r.split() for r in Path("/proc/net/tcp").read_text().splitlines()[1:]]
        addrs = [
            r[1].split(":")[0] for r in rows if int(r[1].split(":")[1], 16) == port and r[3] == "0A"
        ]
        assert addrs == ["0100007F"]
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=30)  # generous: CI runs it beside the other tests
        assert p.returncode == 0 and b"Traceback" not in err, err
        with pytest.raises(OSError):
            socket.create_connection((LOOPBACK, port), timeout=1).close()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
