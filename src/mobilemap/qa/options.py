"""Settings of the accuracy assessment: the ``[options.assess]`` table of ``project.toml``.

(Defined here until the project file model takes it over.)
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["METHODS", "AssessOptions"]

#: Methods of ``mobilemap assess`` (``normalised`` comes with ``c2m`` and ``plan``).
METHODS = ("c2c", "c2m", "m3c2", "icp", "planes", "plan", "normalised")


class AssessOptions(BaseModel):
    """``[options.assess]``; lengths in metres."""

    model_config = ConfigDict(extra="forbid")

    max_distance_m: float = Field(1.0, gt=0, description="c2c and plan pairing distance")
    c2m_k: int = Field(12, ge=3, description="reference points of each local plane")
    c2m_radius_m: float = Field(1.0, gt=0, description="all of them within this radius")
    c2m_planarity: float = Field(0.05, gt=0, description="l0 < planarity * l1")
    c2m_max_distance_m: float = Field(0.3, gt=0, description="farther points are not paired")
    m3c2_normal_radius_m: float = Field(0.5, gt=0)
    m3c2_cylinder_radius_m: float = Field(0.25, gt=0)
    m3c2_half_length_m: float = Field(1.0, gt=0)
    m3c2_core_spacing: int = Field(20, ge=1, description="every n-th cloud point is a core point")
    icp_max_points: int = Field(40_000, ge=100, description="assessed points used by ICP")
    icp_max_distance_m: float = Field(1.0, gt=0)
    plane_min_points: int = Field(200, ge=10)
    plane_distance_m: float = Field(0.1, gt=0, description="RANSAC inlier distance")
    plan_sd_m: float = Field(0.05, ge=0, description="plan's digitising sd per axis")
    plan_max_distance_m: float = Field(1.0, gt=0)
    curved_rate_deg_s: float = Field(3.0, gt=0, description="yaw rate of a bend")
    chunk_points: int = Field(2_000_000, ge=1000)
