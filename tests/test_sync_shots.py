"""Synchronisation stage on synthetic scan streams (thesis 7.5.2): shot times, pauses, ids."""

from __future__ import annotations

import datetime as _dt

import numpy as np
import pytest

from mobilemap.errors import EstimationError, ValidationError
from mobilemap.records import ScanShots
from mobilemap.sync.camera import camera_times, exif2pc_s
from mobilemap.sync.clock import fit_laptop_clock, serial_wire_time_s
from mobilemap.sync.columns import ColumnCheckByBlocks, check_columns, split_columns
from mobilemap.sync.shots import StreamSlots, estimate_shot_times, fit_shot_clock, timestamp_shots
from mobilemap.timebase import ClockModel

GPS2UNIX = 315964800.0 - 15.0  # Unix - GPS in 2010 (15 leap seconds)


def make_stream(
    seed: int,
    *,
    n_pairs: int = 60,
    n_v: int = 300,
    rate_hz: float = 2000.0,
    n_pause: int = 3,
    latency_s: float = 0.013,
    latency_jitter_s: float = 5e-4,
) -> dict:
    """A GX-like stream: pairs of columns, one shot period per rotation, pauses between pairs,
    announcements at the pair's end + latency, on a laptop clock with offset and drift."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    pair_dur = (2 * n_v + 2) * dt  # 2 columns + 2 rotations of one shot period
    after = np.sort(rng.choice(np.arange(2, n_pairs - 2), n_pause, replace=False))
    extra = np.zeros(n_pairs)
    extra[after] = rng.uniform(0.5, 5.0, n_pause)
    t_start = 9.55e8 + rng.uniform(0, 1000)
    pair_start = (
        t_start + np.arange(n_pairs) * pair_dur + np.concatenate([[0.0], np.cumsum(extra)[:-1]])
    )
    col_start = np.empty(2 * n_pairs)
    col_start[0::2] = pair_start
    col_start[1::2] = pair_start + (n_v + 1) * dt
    col = np.repeat(np.arange(2 * n_pairs), n_v)
    t = col_start[col] + np.tile(np.arange(n_v), 2 * n_pairs) * dt
    n = t.size
    h = np.deg2rad(-90.0 - 0.005 * col) + rng.normal(0.0, 1.2e-5, n)
    zero = rng.random(n) < 0.3
    # sky at the top of every column: long zero runs across column changes
    top = np.tile(np.arange(n_v), 2 * n_pairs) % n_v
    zero |= np.where(col % 2 == 0, top > n_v - 40, top < 40)
    shots = ScanShots(
        shot_id=np.arange(n),
        column_id=col,
        xyz_s_m=np.zeros((n, 3)),
        h_angle_rad=h,
        v_angle_rad=np.zeros(n),
        range_m=np.where(zero, 0.0, rng.uniform(1.0, 50.0, n)),
        intensity=np.zeros(n, np.uint8),
        file_index=col // 2,
    )
    t_last = t[(2 * np.arange(n_pairs) + 2) * n_v - 1]
    ann_gps = t_last + latency_s + rng.normal(0.0, latency_jitter_s, n_pairs)
    off = 3600.0 + rng.uniform(-40, 40)
    drift = rng.uniform(10e-6, 60e-6) * rng.choice([-1.0, 1.0])

    def gps2pc(tg: np.ndarray) -> np.ndarray:
        return tg + GPS2UNIX + off + drift * (tg - t_start)

    # AHRS at 20 Hz, arrival = tag + wire (39 bytes at 38400 baud) + 2 ms + exponential jitter
    tag = np.arange(t_start - 20.0, t[-1] + 20.0, 0.05)
    wire = 39 * 10 / 38400
    arr_pc = gps2pc(tag + wire + 0.002 + rng.exponential(5e-4, tag.size))
    pauses = np.stack([pair_start[after] + pair_dur, pair_start[after + 1]], axis=-1)
    return {
        "shots": shots,
        "t_true": t,
        "ann_pc": gps2pc(ann_gps),
        "pauses": pauses,
        "tag": tag,
        "arr_pc": arr_pc,
        "latency_s": latency_s,
        "dt": dt,
        "gps2pc": gps2pc,
    }


def _clock(s: dict) -> ClockModel:
    fit = fit_laptop_clock(s["arr_pc"], s["tag"], packet_bytes=39, baud=38400, logger_delay_s=0.002)
    return fit.model


@pytest.mark.parametrize("seed", range(24))
def test_shot_times_pauses_and_ids_over_seeds(seed: int) -> None:
    s = make_stream(seed)
    clock = _clock(s)
    r = estimate_shot_times(
        s["shots"], s["ann_pc"], clock=clock, latency_s=s["latency_s"], sd_latency_s=0.0
    )
    err = r.shots.t_gps_s - s["t_true"]
    assert np.sqrt(np.mean(err**2)) < 2e-3
    assert np.abs(err).max() < 3e-3
    # every pause found, with its start and end
    assert r.pauses_gps_s.shape == s["pauses"].shape
    np.testing.assert_allclose(r.pauses_gps_s, s["pauses"], atol=2e-3)
    assert r.n_runs == s["pauses"].shape[0] + 1
    # bijection with the stream: same ids, same order, nothing added or lost
    np.testing.assert_array_equal(r.shots.shot_id, s["shots"].shot_id)
    assert r.n_missing_shot_ids == 0
    assert r.shot_period_s == pytest.approx(s["dt"], rel=1e-4)
    # zero shots are timed too
    assert np.all(np.isfinite(r.shots.t_gps_s))


def test_sd_covers_the_latency_error() -> None:
    """With the default latency (0.015 s) against a true 0.011 s, the reported sd covers it."""
    s = make_stream(3, latency_s=0.011)
    clock = _clock(s)
    r = estimate_shot_times(s["shots"], s["ann_pc"], clock=clock)
    err = r.shots.t_gps_s - s["t_true"]
    assert np.mean(err) == pytest.approx(-0.004, abs=5e-4)
    assert np.all(np.abs(err) < 2.0 * r.shots.sd_t_s)


def test_late_announcement_is_not_a_pause() -> None:
    s = make_stream(5, n_pause=1)
    ann = s["ann_pc"].copy()
    ann[20] += 0.08  # one PSH held back 80 ms
    r = estimate_shot_times(
        s["shots"], ann, clock=_clock(s), latency_s=s["latency_s"], sd_latency_s=0.0
    )
    assert r.pauses_gps_s.shape[0] == 1
    assert r.late_files.tolist() == [20]
    assert not r.used_in_fit[20]
    err = r.shots.t_gps_s - s["t_true"]
    assert np.sqrt(np.mean(err**2)) < 2e-3


def test_missing_announcement_and_reserved_ids() -> None:
    """A file without announcement inside a run is timed from the run; a rejected column's ids
    stay reserved (no renumbering)."""
    s = make_stream(7, n_pause=1)
    ann = s["ann_pc"].copy()
    ann[10] = np.nan
    sh = s["shots"]
    keep = sh.column_id != 31  # column 31 (file 15) rejected by the reader
    r = estimate_shot_times(
        sh.select(keep), ann, clock=_clock(s), latency_s=s["latency_s"], sd_latency_s=0.0
    )
    np.testing.assert_array_equal(r.shots.shot_id, sh.shot_id[keep])
    assert r.n_missing_shot_ids == 300
    err = r.shots.t_gps_s - s["t_true"][keep]
    assert np.sqrt(np.mean(err**2)) < 2e-3
    assert np.isnan(r.announcement_gps_s[10])


def test_degenerate_streams() -> None:
    s = make_stream(1)
    clock = _clock(s)
    with pytest.raises(EstimationError, match="no shot"):
        estimate_shot_times(s["shots"].select(slice(0, 0)), s["ann_pc"], clock=clock)
    with pytest.raises(EstimationError, match="announcement"):
        estimate_shot_times(s["shots"], np.full(s["ann_pc"].size, np.nan), clock=clock)
    one = s["shots"].select(s["shots"].file_index == 0)
    with pytest.raises(EstimationError, match="shot_period_s"):
        estimate_shot_times(one, s["ann_pc"][:1], clock=clock)
    # with the nominal period a single file is timed
    r = timestamp_shots(one, s["ann_pc"][:1], clock=clock, latency_s=0.013, shot_period_s=5e-4)
    assert np.abs(r.t_gps_s - s["t_true"][: len(one)]).max() < 3e-3
    rev = s["shots"].select(np.arange(len(s["shots"]))[::-1])
    with pytest.raises(ValidationError, match="shot_id must increase"):
        estimate_shot_times(rev, s["ann_pc"], clock=clock)
    with pytest.raises(ValidationError, match="announcement times"):
        estimate_shot_times(s["shots"], s["ann_pc"][:5], clock=clock)


def test_clock_fit_recovers_offset_with_one_sided_delay() -> None:
    s = make_stream(11)
    fit = fit_laptop_clock(
        s["arr_pc"], s["tag"], packet_bytes=39, baud=38400, logger_delay_s=0.002,
        sd_logger_delay_s=0.001,
    )  # fmt: skip
    # events at known GPS times convert back within a few tens of microseconds
    tg = np.array([s["tag"][0], s["tag"][s["tag"].size // 2], s["tag"][-1]])
    np.testing.assert_allclose(fit.model.pc2gps(s["gps2pc"](tg)) - tg, 0.0, atol=1e-4)
    assert fit.envelope_shift_s == pytest.approx(5e-4, abs=1.5e-4)
    assert fit.model.sd_offset_s >= 1e-3  # the logger delay's sd is in the offset
    # without the envelope the offset keeps the mean jitter
    ls = fit_laptop_clock(
        s["arr_pc"], s["tag"], packet_bytes=39, baud=38400, logger_delay_s=0.002, one_sided=False
    )
    assert float(ls.model.pc2gps(s["gps2pc"](tg[1])) - tg[1]) == pytest.approx(-5e-4, abs=1.5e-4)
    assert serial_wire_time_s(39, 38400) == pytest.approx(0.01015625)
    with pytest.raises(ValidationError):
        fit_laptop_clock(s["arr_pc"], s["tag"], packet_bytes=39)


def test_columns_from_angle_jumps_match_markers() -> None:
    s = make_stream(2, n_pairs=20)
    sh = s["shots"]
    split = split_columns(sh.h_angle_rad, is_zero=sh.is_zero)
    assert split.n_columns == 40
    assert split.resolution_rad == pytest.approx(np.deg2rad(0.005), rel=0.1)
    assert check_columns(sh.column_id, split).agrees
    # zero shots written with angle 0: ignored, the changes inside zero runs placed by length
    h = sh.h_angle_rad.copy()
    h[sh.is_zero] = 0.0
    split0 = split_columns(h, is_zero=sh.is_zero, resolution_rad=np.deg2rad(0.005))
    assert not split0.zero_angles_used
    assert split0.n_columns == 40
    np.testing.assert_array_equal(split0.starts, np.arange(40) * 300)
    # a marker disagreement is reported
    cid = sh.column_id.copy()
    cid[600:605] = cid[599]
    chk = check_columns(cid, split)
    assert not chk.agrees
    assert chk.marker_only.tolist() == [605]
    assert chk.angle_only.tolist() == [600]
    with pytest.raises(EstimationError, match="resolution"):
        split_columns(np.full(100, 0.3))


def _blocks(n: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Random cuts of rows [0, n): blocks of 1 to 2000 rows, across file boundaries."""
    cuts = np.unique(np.r_[0, np.cumsum(rng.integers(1, 2000, n // 100 + 10)), n].clip(0, n))
    return list(zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True))


@pytest.mark.parametrize(("seed", "per_file", "counts"), [(3, False, False), (4, True, True)])
def test_timing_by_blocks_equals_the_whole(seed: int, per_file: bool, counts: bool) -> None:
    """The slots summed block by block, the clock fitted on them and the shots timed block by
    block (the run's bounded-memory path) give estimate_shot_times' numbers to the last bit,
    with scan-wide or per-file column numbers and with the reader's last shot and column."""
    s = make_stream(seed, n_pause=2)
    sh = s["shots"]
    ann = s["ann_pc"].copy()
    ann[7] = np.nan  # a file timed from its run
    sh = sh.select(sh.column_id != 21)  # a column rejected: ids reserved
    if per_file:  # column ids restart in every file: the ordinal counts the changes
        sh = sh.replace(column_id=sh.column_id % 2)
    kw: dict = dict(clock=_clock(s), latency_s=s["latency_s"], sd_latency_s=1e-3)
    if counts:
        last = np.searchsorted(sh.file_index, np.arange(sh.file_index.max() + 1), "right") - 1
        kw.update(file_last_shot_id=sh.shot_id[last] + 3, file_last_column_id=sh.column_id[last])
    whole = estimate_shot_times(sh, ann, **kw)
    rng = np.random.default_rng(seed)
    slots = StreamSlots()
    parts = _blocks(len(sh), rng)
    for a, b in parts:
        slots.add(sh.select(slice(a, b)))
    timing, clk = fit_shot_clock(slots.summary(), ann, **kw)
    ords = clk.ordinals()
    got = [
        clk.times(sh.shot_id[a:b], sh.column_id[a:b], sh.file_index[a:b], ords)
        for a, b in _blocks(len(sh), rng)
    ]
    t, sd = np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got])
    assert np.array_equal(t, whole.shots.t_gps_s, equal_nan=True)
    assert np.array_equal(sd, whole.shots.sd_t_s, equal_nan=True)
    assert np.isfinite(t).mean() > 0.9 and len(parts) > 10
    ok = np.isfinite(t)  # and right: against the simulated times
    assert np.sqrt(np.mean((t[ok] - s["t_true"][sh.shot_id[ok].astype(int)]) ** 2)) < 2e-3
    for f in ("end_slot", "pair_end_gps_s", "run_of_file", "pauses_gps_s", "late_files"):
        assert np.array_equal(getattr(timing, f), getattr(whole, f), equal_nan=True), f
    assert (timing.shot_period_s, timing.n_missing_shot_ids, timing.n_shots) == (
        whole.shot_period_s,
        whole.n_missing_shot_ids,
        len(sh),
    )
    # the stream's order is checked across blocks, with the row in the stream
    slots = StreamSlots()
    slots.add(sh.select(slice(0, 500)))
    with pytest.raises(ValidationError, match="row 500 has shot_id"):
        slots.add(sh.select(slice(400, 900)))


def test_column_check_by_blocks_equals_the_whole() -> None:
    """Blocks of files, each split with the previous block's last column before it, find what
    the split of the whole stream finds: the agreement and every disagreement."""
    s = make_stream(5, n_pairs=80)
    sh = s["shots"]
    rng = np.random.default_rng(8)
    cid, h = sh.column_id.copy(), sh.h_angle_rad.copy()
    starts = np.flatnonzero(np.r_[True, cid[1:] != cid[:-1]])
    for k in rng.choice(np.arange(1, starts.size - 1), 12, replace=False).tolist():
        if k % 2:  # a marker start lost
            cid[starts[k] : starts[k + 1]] = cid[starts[k] - 1]
        else:  # an angle jump lost
            h[starts[k] : starts[k + 1]] = h[starts[k] - 1]
    h[1800:2100] = h[1799]  # the jump at the start of the second block lost (3 files a block)
    res = np.deg2rad(0.005)
    for angles, marks in ((sh.h_angle_rad, sh.column_id), (h, cid)):
        whole = check_columns(marks, split_columns(angles, is_zero=sh.is_zero, resolution_rad=res))
        by = ColumnCheckByBlocks(resolution_rad=res, block_rows=1500)  # 5 columns a block
        cut = np.r_[0, np.flatnonzero(np.diff(sh.file_index)) + 1, len(sh)]
        for a, b in zip(cut[:-1], cut[1:], strict=True):
            by.add(angles[a:b], sh.is_zero[a:b], marks[a:b])
        got = by.result()
        assert (got.n_marker, got.n_angle, got.n_agree) == (
            whole.n_marker, whole.n_angle, whole.n_agree
        )  # fmt: skip
        assert np.array_equal(got.marker_only, whole.marker_only)
        assert np.array_equal(got.angle_only, whole.angle_only)
    assert 1800 in whole.marker_only and whole.angle_only.size >= 5
    by = ColumnCheckByBlocks(block_rows=1000)  # no resolution and no jump: the split's error
    by.add(np.full(1200, 0.3), np.zeros(1200, bool), np.zeros(1200))
    with pytest.raises(EstimationError, match="resolution"):
        by.result()


def test_camera_times() -> None:
    clock = ClockModel.fit(
        np.array([0.0, 1000.0]) + 1.27e9, np.array([0.0, 1000.0]) + 9.55e8, sigma_s=1e-6
    )
    t_pc = exif2pc_s(["2010:04:21 10:00:00", "2010:04:21 10:00:01"], ["123", "5"])
    ref = _dt.datetime(2010, 4, 21, 10, 0, 0, tzinfo=_dt.UTC).timestamp()
    np.testing.assert_allclose(t_pc - ref, [0.123, 1.5], atol=1e-6)
    ct = camera_times(t_pc, clock, resolution_s=0.001)
    np.testing.assert_allclose(ct.t_gps_s - (t_pc - 1.27e9 + 9.55e8), 0.0005, atol=1e-6)
    assert np.all(ct.sd_t_s >= 0.001 / np.sqrt(12.0))
    with pytest.raises(ValidationError, match="photo 0"):
        exif2pc_s(["2010-04-21 10:00:00"])
