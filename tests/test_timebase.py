"""Pin the time conventions of mobilemap.timebase: GPS/UTC, weeks, time of day, clock models."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
import tomli_w

from mobilemap import timebase as tb
from mobilemap.errors import ConfigError, EstimationError, ValidationError

UTC = dt.UTC


def test_gps_epoch():
    assert dt.datetime(1980, 1, 6, tzinfo=UTC) == tb.GPS_EPOCH
    assert tb.GPS_EPOCH_UNIX_S == 315964800
    assert tb.leap_seconds_at(0.0) == 0
    assert tb.gps2datetime(0.0) == tb.GPS_EPOCH
    assert tb.datetime2gps(tb.GPS_EPOCH) == 0.0


def test_leap_second_table():
    assert len(tb.LEAP_SECONDS) == 18
    assert tb.leap_seconds_at(dt.datetime(2017, 1, 1, tzinfo=UTC)) == 18
    assert tb.leap_seconds_at(dt.datetime(2016, 12, 31, 23, 59, 59, tzinfo=UTC)) == 17
    assert tb.leap_seconds_at(dt.datetime(2010, 6, 1)) == 15  # naive = UTC
    assert tb.leap_seconds_at(dt.datetime(2009, 7, 1, tzinfo=UTC)) == 15
    assert tb.leap_seconds_at(dt.datetime(2012, 6, 30, 12, tzinfo=UTC)) == 15
    assert tb.leap_seconds_at(dt.datetime(2012, 7, 1, tzinfo=UTC)) == 16
    assert tb.leap_seconds_at(dt.datetime(2024, 5, 1, tzinfo=UTC)) == 18
    assert tb.leap_seconds_at(dt.datetime(1981, 6, 30, tzinfo=UTC)) == 0
    # A timezone-aware non-UTC datetime is converted: 2017-01-01 00:30 +01:00 is 2016 in UTC.
    cet = dt.timezone(dt.timedelta(hours=1))
    assert tb.leap_seconds_at(dt.datetime(2017, 1, 1, 0, 30, tzinfo=cet)) == 17
    # In GPS seconds: the 2017 leap takes effect at GPS = (2017-01-01 - epoch) + 18.
    t17 = (dt.datetime(2017, 1, 1, tzinfo=UTC) - tb.GPS_EPOCH).total_seconds() + 18
    np.testing.assert_array_equal(tb.leap_seconds_at(np.r_[t17 - 1, t17, t17 + 1]), [17, 18, 18])


def test_gps_unix_known_values():
    # 2017-01-01T00:00:00 UTC = 1483228800 POSIX = GPS week 1930, tow 18 s (Sunday start + 18).
    t = tb.unix2gps(1483228800.0)
    assert t == 1930 * 604800 + 18
    assert tb.gps2unix(t) == 1483228800.0
    assert tb.gps2week_tow(t) == (1930, 18.0)
    assert tb.datetime2gps(dt.datetime(2017, 1, 1, tzinfo=UTC)) == t
    assert tb.gps2datetime(t) == dt.datetime(2017, 1, 1, tzinfo=UTC)
    # 2010-03-15T12:34:56.250 UTC with 15 s.
    d = dt.datetime(2010, 3, 15, 12, 34, 56, 250000, tzinfo=UTC)
    g = tb.datetime2gps(d)
    assert g == pytest.approx((d - tb.GPS_EPOCH).total_seconds() + 15, abs=1e-6)
    assert tb.gps2datetime(g) == d
    assert tb.gps2utc(g) == d


def test_gps_unix_vectorised_round_trip():
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 1.5e9, 10000)
    np.testing.assert_allclose(tb.unix2gps(tb.gps2unix(t)), t, rtol=0, atol=1e-6)
    utc = tb.gps2utc(t[:5])
    assert utc.dtype == np.dtype("datetime64[ns]")
    for ti, ui in zip(t[:5], utc, strict=True):
        ref = tb.gps2datetime(float(ti)).replace(tzinfo=None)
        assert abs((ui.astype("datetime64[us]").astype(dt.datetime) - ref).total_seconds()) < 2e-6


def test_leap_second_itself():
    # The inserted second 2016-12-31T23:59:60 is GPS t17 - 1; POSIX repeats 00:00:00.
    t17 = tb.unix2gps(1483228800.0)
    assert tb.gps2unix(t17 - 1) == tb.gps2unix(t17) == 1483228800.0
    assert tb.gps2unix(t17 - 2) == 1483228799.0
    # NMEA time of day 23:59:60 on 2016-12-31 is that inserted second.
    assert tb.utc_tod2gps(dt.date(2016, 12, 31), 86400.0) == t17 - 1
    assert tb.utc_tod2gps(dt.date(2016, 12, 31), 86399.0) == t17 - 2


def test_week_tow():
    assert tb.week_tow2gps(2200, 345600.5) == 2200 * 604800 + 345600.5
    w, tow = tb.gps2week_tow(np.r_[0.0, 604799.999, 604800.0, 2200 * 604800 + 3.25])
    np.testing.assert_array_equal(w, [0, 0, 1, 2200])
    np.testing.assert_allclose(tow, [0.0, 604799.999, 0.0, 3.25])
    assert np.all(tow >= 0) and np.all(tow < 604800)


def test_resolve_week_rollover():
    # 2019-04-06 rollover: week 2048 was broadcast as 0.
    assert tb.resolve_week_rollover(0, dt.date(2019, 4, 10)) == 2048
    assert tb.resolve_week_rollover(1023, dt.date(2019, 4, 1)) == 2047
    # The same 10-bit week in 2010 (first era after 1999) and 1995 (original).
    assert tb.resolve_week_rollover(1565 - 1024, dt.date(2010, 1, 1)) == 1565
    assert tb.resolve_week_rollover(800, dt.date(1995, 5, 1)) == 800
    # Vectorised, and with a datetime reference.
    np.testing.assert_array_equal(
        tb.resolve_week_rollover(np.r_[200, 201], dt.datetime(2023, 1, 1, tzinfo=UTC)),
        [2248, 2249],
    )
    with pytest.raises(ValidationError, match=r"\[0, 1024\)"):
        tb.resolve_week_rollover(1024, dt.date(2020, 1, 1))


def test_unwrap_tow():
    tow = np.r_[604797.0, 604798.0, 604799.0, 0.0, 1.0, 2.0]
    out = tb.unwrap_tow(tow)
    np.testing.assert_array_equal(out, [604797.0, 604798.0, 604799.0, 604800.0, 604801.0, 604802.0])
    assert np.all(np.diff(out) > 0)
    # Two wraps, and a late record from before the wrap.
    tow = np.r_[604799.0, 0.5, 604799.5, 1.0, 604800 - 0.2, 0.3]
    out = tb.unwrap_tow(tow)
    np.testing.assert_allclose(out, [604799.0, 604800.5, 604799.5, 604801.0, 604799.8, 604800.3])
    tow = np.r_[604799.0, 5.0, 604790.0, 10.0]
    assert tb.unwrap_tow(tow)[-1] == 604810.0
    # Small backward steps are kept (they are data, not a wrap).
    np.testing.assert_array_equal(tb.unwrap_tow([10.0, 9.0, 11.0]), [10.0, 9.0, 11.0])
    assert tb.unwrap_tow([]).size == 0


def test_utc_tod2gps():
    day = dt.date(2012, 3, 4)
    t = tb.utc_tod2gps(day, 3600.5)
    expected = tb.datetime2gps(dt.datetime(2012, 3, 4, 1, 0, 0, 500000, tzinfo=UTC))
    assert t == pytest.approx(expected, abs=1e-6)
    tods = np.r_[0.0, 43200.0, 86399.0]
    np.testing.assert_allclose(tb.utc_tod2gps(day, tods), tb.utc_tod2gps(day, 0.0) + tods)


def test_utc_tod_sequence_across_midnight():
    day = dt.date(2016, 12, 31)
    tod = np.r_[86398.0, 86399.0, 86400.0, 0.0, 1.0, 2.0]  # with the 2016 leap second
    t = tb.utc_tod_sequence2gps(day, tod)
    np.testing.assert_array_equal(np.diff(t), 1.0)
    assert t[3] == tb.unix2gps(1483228800.0)
    # Ordinary midnight, two days, and a small backward step that must stay.
    day = dt.date(2020, 6, 1)
    tod = np.r_[86399.5, 0.5, 0.4, 86399.0, 10.0]
    t = tb.utc_tod_sequence2gps(day, tod)
    g0 = tb.utc_tod2gps(day, 0.0)
    np.testing.assert_allclose(t - g0, [86399.5, 86400.5, 86400.4, 2 * 86400 - 1, 2 * 86400 + 10])


# --- clock model -------------------------------------------------------------------------------


def _stamps(seed, n=200, offset=3.2, drift=40e-6, sigma=2e-3, outlier=0.5):
    rng = np.random.default_rng(seed)
    t_pc = 1.6e9 + np.sort(rng.uniform(0, 3600, n))  # a PC clock in POSIX seconds
    t_ref = 1.6e9 + 1800
    t_gps_true = t_pc + offset + drift * (t_pc - t_ref)
    t_gps = t_gps_true + rng.normal(0, sigma, n)
    t_gps[n // 3] += outlier
    return t_pc, t_gps, t_ref


def test_clock_model_recovers_offset_and_drift():
    t_pc, t_gps, t_ref = _stamps(0)
    m = tb.ClockModel.fit(t_pc, t_gps)
    # The outlier, plus at most a few Gaussian tails beyond 3 robust sigmas.
    assert 1 <= m.n_rejected <= 4 and m.n_used + m.n_rejected == 200
    clean = tb.ClockModel.fit(np.delete(t_pc, 66), np.delete(t_gps, 66), robust=False)
    assert abs(m.pc2gps(t_ref) - clean.pc2gps(t_ref)) < m.sd_offset_s
    assert m.drift_ppm == pytest.approx(40.0, abs=3 * m.sd_drift * 1e6)
    off_at_ref = m.pc2gps(t_ref) - t_ref
    assert off_at_ref == pytest.approx(3.2, abs=3 * m.sd_at(t_ref, include_scatter=False))
    assert m.residual_rms_s == pytest.approx(2e-3, rel=0.2)
    assert m.sd_offset_s == pytest.approx(2e-3 / np.sqrt(m.n_used), rel=0.2)
    # sd_at combines the line's uncertainty with the stamp scatter.
    assert m.sd_at(m.t_ref_pc_s) == pytest.approx(np.hypot(m.sd_offset_s, m.residual_rms_s))
    assert m.sd_at(m.t_ref_pc_s + 1e4) > m.sd_at(m.t_ref_pc_s)
    # Without rejection the outlier biases the fit.
    m2 = tb.ClockModel.fit(t_pc, t_gps, robust=False)
    assert m2.n_rejected == 0
    assert m2.residual_rms_s > 10 * m.residual_rms_s


def test_clock_model_coverage_over_seeds():
    within2 = within3 = 0
    trials = 0
    for seed in range(50):
        t_pc, t_gps, t_ref = _stamps(100 + seed, n=60)
        m = tb.ClockModel.fit(t_pc, t_gps)
        # Error of the fitted line at its own reference epoch, and of the drift.
        e_off = (m.pc2gps(m.t_ref_pc_s) - m.t_ref_pc_s) - (3.2 + 40e-6 * (m.t_ref_pc_s - t_ref))
        for err, sd in ((e_off, m.sd_offset_s), (m.drift - 40e-6, m.sd_drift)):
            trials += 1
            within2 += abs(err) < 2 * sd
            within3 += abs(err) < 3 * sd
    assert 0.85 <= within2 / trials <= 1.0
    assert within3 / trials >= 0.95


def test_clock_model_weights_and_two_stamps():
    rng = np.random.default_rng(4)
    t_pc = np.linspace(0.0, 1000.0, 101)
    sig = np.where(np.arange(101) % 2 == 0, 1e-3, 1e-1)
    t_gps = t_pc + 1.0 + 1e-5 * t_pc + rng.normal(0, sig)
    mw = tb.ClockModel.fit(t_pc, t_gps, weights=1 / sig**2, robust=False)
    mu = tb.ClockModel.fit(t_pc, t_gps, robust=False)
    assert mw.sd_drift < mu.sd_drift / 3
    assert abs(mw.drift - 1e-5) < 3 * mw.sd_drift
    # Two stamps: exact line; covariance unknown (inf) unless sigma_s is given.
    m = tb.ClockModel.fit([0.0, 100.0], [5.0, 105.01])
    assert m.drift == pytest.approx(1e-4) and m.pc2gps(0.0) == pytest.approx(5.0)
    assert np.isinf(m.sd_at(50.0))
    m = tb.ClockModel.fit([0.0, 100.0], [5.0, 105.01], sigma_s=1e-3)
    assert m.sd_offset_s == pytest.approx(1e-3 / np.sqrt(2))


def test_clock_model_errors():
    with pytest.raises(EstimationError, match="2 distinct"):
        tb.ClockModel.fit([5.0, 5.0, 5.0], [1.0, 2.0, 3.0])
    with pytest.raises(EstimationError):
        tb.ClockModel.fit([5.0], [1.0])
    with pytest.raises(ValidationError, match="equal length"):
        tb.ClockModel.fit([1.0, 2.0], [1.0])
    with pytest.raises(ValidationError, match="non-finite"):
        tb.ClockModel.fit([1.0, np.nan, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValidationError, match="weights"):
        tb.ClockModel.fit([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], weights=[1.0, 0.0, 1.0])


def test_clock_model_dict_round_trip():
    t_pc, t_gps, _ = _stamps(9)
    m = tb.ClockModel.fit(t_pc, t_gps)
    d = m.to_dict()
    tomli_w.dumps({"clock": d})  # serialisable
    m2 = tb.ClockModel.from_dict(d)
    assert m2.offset_s == m.offset_s and m2.drift == m.drift
    np.testing.assert_array_equal(m2.cov, m.cov)
    assert m2.n_rejected == m.n_rejected
    np.testing.assert_array_equal(m2.pc2gps(t_pc), m.pc2gps(t_pc))
    del d["drift"]
    with pytest.raises(ConfigError, match="drift"):
        tb.ClockModel.from_dict(d)
