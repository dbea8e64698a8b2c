"""The platform's true motion: a track along the street and the kinematics along it.

Frame: the local NED frame at the scenario origin ``(lat0, lon0, h0)``, which is the road surface
at the start of the track (``Motion.pos_ned_m`` is relative to it; the navigation centre rides
``nav_height_m`` above the road, so its down coordinate is about ``-nav_height_m``).

The track (:class:`Track`) is a planar curve given by its heading as a function of arc length:
constant on straight stretches, changing with a quintic smoothstep on curves so that the
curvature is continuous. The speed along it rises and falls with quintic ramps between static
periods, so position is C2 and accelerations and angular rates are physical.

Attitude: yaw is the track heading; pitch follows the road's small undulations; roll the road's
crossfall; on top a vibration of a few tenths of a degree (a sum of sines) while moving. Rates are
computed by central differences on a 4x finer grid and decimated, so they agree with the attitude
to about 1e-4 relative.

Ideal sensors: ``omega_ib_b = omega_nb_b + R_n^b (omega_ie^n + omega_en^n)`` and
``f_b = R_n^b (a^n + (2 omega_ie^n + omega_en^n) x v^n - g^n)`` with ``g^n = (0, 0, g)``; at rest
and level, ``f_b = (0, 0, -g)`` (body z down).

Attitude is expressed against the local level at the current position (what an AHRS measures):
the platform is designed in the origin frame and rotated by the small angle between the origin's
NED frame and the current one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mobilemap import frames
from mobilemap.records import Motion
from mobilemap.sim.scenario import Scenario

__all__ = ["Track", "build_motion", "make_track", "moving_distance_m", "origin_rad", "t0_gps_s"]

_DS = 0.02  # arc-length step of the track grid, m
_FINE = 4  # oversampling of the motion grid for derivatives


def _smooth5(x: np.ndarray) -> np.ndarray:
    """Quintic smoothstep on [0, 1] (zero first and second derivatives at both ends)."""
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _smooth5_int(x: np.ndarray) -> np.ndarray:
    """Integral of :func:`_smooth5` from 0 to x (x clipped to [0, 1], linear beyond 1)."""
    xc = np.clip(x, 0.0, 1.0)
    return xc**4 * (2.5 - 3.0 * xc + xc * xc) + np.maximum(x - 1.0, 0.0)


@dataclass(frozen=True, eq=False)
class Track:
    """A planar track: position and heading as functions of arc length.

    Attributes
    ----------
    s_m : (M,) m, arc-length grid (step 2 cm).
    ne_m : (M, 2) m, north and east of the track in the origin's NED frame.
    heading_rad : (M,) rad, unwrapped heading (0 north, pi/2 east).
    curvature_per_m : (M,) 1/m, d heading / ds.
    straights : (K, 2) m, arc-length intervals of the straight stretches.
    """

    s_m: np.ndarray
    ne_m: np.ndarray
    heading_rad: np.ndarray
    curvature_per_m: np.ndarray
    straights: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def at(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (N, 2), heading (N,) and curvature (N,) at arc lengths ``s_m`` (N,)."""
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        ne = np.stack(
            [np.interp(s, self.s_m, self.ne_m[:, 0]), np.interp(s, self.s_m, self.ne_m[:, 1])],
            axis=-1,
        )
        return (
            ne,
            np.interp(s, self.s_m, self.heading_rad),
            np.interp(s, self.s_m, self.curvature_per_m),
        )


def origin_rad(scenario: Scenario) -> tuple[float, float, float]:
    """(lat0_rad, lon0_rad, h0_m) of the scenario's local frame."""
    return np.deg2rad(scenario.lat0_deg), np.deg2rad(scenario.lon0_deg), scenario.h0_m


def t0_gps_s(scenario: Scenario) -> float:
    """GPS time of the start of the survey, s."""
    from mobilemap.timebase import week_tow2gps

    return float(week_tow2gps(scenario.gps_week, scenario.start_tow_s))


def _moving_time_s(scenario: Scenario) -> float:
    m = scenario.motion
    return max(scenario.duration_s - m.static_start_s - m.static_end_s, 0.0)


def moving_distance_m(scenario: Scenario) -> float:
    """Nominal distance travelled (mean speed times moving time, ramps counted half), m."""
    m = scenario.motion
    tm = _moving_time_s(scenario)
    return m.speed_mps * max(tm - m.ramp_s, 0.0)


def make_track(scenario: Scenario, rng: np.random.Generator) -> Track:
    """Draw a track of straight stretches and smooth curves, long enough for the scenario.

    Parameters
    ----------
    scenario : Scenario
    rng : numpy Generator
        Drives the stretch lengths and curve angles.
    """
    m = scenario.motion
    need = 1.3 * moving_distance_m(scenario) + 60.0
    pieces: list[tuple[str, float, float]] = []  # (kind, length, heading change)
    total = 0.0
    first = True
    while total < need:
        lo, hi = m.straight_length_m
        ls = float(rng.uniform(lo, hi)) + (30.0 if first else 0.0)
        first = False
        pieces.append(("straight", ls, 0.0))
        total += ls
        if total >= need:
            break
        ang = np.deg2rad(rng.uniform(*m.curve_angle_deg)) * (1.0 if rng.random() < 0.5 else -1.0)
        # quintic heading profile: peak curvature 1.875 * angle / length = 1 / radius
        lc = 1.875 * abs(ang) * m.curve_radius_m
        pieces.append(("curve", lc, float(ang)))
        total += lc
    n = int(np.ceil(total / _DS)) + 1
    s = np.arange(n) * _DS
    heading = np.full(n, np.deg2rad(m.heading0_deg))
    curv = np.zeros(n)
    straights = []
    s0 = 0.0
    psi0 = float(np.deg2rad(m.heading0_deg))
    for kind, length, ang in pieces:
        sel = s >= s0
        x = (s[sel] - s0) / length
        if kind == "straight":
            straights.append((s0, s0 + length))
            heading[sel] = psi0
            curv[sel] = 0.0
        else:
            heading[sel] = psi0 + ang * _smooth5(x)
            xc = np.clip(x, 0.0, 1.0)
            curv[sel] = np.where(x <= 1.0, ang / length * 30.0 * xc**2 * (1.0 - xc) ** 2, 0.0)
            psi0 += ang
        s0 += length
    # trapezoidal integration of the unit tangent (2 cm steps: error ~1e-8 m)
    c, sn = np.cos(heading), np.sin(heading)
    ne = np.zeros((n, 2))
    ne[1:, 0] = np.cumsum(0.5 * (c[1:] + c[:-1]) * _DS)
    ne[1:, 1] = np.cumsum(0.5 * (sn[1:] + sn[:-1]) * _DS)
    return Track(
        s_m=s, ne_m=ne, heading_rad=heading, curvature_per_m=curv, straights=np.array(straights)
    )


def _speed_profile(
    scenario: Scenario, rng: np.random.Generator, t_rel: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length s(t), speed ds/dt and tangential acceleration, on times since the start."""
    m = scenario.motion
    t_start = m.static_start_s
    t_stop = scenario.duration_s - m.static_end_s
    tm = t_stop - t_start
    if tm <= 0.0 or m.speed_mps <= 0.0:
        z = np.zeros_like(t_rel)
        return z, z.copy(), z.copy()
    ramp = min(m.ramp_s, tm / 3.0)
    # slow speed variations: a few sines in 1/120..1/20 Hz, faded in and out with the ramps
    k = 4
    f = rng.uniform(1.0 / 120.0, 1.0 / 20.0, k)
    ph = rng.uniform(0.0, 2.0 * np.pi, k)
    amp = m.speed_variation_mps / np.sqrt(k) * rng.uniform(0.5, 1.0, k)
    x = t_rel - t_start
    up = _smooth5(x / ramp)
    down = _smooth5((tm - x) / ramp)
    env = up * down
    w = 2.0 * np.pi * f
    var = np.sum(amp[:, None] * np.sin(w[:, None] * x[None, :] + ph[:, None]), axis=0)
    dvar = np.sum(amp[:, None] * w[:, None] * np.cos(w[:, None] * x[None, :] + ph[:, None]), axis=0)
    v = env * (m.speed_mps + var)
    # derivatives of the envelope (quintic smoothstep derivative 30 x^2 (1-x)^2)
    xu = np.clip(x / ramp, 0.0, 1.0)
    xd = np.clip((tm - x) / ramp, 0.0, 1.0)
    dup = 30.0 * xu**2 * (1 - xu) ** 2 / ramp
    ddown = -30.0 * xd**2 * (1 - xd) ** 2 / ramp
    denv = dup * down + up * ddown
    a = denv * (m.speed_mps + var) + env * dvar
    v = np.where((x > 0) & (x < tm), v, 0.0)
    a = np.where((x > 0) & (x < tm), a, 0.0)
    # arc length by trapezoidal integration on the (fine, uniform) grid
    dt = t_rel[1] - t_rel[0] if t_rel.size > 1 else 1.0
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    return s, v, a


def _vibration(
    cfg_amp_deg: tuple[float, float, float],
    band_hz: tuple[float, float],
    rng: np.random.Generator,
    t: np.ndarray,
    gain: np.ndarray,
) -> np.ndarray:
    """(N, 3) rad: roll, pitch, yaw vibration, a sum of 5 sines per axis, scaled by ``gain``."""
    out = np.zeros((t.size, 3))
    for ax in range(3):
        f = rng.uniform(band_hz[0], band_hz[1], 5)
        ph = rng.uniform(0.0, 2.0 * np.pi, 5)
        a = np.deg2rad(cfg_amp_deg[ax]) / np.sqrt(5.0 / 2.0) * rng.uniform(0.5, 1.0, 5)
        out[:, ax] = np.sum(
            a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None]), axis=0
        )
    return out * gain[:, None]


def build_motion(
    scenario: Scenario, rng: np.random.Generator, *, track: Track | None = None
) -> Motion:
    """The true motion of the navigation centre for ``scenario``, at ``scenario.motion_rate_hz``.

    Parameters
    ----------
    scenario : Scenario
    rng : numpy Generator
        Drives the speed variations, the road undulations and the vibration (and the track,
        when ``track`` is not given: a child generator is spawned for it).
    track : Track, optional
        The track to follow (the one the scene was built around); drawn when omitted.

    Returns
    -------
    Motion
        On a uniform grid from the survey start over ``scenario.duration_s`` (both ends included).
    """
    if track is None:
        track = make_track(scenario, rng.spawn(1)[0])
    m = scenario.motion
    rate = scenario.motion_rate_hz
    n = int(round(scenario.duration_s * rate)) + 1
    nf = (n - 1) * _FINE + 1
    dtf = 1.0 / (rate * _FINE)
    tf = np.arange(nf) * dtf
    s, v, a_t = _speed_profile(scenario, rng, tf)
    if s[-1] > track.length_m:
        raise ValueError(f"track of {track.length_m:.1f} m shorter than the path {s[-1]:.1f} m")
    ne, psi, kappa = track.at(s)
    moving_f = v > 1e-3
    # road: undulations of a few cm over 5-30 m give pitch of about a degree
    lam = rng.uniform(5.0, 30.0, 3)
    ph = rng.uniform(0.0, 2 * np.pi, 3)
    amp = m.grade * lam / (2 * np.pi) / 3.0
    k_ = 2 * np.pi / lam
    z_up = np.sum(amp[:, None] * np.sin(k_[:, None] * s[None, :] + ph[:, None]), axis=0)
    dz = np.sum((amp * k_)[:, None] * np.cos(k_[:, None] * s[None, :] + ph[:, None]), axis=0)
    ddz = -np.sum((amp * k_**2)[:, None] * np.sin(k_[:, None] * s[None, :] + ph[:, None]), axis=0)
    z_up -= z_up[0]
    # position, velocity, acceleration in the origin frame
    cpsi, spsi = np.cos(psi), np.sin(psi)
    pos0 = np.stack([ne[:, 0], ne[:, 1], -(m.nav_height_m + z_up)], axis=-1)
    vel0 = np.stack([v * cpsi, v * spsi, -dz * v], axis=-1)
    acc0 = np.stack(
        [
            a_t * cpsi - v * v * kappa * spsi,  # tangential + centripetal
            a_t * spsi + v * v * kappa * cpsi,
            -(ddz * v * v + dz * a_t),
        ],
        axis=-1,
    )
    # attitude in the origin frame: heading, road pitch and crossfall, vibration while moving
    gain = np.clip(v / max(m.speed_mps, 1e-9), 0.0, 1.0) if m.speed_mps > 0 else np.zeros_like(v)
    vib = _vibration(m.vibration_deg, m.vibration_hz, rng, tf, gain)
    roll = np.arctan(m.crossfall) + vib[:, 0]
    pitch = np.arctan(dz) + vib[:, 1]
    yaw = psi + vib[:, 2]
    lat0, lon0, h0 = origin_rad(scenario)
    lat, lon, h = frames.ned2geodetic(pos0[:, 0], pos0[:, 1], pos0[:, 2], lat0, lon0, h0)
    att = np.stack([roll, pitch, np.unwrap(yaw)], axis=-1)
    c_e_n0 = frames.dcm_ecef2ned(lat0, lon0)
    keep = np.arange(0, nf, _FINE)
    out = {k: np.empty((keep.size, 3)) for k in ("rpy", "vel", "acc", "w", "f")}
    # block by block (bounded memory): only every _FINE-th sample is kept, the others serve the
    # central differences of the attitude
    blk = 4096 * _FINE
    for a in range(0, nf, blk):
        lo, hi = max(a - 1, 0), min(a + blk + 1, nf)
        sel = slice(lo, hi)
        # origin NED -> local NED at the current position
        c_n0_n = frames.dcm_ecef2ned(lat[sel], lon[sel]) @ c_e_n0.T
        r_b_n = c_n0_n @ frames.rpy2dcm(att[sel])
        # body rates relative to n from the rotation derivative: skew(w) = R^T dR/dt
        dr = np.gradient(r_b_n, dtf, axis=0)
        w_sk = np.einsum("nji,njk->nik", r_b_n, dr)
        k = keep[(keep >= a) & (keep < min(a + blk, nf))] - lo
        r_b_n, w_sk, c_n0_n = r_b_n[k], w_sk[k], c_n0_n[k]
        gi = k + lo
        omega_nb_b = 0.5 * np.stack(
            [w_sk[:, 2, 1] - w_sk[:, 1, 2], w_sk[:, 0, 2] - w_sk[:, 2, 0],
             w_sk[:, 1, 0] - w_sk[:, 0, 1]],
            axis=-1,
        )  # fmt: skip
        vel = np.einsum("nij,nj->ni", c_n0_n, vel0[gi])
        acc = np.einsum("nij,nj->ni", c_n0_n, acc0[gi])
        w_ie = frames.earth_rate_ned(lat[gi])
        w_en = frames.transport_rate_ned(lat[gi], h[gi], vel)
        r_n_b = np.transpose(r_b_n, (0, 2, 1))
        g_n = np.zeros_like(acc)
        g_n[:, 2] = np.asarray(frames.gravity_ned(lat[gi], h[gi]))
        f_n = acc + np.cross(2.0 * w_ie + w_en, vel) - g_n
        ko = gi // _FINE
        out["rpy"][ko] = frames.dcm2rpy(r_b_n)
        out["vel"][ko] = vel
        out["acc"][ko] = acc
        out["w"][ko] = omega_nb_b + np.einsum("nij,nj->ni", r_n_b, w_ie + w_en)
        out["f"][ko] = np.einsum("nij,nj->ni", r_n_b, f_n)
    sl = slice(None, None, _FINE)
    return Motion(
        t_gps_s=t0_gps_s(scenario) + tf[sl],
        lat_rad=lat[sl],
        lon_rad=lon[sl],
        h_m=h[sl],
        pos_ned_m=pos0[sl],
        vel_ned_mps=out["vel"],
        acc_ned_mps2=out["acc"],
        rpy_rad=out["rpy"],
        omega_ib_b_radps=out["w"],
        f_b_mps2=out["f"],
        moving=moving_f[sl],
        lat0_rad=float(lat0),
        lon0_rad=float(lon0),
        h0_m=float(h0),
    )
