"""Nothing stale (issue 10 item 3): each input file and each setting, changed in turn, reruns
exactly the stages downstream of it.

One small simulated survey (boulevard, seed 3, 30 s: a fixture, not tuned) is run once; then one
change at a time is made to it and the project is run again. A stage reruns when one of its own
inputs changed, or when a product it reads (``calibration.toml``, ``shots.npz``, the trajectory)
was rewritten with other bytes; every other stage must come from the cache. Each change is also
checked to move the product it should move, so that a cache that reran nothing would fail.
"""

from __future__ import annotations

import csv
import hashlib
import re
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from mobilemap.io.ahrs440_tables import A1, crc16_ccitt
from mobilemap.io.nmea import nmea_checksum
from mobilemap.io.ubx import ubx_checksum
from mobilemap.pipeline.run import run_project
from mobilemap.sim.project import simulate_project

pytestmark = pytest.mark.slow

STAGES = ("calibration", "sync", "trajectory", "georeference")
#: the products each stage reads from an upstream stage (the method's trajectory for "traj")
READS = {
    "sync": ("calibration.toml",),
    "trajectory": ("calibration.toml",),
    "georeference": ("calibration.toml", "shots.npz", "traj"),
}


def _digest(p: Path) -> str | None:
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None


def _products(root: Path, method: str) -> dict[str, str | None]:
    out = root / "products"
    names = ("calibration.toml", "shots.npz", "sync.json", "photos.csv", "cloud.laz")
    d = {n: _digest(out / n) for n in names}
    d["traj"] = _digest(out / f"trajectory-{method}.npz")
    return d


def _edit_toml(path: Path, table: str, key: str, value: object) -> None:
    doc = tomllib.loads(path.read_text())
    t = doc
    for part in table.split(".") if table else ():
        t = t.setdefault(part, {})
    t[key] = value
    path.write_text(tomli_w.dumps(doc))


def _shift_csv(path: Path, column: str, delta: float) -> None:
    rows = list(csv.reader(path.open(newline="")))
    j = rows[0].index(column)
    for r in rows[1:]:
        dec = len(r[j].split(".")[1]) if "." in r[j] else 0
        r[j] = f"{float(r[j]) + delta:.{dec}f}"
    with path.open("w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows(rows)


def _nudge_ahrs(root: Path) -> None:
    """z rate of the middle AHRS packet + 200 counts, its CRC rewritten (offsets unchanged)."""
    p = root / "raw" / "ahrs.bin"
    data = bytearray(p.read_bytes())
    rows = list(csv.DictReader((root / "raw" / "ahrs_arrival.csv").open()))
    off = int(rows[len(rows) // 2]["byte_offset"])
    n, at = data[off + 4], off + 5 + A1.offsets["zRateCorrected"]
    rate = int.from_bytes(data[at : at + 2], "big", signed=True)
    data[at : at + 2] = (rate + 200).to_bytes(2, "big", signed=True)
    data[off + 5 + n : off + 7 + n] = crc16_ccitt(data[off + 2 : off + 5 + n]).to_bytes(2, "big")
    p.write_bytes(bytes(data))


def _nudge_nmea(root: Path) -> None:
    """Height of the middle GGA sentence + 0.5 m, same length and a valid checksum."""
    p = root / "raw" / "rtk.nmea"
    lines = p.read_bytes().decode("ascii").split("\n")
    gga = [i for i, ln in enumerate(lines) if ln.startswith("$GPGGA")]
    i = gga[len(gga) // 2]
    body = lines[i][1:].split("*")[0].split(",")
    dec = len(body[9].split(".")[1])
    new = f"{float(body[9]) + 0.5:.{dec}f}"
    assert len(new) == len(body[9])
    body[9] = new
    text = ",".join(body)
    lines[i] = f"${text}*{nmea_checksum(text):02X}" + ("\r" if lines[i].endswith("\r") else "")
    p.write_bytes("\n".join(lines).encode("ascii"))


def _nudge_ubx(root: Path) -> None:
    """Latitude of the middle NAV-POSLLH frame + 1e-4 deg, its checksum rewritten."""
    p = root / "raw" / "hs.ubx"
    data = bytearray(p.read_bytes())
    frames, i = [], 0
    while i < len(data):
        n = int.from_bytes(data[i + 4 : i + 6], "little")
        if data[i + 2 : i + 4] == b"\x01\x02":
            frames.append(i)
        i += 8 + n
    f = frames[len(frames) // 2]
    lat = int.from_bytes(data[f + 14 : f + 18], "little", signed=True)
    data[f + 14 : f + 18] = (lat + 1000).to_bytes(4, "little", signed=True)
    n = int.from_bytes(data[f + 4 : f + 6], "little")
    data[f + 6 + n : f + 8 + n] = ubx_checksum(bytes(data[f + 2 : f + 6 + n]))
    p.write_bytes(bytes(data))


def _shift_pcap(root: Path, delta_s: float) -> None:
    """Every packet's capture time (the laptop's stamp) + ``delta_s``."""
    p = root / "raw" / "scanner.pcap"
    data = bytearray(p.read_bytes())
    magic = int.from_bytes(data[:4], "little")
    assert magic in (0xA1B2C3D4, 0xA1B23C4D), hex(magic)  # little-endian, us or ns
    unit = 1e6 if magic == 0xA1B2C3D4 else 1e9
    i = 24
    while i < len(data):
        sec = int.from_bytes(data[i : i + 4], "little")
        frac = int.from_bytes(data[i + 4 : i + 8], "little") + round(delta_s * unit)
        sec, frac = sec + frac // int(unit), frac % int(unit)
        data[i : i + 8] = sec.to_bytes(4, "little") + frac.to_bytes(4, "little")
        i += 16 + int.from_bytes(data[i + 8 : i + 12], "little")
    p.write_bytes(bytes(data))


def _touch_photo(root: Path) -> None:
    p = root / "raw" / "photos" / "IMG_0002.png"
    p.write_bytes(p.read_bytes() + b"\0")  # trailing bytes after IEND: still the same image


def _latency(root: Path) -> None:
    p = root / "raw" / "calibration.toml"
    t = p.read_text()
    t2 = re.sub(
        r"(?m)^scanner_latency_s = ([0-9.e-]+)",
        lambda m: f"scanner_latency_s = {float(m.group(1)) + 0.002!r}",
        t,
    )
    assert t2 != t
    p.write_text(t2)


Edit = Callable[[Path], None]
#: (what changes, the edit, the stages that read it directly, a product it must move or None,
#: the run's method). The trajectory step loads the project itself, so its key takes every [raw]
#: file and [sensors] table the scanner, photos and clock stamps do not own (the AHRS baud too).
CHANGES: list[tuple[str, Edit, set[str], str | None, str]] = [
    ("[options.georeference] range_sd_per_m",
     lambda r: _edit_toml(r / "project.toml", "options.georeference", "range_sd_per_m", 2e-4),
     {"georeference"}, "cloud.laz", "ekf-rts"),
    ("[options.trajectory] gnss_sd_scale",
     lambda r: _edit_toml(r / "project.toml", "options.trajectory", "gnss_sd_scale", 1.5),
     {"trajectory"}, "traj", "ekf-rts"),
    ("[options.sync] ahrs_logger_delay_s",
     lambda r: _edit_toml(r / "project.toml", "options.sync", "ahrs_logger_delay_s", 0.012),
     {"sync"}, "shots.npz", "ekf-rts"),
    ("[crs] output",
     lambda r: _edit_toml(r / "project.toml", "crs", "output", "EPSG:32632"),
     {"georeference"}, "cloud.laz", "ekf-rts"),
    ("[sensors.ahrs] baud",
     lambda r: _edit_toml(r / "project.toml", "sensors.ahrs", "baud", 57600),
     {"sync", "trajectory"}, "shots.npz", "ekf-rts"),
    ("raw/calibration.toml scanner_latency_s", _latency, set(STAGES), "shots.npz", "ekf-rts"),
    ("raw/ahrs_arrival.csv", lambda r: _shift_csv(r / "raw" / "ahrs_arrival.csv", "t_pc_s", 0.05),
     {"sync"}, "shots.npz", "ekf-rts"),
    # the laptop clock is fitted on the AHRS ("auto"): the ZDA stamps only cross-check it
    ("raw/rtk_arrival.csv", lambda r: _shift_csv(r / "raw" / "rtk_arrival.csv", "t_pc_s", 0.05),
     {"sync"}, None, "ekf-rts"),
    ("raw/photos/times.csv",
     lambda r: _shift_csv(r / "raw" / "photos" / "times.csv", "t_pc_s", 0.2),
     {"sync"}, "photos.csv", "ekf-rts"),
    ("raw/photos/IMG_0002.png", _touch_photo, {"sync"}, None, "ekf-rts"),
    ("raw/scanner.pcap", lambda r: _shift_pcap(r, 0.05), {"sync"}, "shots.npz", "ekf-rts"),
    ("raw/ahrs.bin", _nudge_ahrs, {"sync", "trajectory"}, "traj", "ekf-rts"),
    ("raw/rtk.nmea", _nudge_nmea, {"sync", "trajectory"}, "traj", "ekf-rts"),
    ("raw/hs.ubx", _nudge_ubx, {"trajectory"}, None, "ekf-rts"),
    ("raw/camera.toml (read by no stage yet)",
     lambda r: (r / "raw" / "camera.toml").write_text(
         (r / "raw" / "camera.toml").read_text() + "\n# edited\n"),
     set(), None, "ekf-rts"),
    ("run(method='ekf')", lambda r: None, {"trajectory"}, "cloud.laz", "ekf"),
]  # fmt: skip


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cache")
    simulate_project(out, "boulevard", seed=3, duration_s=30)
    return out


def _expected(direct: set[str], before: dict, after: dict) -> set[str]:
    """The stages that must rerun: those reading the change, and those whose upstream product
    was rewritten with other bytes."""
    moved = {k for k in before if before[k] != after[k]}
    return {s for s in STAGES if s in direct or any(p in moved for p in READS.get(s, ()))}


def test_each_change_reruns_exactly_its_downstream_stages(project):
    first = run_project(project)
    assert not any(s.cached for s in first.stages)
    again = run_project(project)
    assert [s.cached for s in again.stages] == [True] * 4

    for what, edit, direct, must_move, method in CHANGES:
        before = _products(project, method)
        edit(project)
        res = run_project(project, method=method)  # type: ignore[arg-type]
        after = _products(project, method)
        ran = {s.stage for s in res.stages if not s.cached}
        assert ran == _expected(direct, before, after), what
        if must_move is not None:
            assert before[must_move] != after[must_move], f"{what}: {must_move} unchanged"
        # a second run finds everything fresh
        assert all(s.cached for s in run_project(project, method=method).stages), what  # type: ignore[arg-type]


def test_moved_shots_follow_the_edit(project):
    """The cached shots are those of the current files: a 0.05 s shift of every scanner packet's
    stamp moves every shot time by 0.05 s (not a stale product)."""
    run_project(project)
    t0 = np.load(project / "products" / "shots.npz")["t_gps_s"]
    _shift_pcap(project, 0.05)
    run_project(project)
    t1 = np.load(project / "products" / "shots.npz")["t_gps_s"]
    ok = np.isfinite(t0) & np.isfinite(t1)
    assert ok.sum() > 0.9 * t0.size
    np.testing.assert_allclose(np.median(t1[ok] - t0[ok]), 0.05, atol=2e-3)
