"""Photo GPS times (thesis 11.2): EXIF reading and writing, file times, the photo step.

The statistical checks use photos written by the simulated camera with the laptop clock known
exactly (a ClockModel built from the simulator's LaptopClock, zero covariance), so that the
normalised errors test the resolution and camera-clock terms; the project-level checks use the
clock that run_sync fits.
"""

from __future__ import annotations

import re
import shutil
import struct
import tomllib
import warnings
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from mobilemap.errors import ConfigError, MissingInputError, ParseError
from mobilemap.io.exif import (
    build_exif,
    parse_exif,
    png_with_exif,
    read_exif,
    read_exif_times,
)
from mobilemap.io.photos_csv import read_file_times, read_photos_csv, write_photos_csv
from mobilemap.io.report import ReadWarning
from mobilemap.io.truth import read_truth_photos
from mobilemap.pipeline.photo_step import PHOTOS_CSV, photo_times_for_project
from mobilemap.project import ProjectConfig, RawFiles, load_project
from mobilemap.sim.camera import ExifSettings, draw_camera_calibration, write_photos, write_png
from mobilemap.sim.clocks import LaptopClock, draw_clock
from mobilemap.sim.platform import build_motion, make_track, t0_gps_s
from mobilemap.sim.project import _rngs, draw_calibration, simulate_project
from mobilemap.sim.scenario import get_scenario
from mobilemap.sim.scene import build_scene
from mobilemap.sync.camera import exif2pc_s
from mobilemap.timebase import ClockModel, gps2unix

TAGS = {
    "Make": "Canon",
    "Model": "Canon EOS 5D",
    "DateTimeOriginal": "2010:04:21 12:00:05",
    "SubSecTimeOriginal": "123",
    "OffsetTimeOriginal": "+02:00",
}


def _exact_clock(lap: LaptopClock) -> ClockModel:
    """The ClockModel equal to a simulated laptop clock (no uncertainty): the laptop reads
    ``gps2unix(t) + offset + d (t - t0)``, so ``t = t0 + (pc - pc0) / (1 + d)``."""
    d = lap.drift_ppm * 1e-6
    pc0 = float(gps2unix(lap.t0_gps_s)) + lap.offset_s
    return ClockModel(
        offset_s=lap.t0_gps_s - pc0,
        drift=1.0 / (1.0 + d) - 1.0,
        t_ref_pc_s=pc0,
        cov=np.zeros((2, 2)),
        residual_rms_s=0.0,
        n_used=2,
        n_rejected=0,
    )


def _truth_times(root: Path) -> dict[str, float]:
    return read_truth_photos(root / "truth" / "photos.csv")


def _cfg(**options: object) -> ProjectConfig:
    return ProjectConfig(
        gps_week=1580,
        leap_seconds=15,
        raw=RawFiles(photos="raw/photos", photo_times="raw/photos/times.csv"),
        options={"sync": options} if options else {},
    )


# --- the EXIF block ----------------------------------------------------------------------------


@pytest.mark.parametrize("bo", ["<", ">"])
def test_exif_round_trip_and_pillow_reads_it(tmp_path: Path, bo: str) -> None:
    tiff = build_exif(TAGS, byteorder=bo)  # type: ignore[arg-type]
    assert tiff[:2] == (b"II" if bo == "<" else b"MM")
    assert build_exif(TAGS, byteorder=bo) == tiff  # type: ignore[arg-type]
    back = parse_exif(tiff)
    assert back == {**TAGS, "ExifVersion": b"0232"}
    png = write_png(None, np.full((4, 5, 3), 7, np.uint8), exif=tiff)
    assert png == png_with_exif(write_png(None, np.full((4, 5, 3), 7, np.uint8)), tiff)
    (tmp_path / "a.png").write_bytes(png)
    assert read_exif(tmp_path / "a.png") == {**back, "container": "png"}
    im = Image.open(tmp_path / "a.png")
    ex = im.getexif()
    sub = ex.get_ifd(0x8769)
    assert (ex[0x010F], ex[0x0110]) == ("Canon", "Canon EOS 5D")
    assert (sub[0x9003], sub[0x9291], sub[0x9011]) == ("2010:04:21 12:00:05", "123", "+02:00")
    np.testing.assert_array_equal(np.asarray(im.convert("RGB")), 7)


def test_exif_from_jpeg_and_tiff_written_by_pillow(tmp_path: Path) -> None:
    img = Image.fromarray(np.zeros((8, 8, 3), np.uint8))
    ex = Image.Exif()
    ex[0x010F] = "Canon"
    ifd = ex.get_ifd(0x8769)
    ifd[0x9003], ifd[0x9291], ifd[0x9011] = "2011:12:31 23:59:59", "45", "-03:30"
    img.save(tmp_path / "a.jpg", exif=ex)
    img.save(tmp_path / "b.tif", exif=ex)  # Pillow's TIFF writer drops the Exif IFD
    (tmp_path / "c.tif").write_bytes(build_exif(TAGS, byteorder=">"))
    r = read_exif_times(
        [tmp_path / "a.jpg", tmp_path / "b.tif", tmp_path / "c.tif"], on_error="skip"
    )
    d = r.data
    assert d.names == ("a.jpg", "c.tif") and d.container == ("jpeg", "tiff")
    assert d.datetime_original == ("2011:12:31 23:59:59", "2010:04:21 12:00:05")
    np.testing.assert_array_equal(d.utc_offset_s, [-12600.0, 7200.0])
    np.testing.assert_array_equal(d.subsec_digits, [2, 3])
    np.testing.assert_allclose(d.resolution_s, [0.01, 0.001])
    assert r.report.records == 2 and dict(r.report.rejected_by_reason) == {"missing_tag": 1}
    assert r.report.extra["rejected_files"] == [str(tmp_path / "b.tif")]
    assert dict(r.report.by_type) == {"jpeg": 1, "tiff": 1}
    # the TIFF's IFD0 is read among the image's own tags
    assert read_exif(tmp_path / "b.tif")["Make"] == "Canon"
    # 23:59:59.45 at -03:30 is 03:29:59.45 UTC the next day
    t = exif2pc_s(d.datetime_original, d.subsec_time_original, utc_offset_s=d.utc_offset_s)
    assert t[0] == pytest.approx(1325388599.45, abs=1e-6)


def _png_with_raw_exif(payload: bytes) -> bytes:
    png = write_png(None, np.zeros((2, 2), np.uint8))
    chunk = (
        struct.pack(">I", len(payload))
        + b"eXIf"
        + payload
        + struct.pack(">I", zlib.crc32(b"eXIf" + payload) & 0xFFFFFFFF)
    )
    return png[:33] + chunk + png[33:]


def test_bad_photos_name_the_file_and_the_tag(tmp_path: Path) -> None:
    files = {
        "ok.png": write_png(None, np.zeros((2, 2), np.uint8), exif=build_exif(TAGS)),
        "none.png": write_png(None, np.zeros((2, 2), np.uint8)),
        "date.png": _png_with_raw_exif(
            build_exif({**TAGS, "DateTimeOriginal": "2010:13:01 12:00:00"})
        ),
        "subsec.png": _png_with_raw_exif(build_exif({**TAGS, "SubSecTimeOriginal": "1a"})),
        "nosub.png": _png_with_raw_exif(
            build_exif({k: v for k, v in TAGS.items() if k != "SubSecTimeOriginal"})
        ),
        "zone.png": _png_with_raw_exif(build_exif({**TAGS, "OffsetTimeOriginal": "+1:00"})),
        "cut.png": _png_with_raw_exif(build_exif(TAGS)[:40]),
        "text.png": b"not an image at all",
    }
    crc = bytearray(files["ok.png"])
    crc[50] ^= 0xFF  # inside the eXIf chunk's data (it starts at byte 41)
    files["crc.png"] = bytes(crc)
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    expect = {
        "none.png": "no EXIF data",
        "date.png": "DateTimeOriginal is '2010:13:01 12:00:00'",
        "subsec.png": "SubSecTimeOriginal is '1a'",
        "nosub.png": "SubSecTimeOriginal absent",
        "zone.png": "OffsetTimeOriginal is '+1:00'",
        "cut.png": "does not fit in the 40-byte EXIF block",
        "text.png": "not a PNG, JPEG or TIFF",
        "crc.png": "CRC does not match",
    }
    for name, msg in expect.items():
        with pytest.raises(ParseError, match=re.escape(msg)) as ei:
            read_exif_times([tmp_path / name])
        assert name in str(ei.value)
    paths = [tmp_path / n for n in files]
    r = read_exif_times(paths, on_error="skip")
    assert r.data.names == ("ok.png",) and r.report.records == 1
    assert dict(r.report.rejected_by_reason) == {
        "no_exif": 1,
        "bad_value": 3,
        "missing_tag": 1,
        "corrupt": 2,
        "not_a_photo": 1,
    }
    # nothing dropped silently: every file is in the data or among the rejections
    assert set(r.report.extra["rejected_files"]) | set(r.data.paths) == {str(p) for p in paths}
    # a camera without sub-seconds can be accepted on purpose (1 s resolution)
    r = read_exif_times([tmp_path / "nosub.png"], require=("DateTimeOriginal",))
    assert r.data.subsec_time_original == (None,) and r.data.resolution_s[0] == 1.0
    with pytest.warns(ReadWarning, match="none.png"):
        read_exif_times([tmp_path / "none.png"], on_error="warn")


# --- the simulated camera against the truth, clock known ----------------------------------------


@pytest.fixture(scope="module")
def world() -> tuple:
    sc = get_scenario("boulevard", duration_s=60.0)
    assert sc.camera is not None
    rng = _rngs(11)
    track = make_track(sc, rng["track"])
    motion = build_motion(sc, rng["motion"], track=track)
    scene = build_scene(sc, track, rng["scene"])
    cal = draw_calibration(sc, rng["calibration"])
    cal = draw_camera_calibration(cal, sc.camera, np.random.default_rng(3))
    # small images, a photo every 0.2537 s: the stamps' fractions of a second cover the ticks
    cam = replace(sc.camera, interval_s=0.2537, reduction=64)
    return sc, cam, motion, scene, cal


def _shoot(
    world: tuple,
    root: Path,
    seed: int,
    *,
    camera: dict[str, float] | None = None,
    exif: ExifSettings | None = None,
) -> tuple[LaptopClock, dict]:
    sc, cam, motion, scene, cal = world
    cam = replace(cam, **(camera or {}))
    clock = draw_clock(sc.clock, t0_gps_s(sc), np.random.default_rng(100 + seed))
    res = write_photos(
        root, cam, motion, scene, cal, clock, sc.output_crs, np.random.default_rng(seed), exif=exif
    )
    return clock, res


def test_sim_exif_is_the_camera_clock(world: tuple, tmp_path: Path) -> None:
    clock, res = _shoot(world, tmp_path, 0)
    truth = _truth_times(tmp_path)
    r = read_exif_times(sorted((tmp_path / "raw" / "photos").glob("*.png")))
    d = r.data
    assert r.report.records == len(truth) > 100 and r.report.rejected == 0
    assert set(d.make) == {"Canon"} and set(d.model) == {"Canon EOS 5D"}
    assert set(d.offset_time_original) == {"+01:00"} and set(d.subsec_digits) == {2}
    t_cam = exif2pc_s(d.datetime_original, d.subsec_time_original, utc_offset_s=d.utc_offset_s)
    exact = clock.gps2pc(np.array([truth[n] for n in d.names])) + res["camera_clock_offset_s"]
    # truncated to 10 ms: the stamp is at most one tick before the camera's reading
    lag = exact - t_cam
    assert lag.min() >= -1e-6 and lag.max() < 0.01 + 1e-6
    assert 0.004 < lag.mean() < 0.006  # uniform over the tick
    toml = tomllib.loads((tmp_path / "truth" / "camera.toml").read_text())
    assert toml["time"]["camera_clock_offset_s"] == res["camera_clock_offset_s"]
    assert toml["time"]["exif_utc_offset"] == "+01:00"


def test_exif_settings_change_only_the_exif(world: tuple, tmp_path: Path) -> None:
    _shoot(world, tmp_path / "a", 1)
    _shoot(world, tmp_path / "b", 1, exif=ExifSettings(subsec_digits=3, utc_offset="-05:00"))
    for f in ("raw/photos/times.csv", "truth/photos.csv", "raw/camera.toml"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    a = read_exif(tmp_path / "a" / "raw" / "photos" / "IMG_0001.png")
    b = read_exif(tmp_path / "b" / "raw" / "photos" / "IMG_0001.png")
    assert len(b["SubSecTimeOriginal"]) == 3 and b["OffsetTimeOriginal"] == "-05:00"
    assert a["SubSecTimeOriginal"] == b["SubSecTimeOriginal"][:2]  # truncated, not rounded
    with pytest.raises(ConfigError, match="utc_offset"):
        ExifSettings(utc_offset="CET")


def test_normalised_errors_pooled_over_seeds(world: tuple, tmp_path: Path) -> None:
    """Both sources, exact clock: z = error / sd has an RMS near 1 over 3 surveys."""
    z: dict[str, list[np.ndarray]] = {"file_time": [], "exif": []}
    for seed in range(3):
        root = tmp_path / f"s{seed}"
        clock, res = _shoot(world, root, seed)
        truth = _truth_times(root)
        # the simulator's camera clock sd is what the step assumes by default
        cfg = _cfg()
        for src in z:
            r = photo_times_for_project(cfg, root, _exact_clock(clock), source=src)  # type: ignore[arg-type]
            assert r.names == tuple(res["names"]) and set(r.source) == {src}
            e = r.t_gps_s - np.array([truth[n] for n in r.names])
            z[src].append(e / r.sd_t_s)
            assert np.abs(e).max() < (0.0011 if src == "file_time" else 0.016)
    for src, zs in z.items():
        zz = np.concatenate(zs)
        rms = float(np.sqrt(np.mean(zz**2)))
        assert zz.size > 300
        # file times: 1 ms truncation (+20 us laptop jitter); EXIF: 10 ms truncation + the
        # camera clock's residual offset (1 ms, one draw per survey)
        print(f"pooled z rms {src}: {rms:.3f} over {zz.size} photos, mean {np.mean(zz):+.3f}")
        assert 0.85 < rms < 1.2, (src, rms)
        assert abs(float(np.mean(zz))) < (0.2 if src == "file_time" else 0.7), src


def test_shutter_delay_and_utc_fallback_options(world: tuple, tmp_path: Path) -> None:
    # the stamps taken 40 ms after the exposure (file_delay_s): shutter_delay_s = -0.04
    clock, res = _shoot(world, tmp_path, 2, camera={"file_delay_s": 0.04})
    truth = np.array(list(_truth_times(tmp_path).values()))
    model = _exact_clock(clock)
    plain = photo_times_for_project(_cfg(), tmp_path, model)
    assert np.median(plain.t_gps_s - truth) == pytest.approx(0.04, abs=0.001)
    cfg = _cfg(shutter_delay_s=-0.04, sd_shutter_delay_s=0.002)
    for src in ("file_time", "exif"):
        r = photo_times_for_project(cfg, tmp_path, model, source=src)  # type: ignore[arg-type]
        assert np.abs(r.t_gps_s - truth).max() < (0.0011 if src == "file_time" else 0.016)
        assert r.delays["shutter_delay_s"] == -0.04
    assert r.sd_t_s.min() > np.sqrt(0.002**2 + 0.001**2 + 0.01**2 / 12) - 1e-9
    # photos without OffsetTimeOriginal: the option supplies the zone, else a clear error
    photos = tmp_path / "raw" / "photos"
    for p in sorted(photos.glob("*.png"))[:3]:
        t = read_exif(p)
        tags = {
            k: v for k, v in t.items() if k in ("Make", "DateTimeOriginal", "SubSecTimeOriginal")
        }
        img = np.asarray(Image.open(p).convert("RGB"))
        write_png(p, img, exif=build_exif(tags))
    with pytest.raises(ParseError, match="IMG_0001.png.*OffsetTimeOriginal absent"):
        photo_times_for_project(_cfg(), tmp_path, model, source="exif")
    r = photo_times_for_project(
        _cfg(camera_utc_offset="+01:00", shutter_delay_s=-0.04), tmp_path, model, source="exif"
    )
    assert np.abs(r.t_gps_s - truth).max() < 0.016
    with pytest.raises(ConfigError, match="camera_utc_offset"):
        photo_times_for_project(_cfg(camera_utc_offset="1h"), tmp_path, model, source="exif")
    with pytest.raises(ConfigError, match="shutter_delay_s"):
        photo_times_for_project(_cfg(shutter_delay_s="fast"), tmp_path, model)


# --- file-time table and products/photos.csv --------------------------------------------------


def test_file_times_table_errors(tmp_path: Path) -> None:
    p = tmp_path / "times.csv"
    p.write_text("file,t_pc_s\nA.png,1.5\nB.png,x\nA.png,2.0\nC.png\nD.png,3.25\n")
    with pytest.raises(ParseError, match="line 3.*'x' of B.png"):
        read_file_times(p)
    r = read_file_times(p, on_error="skip")
    assert r.data[0] == ("A.png", "D.png")
    np.testing.assert_array_equal(r.data[1], [1.5, 3.25])
    assert dict(r.report.rejected_by_reason) == {"non_numeric": 1, "duplicate": 1, "malformed": 1}
    p.write_text("name,time\nA.png,1.0\n")
    with pytest.raises(ParseError, match="lacks columns file and t_pc_s"):
        read_file_times(p)
    with pytest.raises(ParseError, match="no such photo-times file"):
        read_file_times(tmp_path / "missing.csv")


# --- on a simulated project, with the clock run_sync fits ---------------------------------------


@pytest.fixture(scope="module")
def projects(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[Path, ClockModel]]:
    from mobilemap.pipeline.sync_step import run_sync

    out = []
    for seed in (4,):
        d = tmp_path_factory.mktemp("photo") / f"p{seed}"
        simulate_project(d, "boulevard", seed=seed, duration_s=60.0, reference=False)
        out.append((d, run_sync(d, write=False).clock_fit.model))
    return out


def test_project_photo_times_both_sources(projects: list[tuple[Path, ClockModel]]) -> None:
    zs = []
    for root, clock in projects:
        cfg = load_project(root)
        truth = _truth_times(root)
        auto = photo_times_for_project(cfg, root, clock)
        assert set(auto.source) == {"file_time"}  # the project names raw/photos/times.csv
        exif = photo_times_for_project(cfg, root, clock, source="exif")
        assert exif.names == auto.names == tuple(truth) and len(auto) >= 5
        # inspect-style counts: every photo read, times.csv not a photo
        rep = exif.report
        assert (rep.records, rep.rejected, dict(rep.by_type)) == (
            len(truth),
            0,
            {"png": len(truth)},
        )
        assert rep.extra["ignored_files"] == ["times.csv"]
        t = np.array(list(truth.values()))
        for r in (auto, exif):
            z = (r.t_gps_s - t) / r.sd_t_s
            assert np.abs(z).max() < 3.0
            zs.append(z)
        # the two sources agree within their combined sd
        assert np.all(np.abs(auto.t_gps_s - exif.t_gps_s) < 3 * np.hypot(auto.sd_t_s, exif.sd_t_s))
        lines = auto.summary_lines() + exif.summary_lines()
        assert f"photos: {len(t)} timed ({len(t)} from file_time)" in lines[0]
        assert "stamp resolution 10 ms" in lines[1]
        assert auto.to_dict()["n_photos"] == len(t)


def test_photos_csv_round_trip(projects: list[tuple[Path, ClockModel]], tmp_path: Path) -> None:
    root, clock = projects[0]
    r = photo_times_for_project(load_project(root), root, clock, source="exif")
    p = write_photos_csv(tmp_path / PHOTOS_CSV, r.times)
    assert p.read_text().splitlines()[0] == "file,t_gps_s,sd_t_s,source,resolution_s"
    back = read_photos_csv(p).data
    assert back.names == r.names and back.source == r.source
    np.testing.assert_allclose(back.t_gps_s, r.t_gps_s, atol=5e-7, rtol=0)
    np.testing.assert_allclose(back.sd_t_s, r.sd_t_s, atol=5e-8, rtol=0)
    np.testing.assert_array_equal(back.resolution_s, r.resolution_s)
    lines = p.read_text().splitlines()
    lines[2] = lines[2].replace("exif", "gps")
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ParseError, match="line 3.*source 'gps'"):
        read_photos_csv(p)
    assert len(read_photos_csv(p, on_error="skip").data) == len(r) - 1


def test_project_damaged_photo_under_policies(
    projects: list[tuple[Path, ClockModel]], tmp_path: Path
) -> None:
    src, clock = projects[0]
    root = tmp_path / "p"
    shutil.copytree(src, root, ignore=shutil.ignore_patterns("*.npz", "*.gz", "*.pcap"))
    bad = root / "raw" / "photos" / "IMG_0002.png"
    data = bytearray(bad.read_bytes())
    data[60] ^= 0x55  # inside the eXIf chunk
    bad.write_bytes(bytes(data))
    cfg = load_project(root)
    with pytest.raises(ParseError, match="IMG_0002.png.*CRC"):
        photo_times_for_project(cfg, root, clock, source="exif")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReadWarning)
        r = photo_times_for_project(cfg, root, clock, source="exif", on_error="warn")
    n = len(_truth_times(root))
    assert len(r) == n - 1 and "IMG_0002.png" not in r.names
    assert r.report.extra["rejected_files"] == [str(bad)]
    assert any("1 photos rejected" in w for w in r.warnings)
    # the file times still cover it
    assert "IMG_0002.png" in photo_times_for_project(cfg, root, clock).names
    (root / "raw" / "photos" / "times.csv").unlink()
    with pytest.raises(MissingInputError, match=r"times.csv \(named by \[raw\] photo_times"):
        photo_times_for_project(cfg, root, clock)
    with pytest.raises(ConfigError, match="neither photo_times nor photos"):
        photo_times_for_project(ProjectConfig(gps_week=1580, leap_seconds=15), root, clock)


def test_damaged_tiff_value_offset(tmp_path: Path) -> None:
    tiff = bytearray(build_exif(TAGS, byteorder="<"))
    # IFD0's first entry (Make, 6 bytes: stored at an offset) points past the end
    struct.pack_into("<I", tiff, 8 + 2 + 8, 10_000)
    (tmp_path / "bad.tif").write_bytes(bytes(tiff))
    with pytest.raises(ParseError, match=r"bad.tif, byte 10: Make: 6 value bytes at offset 10000"):
        read_exif(tmp_path / "bad.tif")


def test_run_sync_writes_the_photo_times(
    projects: list[tuple[Path, ClockModel]], tmp_path: Path
) -> None:
    """`mobilemap sync` times the photos on its own clock fit: products/photos.csv."""
    import shutil

    from mobilemap.pipeline.sync_step import run_sync

    root = shutil.copytree(projects[0][0], tmp_path / "p")
    res = run_sync(root)
    assert res.products["photos"] == root / PHOTOS_CSV
    back = read_photos_csv(root / PHOTOS_CSV).data
    truth = _truth_times(root)
    assert back.names == tuple(truth)
    z = (back.t_gps_s - np.array(list(truth.values()))) / back.sd_t_s
    assert np.abs(z).max() < 3.0
    assert any(line.startswith("photos: ") for line in res.summary_lines())
    assert res.to_dict()["photos"]["n_photos"] == len(truth)


def test_inspect_a_photo(tmp_path: Path) -> None:
    """`mobilemap inspect` recognises photos and prints their EXIF time (camera clock, UTC)."""
    import datetime as dt

    from mobilemap.inspect import inspect_file
    from mobilemap.io.detect import detect_format

    tiff = build_exif(TAGS)
    (tmp_path / "a.png").write_bytes(write_png(None, np.zeros((4, 5, 3), np.uint8), exif=tiff))
    Image.new("RGB", (4, 4)).save(tmp_path / "b.jpg")
    assert detect_format(tmp_path / "a.png") == detect_format(tmp_path / "b.jpg") == "photo"
    s = inspect_file(tmp_path / "a.png")
    assert (s.report.records, s.report.rejected, s.details["model"]) == (1, 0, "Canon EOS 5D")
    # 12:00:05.123 at +02:00 is 10:00:05.123 UTC
    want = dt.datetime(2010, 4, 21, 10, 0, 5, tzinfo=dt.UTC).timestamp() + 0.123
    assert s.times is not None and s.times[0] == pytest.approx(want, abs=1e-6)
    assert s.details["stamp_resolution_s"] == pytest.approx(1e-3)
    # a JPEG without EXIF is read and rejected, counted, not an exception under "skip"
    s = inspect_file(tmp_path / "b.jpg")
    assert (s.report.records, s.report.rejected) == (0, 1) and s.times is None
    assert set(s.report.rejected_by_reason) == {"no_exif"}
