"""Settings of the GNSS/INS error-state filter of :mod:`mobilemap.trajectory.ekf`.

:class:`EkfConfig` holds the sensor noise model (defaults: the Crossbow AHRS440 and RTK data
sheets, thesis 9.4.1.1) and the switches and gates of every measurement update.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mobilemap.errors import ValidationError
from mobilemap.records import FixQuality
from mobilemap.trajectory.magimu import MagImuConfig

__all__ = ["EkfConfig"]


@dataclass(frozen=True, kw_only=True)
class EkfConfig:
    """Settings of the GNSS/INS filter (defaults: Crossbow AHRS440 specifications, thesis 9.4.1.1).

    The defaults are the "data sheet" of the sensors, the same figures as the simulator's
    models (:class:`mobilemap.sim.imu.ImuConfig`, :class:`mobilemap.sim.gnss.RtkConfig`): gyro
    in-run drift driven by 0.0055 deg/s/sqrt(s) with 100 s correlation, i.e. a steady-state sd of
    0.0055 sqrt(100 / 2) = 0.039 deg/s (0.04 with the temperature term); accelerometer drift
    0.015 mg/sqrt(s) over 300 s, 0.18 mg steady state, 0.5 mg with the warm-up term; turn-on
    accelerometer bias uniform in +/-8.5 mg, sd 8.5 / sqrt(3) = 4.9 mg; gyro scale factor
    uniform in +/-1 %, sd 0.6 %; RTK sigmas per quality (fixed 1.5/2.5 cm, float 20/30 cm,
    single 1.8/3 m), 70 % of the variance Gauss-Markov with 2/10/30 s correlation times. With
    another unit, set these from its data sheet.

    Attributes
    ----------
    gyro_arw_dpsh, accel_vrw_mpssqrth : angle / velocity random walk (4.5 deg/sqrt(h), 1 m/s/
        sqrt(h)).
    gyro_bias_sd_dps, gyro_bias_tau_s : steady-state sd and correlation time of the in-run gyro
        bias (eq. 9.2). The sd also absorbs the unmodelled scale-factor and temperature terms.
    accel_bias_sd_mg, accel_bias_tau_s : the same for the accelerometers.
    init_accel_bias_sd_mg : a priori sd of the accelerometer turn-on bias.
    accel_bias_constant : the accelerometer bias state is a random constant (the turn-on bias)
        plus a random walk with the in-run drift's driving noise ``2 sd^2 / tau``, instead of a
        Gauss-Markov process: the prior of a turn-on bias must not decay. On a straight survey
        the roll/pitch - bias pairs are unobservable, and a decaying prior would make the
        filter claim a tilt accuracy it does not have.
    init_gyro_bias_sd_dps : a priori sd of the gyro bias after the static estimate (or of the
        turn-on bias when there is no static period).
    gyro_scale_sd, gyro_scale_corr_s : gyro scale factor error (not a state): the attitude
        noise gains ``(sd |omega|)^2 corr_s`` per second, a random walk that grows like the
        constant-scale error over a turn lasting ``corr_s``.
    antenna_lever_arm_b_m : GNSS antenna phase centre in the body frame, m.
    gnss_sd_scale : factor applied to the receiver's sigmas (receivers' GST are optimistic by
        some 20 %: 1.25 = 1 / 0.8, the simulator's ``RtkConfig.gst_factor``).
    gnss_correlated_fraction : share of the GNSS position error variance that is time-correlated.
    gnss_tau_s : correlation time per fix quality, s.
    default_sd_m : (horizontal, vertical) sigma per quality when a fix carries none.
    use_gnss_velocity, vel_sd_default_mps, vel_sd_vertical_factor : GNSS velocity updates.
    vel_sd_hdop : the default velocity sd (fixes without one, NMEA VTG) scaled by the fix's HDOP
        over the median HDOP (``ekf._default_vel_sd``).
    velocity_lag_s : latency of the receiver's velocities, s: a velocity averaged over the
        previous interval ``T`` describes the motion ``T / 2`` earlier (RTKLIB ``.pos``: 0.25 s,
        lag 0.125 s) and is observed at ``t - velocity_lag_s``.
    nhc, nhc_sd_mps, nhc_min_speed_mps, nhc_interval_s : non-holonomic constraint of a wheeled
        platform while moving: the body-frame lateral and vertical velocities are zero up to
        ``nhc_sd_mps`` (vibration, crab); makes the heading observable on straight lines.
    zupt, zupt_window_s, zupt_sd_mps, zupt_gyro_factor, zupt_accel_factor : zero-velocity
        updates; a window is stationary when its rate and acceleration sds are below these
        factors times the noise floor measured on the data (the quietest windows). The IMU
        window lags the start of motion by half its length, so a GNSS speed above 0.1 m/s
        vetoes a stop: the fix's velocity, its horizontal part when only that is known (NMEA
        VTG), else the displacement of the fixes over 1 s. Without the veto the update clamps
        the velocity to zero while the platform pulls away, and the NHC then turns that hidden
        velocity error into a heading error (35 deg on trailer seed 4, never recovered).
    nhc_sd_mps : the simulated platforms have no lateral/vertical velocity in the
        vibration-free body axes (the track's tangent is the body x axis, no crab; the
        vibration, which those axes remove, gives ``v sin(vibration)``, 7 / 13 mm/s rms at
        3.3 m/s, in the vibrating axes). The trailer optimism was not the NHC (see the ZUPT
        veto and ``ahrs_imu_reaid_*``); 0.05 instead of 0.02 still lowers the smoothed
        attitude NEES of trailer seeds 3 and 5 from 1.8 / 1.5 to 1.5 / 1.3 per dof, left
        for a later look (it would also loosen the boulevard runs).
    nhc_vertical_sd_mps : sd of the vertical row of the constraint, m/s; None (default):
        ``nhc_sd_mps``, on raw inertial data and on the AHRS's own output alike. The simulated
        truth obeys the row (1.5 mm/s rms vertical body velocity on boulevard seeds 54-57).
        The row was dropped on A1 data while it also applied in free-inertial gaps: there the
        A1 accelerations, corrected by the AHRS's nav-frame bias that follows its own tilt
        (a -16 mg forward step when the AHRS re-aids after the 40 s outage of boulevard seed
        51), make the vertical velocity drift, and at 0.6 m/s the row trades each 1 cm/s of it
        for 1 deg of pitch (seed 51: pitch 1.4 deg off inside the outage for a 0.13 deg sd).
    nhc_vertical_aid_s : the vertical row applies only while the last velocity aiding (an RTK
        fix, a GNSS or HS velocity taken) is at most this old, s. In a free-inertial gap the
        estimated velocity drifts by metres per second and the row would pin the pitch to that
        drift: on boulevard seed 51 (no RTK, no HS for 40 s) with the row at 0.02 m/s, smoothed
        pitch 1.48 deg off inside the outage for a 0.15 deg sd (pitch NEES 84); gated at 2 s:
        0.15 deg, NEES 0.28, vertical RMSE inside 0.26 -> 0.16 m (0.09 -> 0.02 m outside),
        boulevard 59 0.36 -> 0.13 m, trailer 51 0.23 -> 0.16 m. With the gate the row is on by
        default on AHRS output too. Tuning pool boulevard 54-61 (240 s, the pipeline's inputs),
        without / with the row: cloud 3D RMSE (the trajectory's share, at the true shot points)
        0.432 / 0.283 m (every seed better), roll RMSE outside the outages 0.677 / 0.556 deg,
        yaw 0.291 / 0.276 deg; the 16 surveys of the calibration test (seeds 1-16, 150 s, by the
        same proxy) 0.348 / 0.270 m, mean squared Mahalanobis 2.41 / 2.33, 95 % coverage 0.956 /
        0.964. The demo boulevard (seed 0) is the exception: cloud 0.256 / 0.313 m, its roll
        moved by -0.15 deg over the whole survey (0.27 -> 0.39 deg outside the outage; not
        understood). Each NHC row also carries the variance of its second-order term
        (:func:`~mobilemap.trajectory.measurements.nhc.nhc`).
    static_max_s : longest initial static period used for alignment, s.
    heading_source : "auto" (magnetometer, then GNSS course at the first motion), "mag", "gnss".
    mag_declination_rad : magnetic declination added to magnetic headings.
    init_heading_rad : heading to start from when neither source is available.
    course_min_speed_mps : speed above which the GNSS course gives the heading.
    mag_aid, mag_aid_after_s, mag_heading_sd_deg, mag_norm_gate, mag_dip_gate_deg : Mag/IMU
        heading aid of 9.4.1.2: after ``mag_aid_after_s`` without GNSS (the thesis uses 5 s;
        0 = always, which with the bias state below is consistent), white sd of one smoothed
        heading, field gates.
    mag_interval_s : time between two magnetic heading updates (the smoothed headings of
        neighbouring epochs share their errors).
    mag_bias_sd_deg, mag_bias_per_turn_deg, mag_bias_rw_dpsqrts : the magnetic heading bias
        state (uncalibrated hard/soft iron: 5-10 deg, declination, tilt): a priori sd, sd of its
        change per radian turned (the hard-iron error depends on the heading), random walk.
    mag_smooth_s : moving-average window of the magnetic heading (10.1.2: 5 x the AHRS rate).
    hs_vel, hs_vel_interval_s, hs_vel_sd_scale, hs_after_s : velocity of the high-sensitivity
        receiver (thesis 8.1.2) as a measurement whenever the RTK position is older than
        ``hs_after_s``: one fix every ``hs_vel_interval_s`` (its error is correlated over some
        seconds, so denser fixes would be averaged as if independent), weighted by its sAcc times
        ``hs_vel_sd_scale`` (1.25: the velocity error of such receivers is correlated over
        seconds, white 0.05 m/s plus 0.03 m/s with 5 s correlation in the simulator's
        ``HsConfig``, so the mean of N 1 Hz velocities has 1.5 times the variance of N white
        samples of the reported sAcc; the 1.25 factor restores it). It bounds the velocity
        error, hence the free-inertial drift, in
        RTK outages; the position of that receiver (metre-level bias) is not used.
    use_ahrs_attitude, ahrs_sd_rpy_deg : AHRS solution as attitude observation and its sigma.
    ahrs_imu, ahrs_imu_accel_bias_rw_mgsqrts : whether the inertial data are the AHRS's own
        output (A1 packets: rates and accelerations averaged over each output interval and
        corrected by the AHRS filter's running estimates); ``None`` = when their epochs are those
        of the AHRS solution. Such samples are integrated as interval means (not point samples:
        a half-interval lag, 25 ms at 20 Hz, turns a 2-8 Hz vibration of tenths of a degree into
        attitude errors of the same order), and the accelerometer bias gets an extra random walk
        (mg/sqrt(s)): the AHRS subtracts ``R_n^b b^n``, the nav-frame acceleration bias of its
        velocity filter, which takes up its own tilt error and wanders by 5-10 mg over 60-100 s
        on the simulated A1 streams (hence 0.65). Once the speed makes pitch observable
        (non-holonomic constraint), a constant-bias model turns that wander into optimistic tilts.
    ahrs_imu_accel_bias_frame : "nav" (default) or "body": the frame in which the accelerometer
        bias state of AHRS output is fixed. The AHRS440 A1 accelerations are already corrected
        by the AHRS's own nav-frame bias ``b^n`` (levelled by its filter), so what remains is,
        to first order, ``-(delta theta_ahrs x f^n)``: the AHRS's tilt error seen in the
        navigation frame, which does not turn with the platform. A body-frame state turns it
        with every curve, and the filter then reads the change as a tilt. Raw inertial data
        keep the body-frame bias. On the straight demo boulevard (seed 0) the difference is
        small (roll RMSE outside the outage 0.299 -> 0.271 deg); the initial tilt-bias
        correlation of the levelling follows the chosen frame.
    ahrs_imu_yaw_rw_dpsqrts : extra random walk of the heading of AHRS output, deg/sqrt(s).
        The A1 rates are corrected by the AHRS's running gyro bias estimate, which its heading
        updates (compass at 20 Hz with 4 deg noise, course) move about: on the simulated A1
        streams (demo seed 0, boulevard and trailer seeds 51 and 54) the integrated z-rate error
        over 10 s has an sd of 0.35-0.52 deg, over 30 s 0.76-1.15 deg, where the angle random
        walk alone gives 0.24 and 0.41 (0.075 deg/sqrt(s)); the excess, 0.017-0.020 deg^2/s, is
        this random walk (0.13). Without it the smoother's heading inside RTK outages was 2-3
        times too confident (yaw NEES per axis inside the outages 7.0 on boulevard seed 51, 4.9
        on trailer seed 51; with it and the tilt walk below 3.4 and 1.2). Not applied at rest.
        On boulevard seeds 54-61 (240 s) the A1 z-rate error against the truth fits a white
        0.07 deg/sqrt(s) plus a Gauss-Markov wander of 0.05 deg/s over 5 s (0.16 deg/sqrt(s)
        beyond a few seconds), outside the outages as much as inside; applying the walks
        everywhere (``ahrs_imu_rw_after_s = -1``) or that wander as the gyro bias model did not
        lower the yaw RMSE outside the outages (0.291 -> 0.296 and 0.332 deg, vertical row off).
    ahrs_imu_tilt_rw_dpsqrts : the same for roll and pitch, deg/sqrt(s) (the x and y rate
        errors over 10 s: 0.25-0.47 deg on the same streams, 0.03-0.13 deg/sqrt(s) in excess of
        the angle random walk, 0.08 on average). On boulevard seed 59, with no HS fix in a 30 s
        outage, a 0.44 deg pitch step of the A1 rates in 4 s leaks gravity into the forward
        velocity (4 m/s off after 30 s, forward sd 1.5 m/s without it).
    ahrs_imu_rw_after_s : both walks apply only while the last RTK fix is older than this, s.
        Between 10 Hz fixes the attitude is held by them and the NHC, and the walks there made
        the cloud pessimistic (16 boulevard surveys, the calibration test: mean squared
        Mahalanobis 2.18 for 3, against 2.83 without them).
    ahrs_imu_reaid_mgps, ahrs_imu_reaid_s, ahrs_imu_gap_s : re-aiding of the AHRS after a gap
        of its own GNSS aiding (the high-sensitivity receiver when there is one, else the RTK).
        While coasting, the AHRS's tilt drifts with its gyros and its velocity filter's bias
        ``b^n`` is frozen; when fixes return (gap longer than ``ahrs_imu_gap_s``, its 1 s
        timeout) that filter re-estimates ``b^n`` within about ``ahrs_imu_reaid_s``, and the
        A1 horizontal accelerations step by some ``ahrs_imu_reaid_mgps`` per second of gap (on
        the simulated trailer runs, aided by the RTK: 3.5 mg after 14 s, 8 mg after 23 s, 20 mg
        after 49 s of canopy, within 5-10 s). That variance, ``(k gap)^2`` per horizontal axis,
        is process noise of the accelerometer bias over the re-aiding window. The NHC makes the
        tilt follow the lateral/forward acceleration error, so without it the smoother ties the
        bias before and after an outage and claims tilts 2-3 times too good (roll NEES 3-9
        inside the outages of trailer seed 3).
    gate_chi2 : innovation gate (chi-square of the 3-dof innovation).
    restart_after_s : outage length after which a fix failing the gate inflates the position and
        velocity covariances (process noise sized on the innovation) and is taken.
    reject_run_max : consecutive rejected fixes after which the same is done (the fixes agree
        with each other, the filter does not).
    zupt_veto_speed_mps : GNSS speed above which no zero-velocity update is applied.
    course_update, course_update_min_speed_mps, course_crab_sd_deg, course_update_interval_s :
        heading from the motion: the course of the GNSS velocity as a measurement of the body
        yaw (thesis 8.15-8.17) above a speed, with a crab (sideslip, mounting) allowance, at most
        every interval (the velocity's error is correlated over the receiver's averaging).
        Off by default: it reads the same velocity samples as the velocity update, so both
        together count their noise twice, and the velocity update with the NHC already ties the
        yaw to the track (on the demo boulevard, NMEA VTG, it changed the yaw outside the outage
        from 0.21 to 0.19 deg RMS). The antenna velocity is moved to the navigation centre
        first (0.07 m/s rms of roll vibration times a 1.1 m antenna height on the simulated
        cart). With it on above 0.3 m/s (boulevard seeds 54-61, 240 s, vertical NHC row on):
        yaw RMSE outside the outages 0.276 -> 0.264 deg, cloud 0.283 -> 0.282 m; seeds 1-16
        (150 s) cloud 0.270 -> 0.268 m: a small gain that may be the double count, left off.
        What limits the yaw is the A1 z rate (``benchmarks/traj_yaw_budget.py``).
    rest_attitude_hold, zaru_interval_s : at rest (the ZUPT's stationarity over a whole
        filter interval, no GNSS speed above ``zupt_veto_speed_mps``) the attitude is held
        instead of integrating the gyros, and its error does not grow: the platform does not
        turn, and the angle random walk would otherwise move the yaw of a one-minute stop by
        half a degree, unobserved (the smoother would spread it over the stop). The gyro bias
        is then observed from the 1 s mean rate every ``zaru_interval_s`` (zero angular rate
        update).
    output_rate_hz : output epochs when no AHRS epochs are given.
    magimu : Mag/IMU filter of 9.4.1.2 (:mod:`mobilemap.trajectory.magimu`), default None (off).
        When set, the roll, pitch and iron-corrected magnetic heading of eq. 9.5-9.6, with the
        annex F covariance, correct the filter's attitude at the epochs where the thesis' three
        conditions hold (GNSS absent > 5 s, vertical gyro bias > 1 deg/s, undisturbed field),
        every ``magimu.interval_s``; the heading aid ``mag_aid`` is then not used (the same
        magnetometer data must not be counted twice).
    """

    gyro_arw_dpsh: float = 4.5
    accel_vrw_mpssqrth: float = 1.0
    gyro_bias_sd_dps: float = 0.04
    gyro_bias_tau_s: float = 100.0
    accel_bias_sd_mg: float = 0.5
    accel_bias_tau_s: float = 300.0
    init_accel_bias_sd_mg: float = 4.9
    accel_bias_constant: bool = True
    init_gyro_bias_sd_dps: float = 0.02
    gyro_scale_sd: float = 0.006
    gyro_scale_corr_s: float = 10.0
    antenna_lever_arm_b_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gnss_sd_scale: float = 1.25
    gnss_correlated_fraction: float = 0.7
    gnss_tau_s: dict[int, float] = field(
        default_factory=lambda: {
            int(FixQuality.RTK_FIXED): 2.0,
            int(FixQuality.RTK_FLOAT): 10.0,
            int(FixQuality.DGPS): 30.0,
            int(FixQuality.SINGLE): 30.0,
        }
    )
    default_sd_m: dict[int, tuple[float, float]] = field(
        default_factory=lambda: {
            int(FixQuality.RTK_FIXED): (0.015, 0.025),
            int(FixQuality.RTK_FLOAT): (0.2, 0.3),
            int(FixQuality.DGPS): (1.0, 2.0),
            int(FixQuality.SINGLE): (1.8, 3.0),
        }
    )
    use_gnss_velocity: bool = True
    velocity_lag_s: float = 0.0
    vel_sd_default_mps: float = 0.03
    vel_sd_vertical_factor: float = 1.7
    vel_sd_hdop: bool = True
    nhc: bool = True
    nhc_sd_mps: float = 0.02
    nhc_vertical_sd_mps: float | None = None
    nhc_vertical_aid_s: float = 2.0
    nhc_min_speed_mps: float = 0.2
    nhc_interval_s: float = 0.1
    zupt: bool = True
    zupt_window_s: float = 1.0
    zupt_sd_mps: float = 0.01
    zupt_gyro_factor: float = 1.6
    zupt_accel_factor: float = 1.6
    static_max_s: float = 120.0
    heading_source: str = "auto"
    mag_declination_rad: float = 0.0
    init_heading_rad: float = 0.0
    course_min_speed_mps: float = 0.3
    mag_aid: bool = True
    mag_aid_after_s: float = 0.0
    mag_heading_sd_deg: float = 1.5
    mag_interval_s: float = 2.0
    mag_bias_sd_deg: float = 8.5
    mag_bias_per_turn_deg: float = 8.5
    mag_bias_rw_dpsqrts: float = 0.02
    mag_norm_gate: float = 0.05
    mag_dip_gate_deg: float = 3.0
    mag_smooth_s: float = 5.0
    hs_vel: bool = True
    hs_vel_interval_s: float = 1.0
    hs_vel_sd_scale: float = 1.25
    hs_after_s: float = 0.5
    use_ahrs_attitude: bool = False
    ahrs_sd_rpy_deg: tuple[float, float, float] = (0.5, 0.5, 1.0)
    ahrs_imu: bool | None = None
    ahrs_imu_accel_bias_rw_mgsqrts: float = 0.65
    ahrs_imu_accel_bias_frame: str = "nav"
    ahrs_imu_yaw_rw_dpsqrts: float = 0.13
    ahrs_imu_tilt_rw_dpsqrts: float = 0.08
    ahrs_imu_rw_after_s: float = 1.0
    ahrs_imu_reaid_mgps: float = 0.3
    ahrs_imu_reaid_s: float = 10.0
    ahrs_imu_gap_s: float = 1.0
    gate_chi2: float = 30.0
    restart_after_s: float = 30.0
    reject_run_max: int = 20
    zupt_veto_speed_mps: float = 0.1
    course_update: bool = False
    course_update_min_speed_mps: float = 2.0
    course_crab_sd_deg: float = 1.0
    course_update_interval_s: float = 0.5
    rest_attitude_hold: bool = True
    zaru_interval_s: float = 1.0
    output_rate_hz: float = 20.0
    magimu: MagImuConfig | None = None

    def __post_init__(self) -> None:
        if self.heading_source not in ("auto", "mag", "gnss"):
            raise ValidationError(
                f"heading_source: found {self.heading_source!r}, expected 'auto', 'mag' or 'gnss'"
            )
        for name in (
            "gyro_arw_dpsh",
            "accel_vrw_mpssqrth",
            "gyro_bias_tau_s",
            "accel_bias_tau_s",
            "gnss_sd_scale",
            "zupt_window_s",
            "output_rate_hz",
        ):
            if not getattr(self, name) > 0:
                raise ValidationError(f"{name}: found {getattr(self, name)!r}, expected > 0")
        if self.ahrs_imu_accel_bias_frame not in ("nav", "body"):
            raise ValidationError(
                "ahrs_imu_accel_bias_frame: found"
                f" {self.ahrs_imu_accel_bias_frame!r}, expected 'nav' or 'body'"
            )
        if not (self.ahrs_imu_reaid_mgps >= 0 and self.ahrs_imu_reaid_s > 0):
            raise ValidationError(
                f"ahrs_imu_reaid_mgps, ahrs_imu_reaid_s: found {self.ahrs_imu_reaid_mgps!r},"
                f" {self.ahrs_imu_reaid_s!r}, expected >= 0 and > 0"
            )
        for name in ("ahrs_imu_yaw_rw_dpsqrts", "ahrs_imu_tilt_rw_dpsqrts"):
            if not getattr(self, name) >= 0:
                raise ValidationError(f"{name}: found {getattr(self, name)!r}, expected >= 0")
        if not self.ahrs_imu_accel_bias_rw_mgsqrts >= 0:
            raise ValidationError(
                "ahrs_imu_accel_bias_rw_mgsqrts: found"
                f" {self.ahrs_imu_accel_bias_rw_mgsqrts!r}, expected >= 0"
            )
