"""Pose of the navigation centre at the laser shot times (thesis 8.1, 10.1.2).

The trajectory is sampled at the AHRS rate (20 Hz) or denser; every laser shot needs the pose at
its own time. :func:`pose_at` interpolates, between the two epochs that bracket each time:

- **position**: ``method="hermite"`` (default) is the cubic Hermite interpolant of latitude,
  longitude and height whose end slopes are the trajectory velocities turned into geodetic rates
  (``dlat/dt = v_n / (M + h)``, ``dlon/dt = v_e / ((N + h) cos lat)``, ``dh/dt = -v_d``). An
  interval where either end has no velocity (NaN) falls back to linear interpolation.
  ``method="linear"`` is linear in latitude, longitude and height, which is how the simulator
  defines the truth between its motion samples (:func:`mobilemap.sim.scanner.true_pose`).
- **attitude**: on SO(3), ``R(w) = R_i exp(w log(R_i^T R_{i+1}))`` (slerp), which never
  interpolates angle by angle and is therefore safe across the +/-180 deg heading wrap. The body
  angular rate of that interpolant, ``omega_b = log(R_i^T R_{i+1}) / dt``, is returned for the
  synchronisation error (eq. 7.23).
- **velocity** and the **covariances** (position, velocity, attitude): linear, weight ``1 - w``
  on the earlier epoch and ``w`` on the later one (the thesis interpolates covariances linearly,
  10.1.2). Where the trajectory has no velocity, the chord velocity of the position is used.

``w = (t - t_i) / (t_{i+1} - t_i)``; at an epoch the result is that epoch's value exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from mobilemap import frames
from mobilemap.errors import ValidationError
from mobilemap.records import Trajectory

__all__ = [
    "Pose",
    "PositionMethod",
    "TrajTable",
    "check_times",
    "dcm2rotvec",
    "interp_attitude",
    "interp_position",
    "locate",
    "pose_at",
    "rotvec2dcm",
    "traj_table",
]

Float = NDArray[np.float64]
PositionMethod = Literal["hermite", "linear"]


@dataclass(frozen=True, eq=False)
class Pose:
    """Interpolated pose of the navigation centre at M times.

    Attributes
    ----------
    t_gps_s : (M,) s
    lat_rad, lon_rad, h_m : (M,) geodetic WGS84, ellipsoidal height.
    vel_ned_mps : (M, 3) m/s, velocity in the local NED frame.
    r_b_n : (M, 3, 3), ``R_b^n``.
    omega_nb_b_radps : (M, 3) rad/s, angular rate of the body relative to NED, body axes, of the
        attitude interpolant (``dR_b^n/dt = R_b^n skew(omega)``).
    cov_pos_ned_m2, cov_vel_ned_m2ps2, cov_rpy_rad2 : (M, 3, 3), NaN where unknown.
    index : (M,) int, the earlier bracketing epoch.
    weight : (M,) float, ``w`` in [0, 1]: the later epoch's weight.
    """

    t_gps_s: Float
    lat_rad: Float
    lon_rad: Float
    h_m: Float
    vel_ned_mps: Float
    r_b_n: Float
    omega_nb_b_radps: Float
    cov_pos_ned_m2: Float
    cov_vel_ned_m2ps2: Float
    cov_rpy_rad2: Float
    index: NDArray[np.int64]
    weight: Float

    def __len__(self) -> int:
        return int(self.t_gps_s.size)

    @property
    def rpy_rad(self) -> Float:
        """(M, 3) rad, roll, pitch, yaw of ``r_b_n`` (yaw in [-pi, pi))."""
        return frames.dcm2rpy(self.r_b_n)

    def ecef_m(self) -> Float:
        """(M, 3) m, ECEF position of the navigation centre."""
        return np.stack(frames.geodetic2ecef(self.lat_rad, self.lon_rad, self.h_m), axis=-1)


def locate(t_traj: ArrayLike, t: ArrayLike) -> tuple[NDArray[np.int64], Float]:
    """Bracketing interval and weight of every query time.

    Parameters
    ----------
    t_traj : (N,) s, strictly increasing, N >= 2.
    t : (M,) s, inside ``[t_traj[0], t_traj[-1]]``.

    Returns
    -------
    index : (M,) int in [0, N - 2], the earlier epoch.
    weight : (M,) in [0, 1], ``(t - t_i) / (t_{i+1} - t_i)``; 0 at an epoch (1 only at the last).

    Raises
    ------
    ValidationError
        Fewer than 2 epochs, non-finite or out-of-span query times.
    """
    tt = np.asarray(t_traj, dtype=np.float64)
    tq = np.asarray(t, dtype=np.float64)
    check_times(tt, tq)
    # side="right" - 1: a time equal to an epoch gets that epoch with w = 0 (exact there)
    i = np.clip(np.searchsorted(tt, tq, side="right") - 1, 0, tt.size - 2).astype(np.int64)
    w = (tq - tt[i]) / (tt[i + 1] - tt[i])
    return i, np.clip(w, 0.0, 1.0)


def check_times(tt: Float, tq: Float) -> None:
    """Raise :class:`ValidationError` unless ``tq`` are finite and inside ``tt``'s span.

    Parameters
    ----------
    tt : (N,) s, trajectory epochs, N >= 2.  tq : (M,) s, query times.
    """
    if tt.ndim != 1 or tt.size < 2:
        raise ValidationError(f"trajectory needs at least 2 epochs, got shape {tt.shape}")
    if tq.size:
        lo, hi = float(np.min(tq)), float(np.max(tq))  # NaN propagates into both
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValidationError("query times must be finite")
        if lo < tt[0] or hi > tt[-1]:
            raise ValidationError(
                f"query times [{lo!r}, {hi!r}] outside the trajectory span [{tt[0]!r}, {tt[-1]!r}]"
            )


def dcm2rotvec(r: ArrayLike) -> Float:
    """Rotation vector (axis times angle, rad) of rotation matrices, shape (..., 3, 3) -> (..., 3).

    Uses scipy's quaternion route, accurate for angles near 0 and near pi.
    """
    from scipy.spatial.transform import Rotation

    m = np.asarray(r, dtype=np.float64)
    out = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_rotvec()
    return np.asarray(out.reshape(m.shape[:-2] + (3,)), dtype=np.float64)


def rotvec2dcm(v: ArrayLike) -> Float:
    """Rotation matrices ``exp(skew(v))`` (Rodrigues), shape (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=np.float64)
    th = np.linalg.norm(v, axis=-1)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    # sin(t)/t and (1 - cos t)/t^2, with their series below 1e-8 rad
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(ths)) / ths**2)
    k = frames.skew(v)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return np.asarray(eye + a[..., None, None] * k + b[..., None, None] * (k @ k))


def _geodetic_rates(traj: Trajectory) -> Float:
    """(N, 3) d(lat, lon, h)/dt from the NED velocity, NaN where the velocity is unknown."""
    m, n = frames.radii_of_curvature(traj.lat_rad)
    v = traj.vel_ned_mps
    dlat = v[:, 0] / (m + traj.h_m)  # north velocity over the meridian radius
    dlon = v[:, 1] / ((n + traj.h_m) * np.cos(traj.lat_rad))  # east over the parallel radius
    dh = -v[:, 2]  # height rate is minus the down velocity
    return np.stack([dlat, dlon, dh], axis=-1)


def pose_at(traj: Trajectory, t_gps_s: ArrayLike, *, method: PositionMethod = "hermite") -> Pose:
    """Interpolate the trajectory at arbitrary times (see the module docstring).

    Parameters
    ----------
    traj : Trajectory
        At least 2 epochs. Longitude may cross +/-180 deg (it is unwrapped per interval).
    t_gps_s : (M,) s
        Inside the trajectory's span.
    method : {"hermite", "linear"}
        Position interpolant.

    Returns
    -------
    Pose

    Raises
    ------
    ValidationError
        Unknown method, times outside the span or a too short trajectory.
    """
    if method not in ("hermite", "linear"):
        raise ValidationError(f"method: expected 'hermite' or 'linear', got {method!r}")
    tq = np.atleast_1d(np.asarray(t_gps_s, dtype=np.float64))
    tt = traj.t_gps_s
    i, w = locate(tt, tq)
    j = i + 1
    dt = tt[j] - tt[i]
    w1 = 1.0 - w  # weight of the earlier epoch
    pos = np.stack([traj.lat_rad, traj.lon_rad, traj.h_m], axis=-1)
    p0, p1 = pos[i], pos[j]
    # longitude unwrapped across the antimeridian within the interval
    dpos = p1 - p0
    dpos[:, 1] = frames.wrap_angle(dpos[:, 1])
    lin = p0 + w[:, None] * dpos
    chord = dpos / dt[:, None]  # geodetic rate of the linear interpolant
    if method == "hermite":
        rates = _geodetic_rates(traj)
        m0, m1 = rates[i] * dt[:, None], rates[j] * dt[:, None]
        ok = np.all(np.isfinite(m0) & np.isfinite(m1), axis=-1)
        w2, w3 = w * w, w * w * w
        h10 = w3 - 2.0 * w2 + w  # basis of the start slope
        h11 = w3 - w2  # basis of the end slope
        h01 = 3.0 * w2 - 2.0 * w3  # basis of the end value (h00 = 1 - h01)
        herm = p0 + h01[:, None] * dpos + h10[:, None] * m0 + h11[:, None] * m1
        posq = np.where(ok[:, None], herm, lin)
    else:
        posq = lin
    lon = frames.wrap_angle(posq[:, 1])
    # velocity: linear in the samples, or the chord velocity of the position where unknown
    vel = w1[:, None] * traj.vel_ned_mps[i] + w[:, None] * traj.vel_ned_mps[j]
    bad = ~np.all(np.isfinite(vel), axis=-1)
    if bad.any():
        m_r, n_r = frames.radii_of_curvature(posq[bad, 0])
        h_b = posq[bad, 2]
        c = chord[bad]
        vel[bad] = np.stack(
            [c[:, 0] * (m_r + h_b), c[:, 1] * (n_r + h_b) * np.cos(posq[bad, 0]), -c[:, 2]],
            axis=-1,
        )
    # attitude: slerp on SO(3) from the interval's relative rotation
    r_all = frames.rpy2dcm(traj.rpy_rad)
    uniq, inv = np.unique(i, return_inverse=True)
    rel = np.swapaxes(r_all[uniq], -1, -2) @ r_all[uniq + 1]  # R_i^T R_{i+1}
    phi = dcm2rotvec(rel)[inv]  # (M, 3) rotation vector of the interval, body axes
    r_q = r_all[i] @ rotvec2dcm(w[:, None] * phi)
    r_q = np.where((w == 1.0)[:, None, None], r_all[j], r_q)  # exact at the last epoch
    omega = phi / dt[:, None]

    def lin_cov(c: Float) -> Float:
        return np.asarray(w1[:, None, None] * c[i] + w[:, None, None] * c[j])

    return Pose(
        t_gps_s=tq,
        lat_rad=np.asarray(posq[:, 0]),
        lon_rad=np.asarray(lon, dtype=np.float64),
        h_m=np.asarray(posq[:, 2]),
        vel_ned_mps=np.asarray(vel),
        r_b_n=np.asarray(r_q),
        omega_nb_b_radps=np.asarray(omega),
        cov_pos_ned_m2=lin_cov(traj.cov_pos_ned_m2),
        cov_vel_ned_m2ps2=lin_cov(traj.cov_vel_ned_m2ps2),
        cov_rpy_rad2=lin_cov(traj.cov_rpy_rad2),
        index=i,
        weight=w,
    )


# --- compiled per-point interpolation shared by the georeferencing and uncertainty kernels ------


@dataclass(frozen=True, eq=False)
class TrajTable:
    """The trajectory pre-digested for the compiled kernels (one row per epoch or interval).

    Attributes
    ----------
    t : (N,) s.  pos : (N, 3) lat, lon, h.  rate : (N, 3) d(lat, lon, h)/dt (NaN: unknown).
    vel : (N, 3) m/s NED (NaN: unknown).  dcm : (N, 3, 3) ``R_b^n``.
    phi : (N - 1, 3) rad, rotation vector of ``R_i^T R_{i+1}``.
    cov_pos, cov_rpy : (N, 3, 3), NaN where unknown.  hermite : bool.
    cpos : (N - 1, 9), per interval the cubic ``delta(w) = ((c w + b) w + a) w`` of (lat, lon, h)
        from the earlier epoch, as (a_lat, a_lon, a_h, b_..., c_...): the Hermite interpolant of
        :func:`pose_at` expanded once per interval (linear where a rate is unknown).
    trig : (N, 4) sin lat, cos lat, sin lon, cos lon of every epoch.
    """

    t: Float
    pos: Float
    rate: Float
    vel: Float
    dcm: Float
    phi: Float
    cov_pos: Float
    cov_rpy: Float
    hermite: bool
    cpos: Float
    trig: Float


def traj_table(traj: Trajectory, method: PositionMethod = "hermite") -> TrajTable:
    """Precompute what :func:`pose_at` needs per epoch, for the compiled kernels."""
    if method not in ("hermite", "linear"):
        raise ValidationError(f"method: expected 'hermite' or 'linear', got {method!r}")
    if len(traj) < 2:
        raise ValidationError(f"trajectory needs at least 2 epochs, got {len(traj)}")
    r_all = frames.rpy2dcm(traj.rpy_rad)
    phi = dcm2rotvec(np.swapaxes(r_all[:-1], -1, -2) @ r_all[1:])
    pos = np.stack([traj.lat_rad, traj.lon_rad, traj.h_m], axis=-1)
    rate = _geodetic_rates(traj)
    dt = np.diff(traj.t_gps_s)[:, None]
    d = pos[1:] - pos[:-1]
    d[:, 1] = frames.wrap_angle(d[:, 1])
    m0, m1 = rate[:-1] * dt, rate[1:] * dt
    herm = np.all(np.isfinite(m0) & np.isfinite(m1), axis=-1, keepdims=True)
    herm &= method == "hermite"
    # Hermite basis regrouped in powers of w: a w + b w^2 + c w^3
    a = np.where(herm, m0, d)
    b = np.where(herm, 3.0 * d - 2.0 * m0 - m1, 0.0)
    c = np.where(herm, -2.0 * d + m0 + m1, 0.0)
    trig = np.stack(
        [np.sin(traj.lat_rad), np.cos(traj.lat_rad), np.sin(traj.lon_rad), np.cos(traj.lon_rad)],
        axis=-1,
    )
    return TrajTable(
        t=np.ascontiguousarray(traj.t_gps_s),
        pos=np.ascontiguousarray(pos),
        rate=np.ascontiguousarray(rate),
        vel=np.ascontiguousarray(traj.vel_ned_mps),
        dcm=np.ascontiguousarray(r_all),
        phi=np.ascontiguousarray(phi),
        cov_pos=np.ascontiguousarray(traj.cov_pos_ned_m2),
        cov_rpy=np.ascontiguousarray(traj.cov_rpy_rad2),
        hermite=method == "hermite",
        cpos=np.ascontiguousarray(np.concatenate([a, b, c], axis=-1)),
        trig=np.ascontiguousarray(trig),
    )


@njit(cache=True, inline="always")
def _wrap(a: float) -> float:
    w = (a + np.pi) % (2.0 * np.pi) - np.pi
    return w - 2.0 * np.pi if w >= np.pi else w


@njit(cache=True, inline="always")
def interp_position(
    i: int, w: float, t: Float, pos: Float, rate: Float, hermite: bool, out: Float
) -> None:
    """Position (lat, lon, h) of :func:`pose_at` for one time, into ``out`` (3,)."""
    j = i + 1
    dt = t[j] - t[i]
    d0 = pos[j, 0] - pos[i, 0]
    d1 = _wrap(pos[j, 1] - pos[i, 1])
    d2 = pos[j, 2] - pos[i, 2]
    ok = hermite
    if ok:
        for k in range(3):
            if not (np.isfinite(rate[i, k]) and np.isfinite(rate[j, k])):
                ok = False
    if ok:
        w2 = w * w
        w3 = w2 * w
        h10 = w3 - 2.0 * w2 + w
        h11 = w3 - w2
        h01 = 3.0 * w2 - 2.0 * w3
        out[0] = pos[i, 0] + h01 * d0 + (h10 * rate[i, 0] + h11 * rate[j, 0]) * dt
        out[1] = pos[i, 1] + h01 * d1 + (h10 * rate[i, 1] + h11 * rate[j, 1]) * dt
        out[2] = pos[i, 2] + h01 * d2 + (h10 * rate[i, 2] + h11 * rate[j, 2]) * dt
    else:
        out[0] = pos[i, 0] + w * d0
        out[1] = pos[i, 1] + w * d1
        out[2] = pos[i, 2] + w * d2
    out[1] = _wrap(out[1])


@njit(cache=True, inline="always")
def interp_attitude(i: int, w: float, dcm: Float, phi: Float, out: Float) -> None:
    """``R_b^n`` of :func:`pose_at` for one time (slerp), into ``out`` (3, 3)."""
    if w == 1.0:
        for a in range(3):
            for b in range(3):
                out[a, b] = dcm[i + 1, a, b]
        return
    vx = w * phi[i, 0]
    vy = w * phi[i, 1]
    vz = w * phi[i, 2]
    th2 = vx * vx + vy * vy + vz * vz
    th = np.sqrt(th2)
    if th < 1e-8:
        sa = 1.0 - th2 / 6.0
        sb = 0.5 - th2 / 24.0
    else:
        sa = np.sin(th) / th
        sb = (1.0 - np.cos(th)) / th2
    # exp(skew(v)) = I + a K + b K^2, K^2 = v v^T - |v|^2 I
    e00 = 1.0 + sb * (vx * vx - th2)
    e11 = 1.0 + sb * (vy * vy - th2)
    e22 = 1.0 + sb * (vz * vz - th2)
    e01 = -sa * vz + sb * vx * vy
    e10 = sa * vz + sb * vx * vy
    e02 = sa * vy + sb * vx * vz
    e20 = -sa * vy + sb * vx * vz
    e12 = -sa * vx + sb * vy * vz
    e21 = sa * vx + sb * vy * vz
    for a in range(3):
        r0 = dcm[i, a, 0]
        r1 = dcm[i, a, 1]
        r2 = dcm[i, a, 2]
        out[a, 0] = r0 * e00 + r1 * e10 + r2 * e20
        out[a, 1] = r0 * e01 + r1 * e11 + r2 * e21
        out[a, 2] = r0 * e02 + r1 * e12 + r2 * e22
