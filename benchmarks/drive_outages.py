"""Drift of the GNSS/INS filter in the data authors' outage schedule on the real car drive.

11 outages of 15 s (one every 45 s, the first 40 s after the first GNSS epoch) cut from
``../shared/realdata/gnss-imu-drive``; per outage the largest horizontal distance of the antenna
to the original RTK-fixed epochs, RMS and maximum over the outages (as
``../shared/checks/08-trajectory.py score``). Prints ``forward_drift_rms``, ``forward_drift_max``,
``smoother_drift_rms``, ``smoother_drift_max`` (m) and ``smoother_coverage95`` (share of the
removed fixed epochs inside the 95 % horizontal ellipse).

    python benchmarks/drive_outages.py [imu_time_offset_s]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from drive_fixture import IMU_TIME_OFFSET_S, LEVER_ARM_B_M, load_drive, score_drive  # noqa: E402
from mobilemap.trajectory import ekf  # noqa: E402
from mobilemap.trajectory.ekf_config import platform_settings  # noqa: E402
from mobilemap.trajectory.rts import rts_smooth  # noqa: E402


def main() -> None:
    off = float(sys.argv[1]) if len(sys.argv) > 1 else IMU_TIME_OFFSET_S
    d = load_drive(off)
    cfg = ekf.EkfConfig(
        antenna_lever_arm_b_m=LEVER_ARM_B_M, velocity_lag_s=0.125, **platform_settings("car")
    )
    fwd = ekf.ekf_forward(d.gnss, d.imu, config=cfg)
    f = score_drive(fwd.to_trajectory("ekf"), d)
    s = score_drive(rts_smooth(fwd).to_trajectory("ekf-rts"), d)
    print(f"forward_drift_rms {f['rms_m']:.3f} m")
    print(f"forward_drift_max {f['max_m']:.3f} m")
    print(f"smoother_drift_rms {s['rms_m']:.3f} m")
    print(f"smoother_drift_max {s['max_m']:.3f} m")
    print(f"smoother_coverage95 {s['coverage95']:.3f} share")


if __name__ == "__main__":
    main()
