"""Speed of the GNSS/INS filter on the real car drive (54,758 IMU epochs, 11 x 15 s outages).

Prints ``filter_forward_rate <epochs/s> epochs/s`` (the compiled forward pass alone, CPU time of
this process, best of three after a warm-up that loads or compiles the numba cache) and
``filter_smoother_rate <epochs/s> epochs/s`` (forward pass plus RTS smoother).

    python benchmarks/filter_bench.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from drive_fixture import LEVER_ARM_B_M, load_drive  # noqa: E402
from mobilemap.trajectory import ekf  # noqa: E402
from mobilemap.trajectory.ekf_config import platform_settings  # noqa: E402
from mobilemap.trajectory.rts import rts_smooth  # noqa: E402


def main() -> None:
    d = load_drive()
    cfg = ekf.EkfConfig(
        antenna_lever_arm_b_m=LEVER_ARM_B_M, velocity_lag_s=0.125, **platform_settings("car")
    )
    n = len(d.imu)
    ekf.ekf_forward(d.gnss, d.imu, config=cfg)  # warm-up: cache load / compilation
    best_f = best_s = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        fwd = ekf.ekf_forward(d.gnss, d.imu, config=cfg)
        t1 = time.process_time()
        rts_smooth(fwd)
        t2 = time.process_time()
        best_f, best_s = min(best_f, t1 - t0), min(best_s, t2 - t0)
    print(f"filter_forward_rate {n / best_f:.0f} epochs/s")
    print(f"filter_smoother_rate {n / best_s:.0f} epochs/s")


if __name__ == "__main__":
    main()
