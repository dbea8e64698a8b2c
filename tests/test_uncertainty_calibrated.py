"""The per-point uncertainty is calibrated: neither optimistic nor pessimistic (issue check).

On simulated boulevard surveys processed with the estimated trajectory (ekf-rts), the mean
squared Mahalanobis error of the points (3 dof) must lie in [0.8 x 3, 1.25 x 3] and 93-97 % of
the points must fall inside their 95 % ellipsoid.

The statistics are pooled over several surveys (the same number of points from each): within
one survey the points share one realisation of the trajectory's slowly varying errors, so their
Mahalanobis distances are not independent draws of chi-square(3); over surveys they are. The
points' uncertainty is almost all trajectory (roll, yaw, position), whose errors are nearly
constant over a 150 s survey, so each survey is close to one draw: per-survey coverage ranges
from about 0.75 to 1.00, and 8 surveys left the pooled coverage at the mercy of the seeds drawn
(seeds 1-8 gave 98.5 %, seeds 9-16 91.3 % with the same filter). 16 surveys narrow that spread
enough for the 93-97 % window (seeds 1-16: 94.9 %, mean 2.83).
"""

from __future__ import annotations

import numpy as np
import pytest

from mobilemap.io.las import read_las
from mobilemap.io.truth import read_truth_shots
from mobilemap.pipeline.run import run_project
from mobilemap.qa.truth import CHI2_3_95, cov6_to_matrix
from mobilemap.sim.project import simulate_project

pytestmark = pytest.mark.slow

SEEDS = range(1, 17)
PER_SURVEY = 20_000


def _mahalanobis2(root) -> np.ndarray:
    cloud = read_las(root / "products" / "cloud.laz").data
    truth = read_truth_shots(root / "truth" / "shots.csv.gz")
    _, ia, ib = np.intersect1d(
        cloud.shot_id.astype(np.int64), truth["shot_id"], return_indices=True
    )
    assert ia.size == len(cloud)  # every point joins its true shot
    err = cloud.xyz_m[ia] - truth["xyz_m"][ib]
    cov = cov6_to_matrix(cloud.cov6_m2[ia])
    return np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])


def test_cloud_uncertainty_is_calibrated(tmp_path):
    rng = np.random.default_rng(0)
    pooled = []
    for seed in SEEDS:
        root = tmp_path / f"s{seed}"
        simulate_project(
            root, "boulevard", seed=seed, duration_s=150, camera=False, reference=False
        )
        run_project(root, method="ekf-rts")
        m = _mahalanobis2(root)
        pooled.append(rng.choice(m, size=min(PER_SURVEY, m.size), replace=False))
    m = np.concatenate(pooled)
    assert 0.8 * 3 <= m.mean() <= 1.25 * 3, m.mean()
    assert 0.93 <= np.mean(m <= CHI2_3_95) <= 0.97, np.mean(m <= CHI2_3_95)
