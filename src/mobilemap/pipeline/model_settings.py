"""``[options.model]`` (and the scanner's errors of ``[options.georeference]``) to the settings
of :mod:`mobilemap.model`."""

from __future__ import annotations

from typing import Any

from mobilemap.project import ModelOptions

__all__ = ["settings_from_options"]


def settings_from_options(opts: ModelOptions, georef: dict[str, Any] | None = None) -> Any:
    """The :class:`mobilemap.model.street.ModelSettings` of ``[options.model]`` (and the scanner's
    independent errors of ``[options.georeference]``, the weights of the fits)."""
    g = georef or {}
    from mobilemap.model.ransac import RansacSettings
    from mobilemap.model.street import ModelSettings
    from mobilemap.model.vegetation import VegetationSettings

    r = RansacSettings(
        kappa=opts.kappa,
        min_threshold_m=opts.min_threshold_m,
        max_threshold_resolution=opts.max_threshold_resolution,
        max_threshold_floor_m=opts.max_threshold_floor_m,
        max_threshold_cap_m=opts.max_threshold_cap_m,
        normal_tolerance_deg=opts.normal_tolerance_deg,
        candidates=opts.candidates,
        sample=opts.sample,
        min_points=opts.min_points,
        min_area_m2=opts.min_area_m2,
        max_planes=opts.max_planes,
        patch_cell_resolution=opts.patch_cell_resolution,
        seed=opts.seed,
    )
    v = VegetationSettings(
        grow_m=opts.veg_grow_m,
        min_zero_share=opts.veg_min_zero_share,
        min_scatter=opts.veg_min_scatter,
    )
    const = float(g.get("range_sd_const_m", 0.002))
    per_m = float(g.get("range_sd_per_m", 1e-4))
    ang = max(float(g.get("h_angle_sd_rad", 1.2e-5)), float(g.get("v_angle_sd_rad", 1.2e-5)))
    return ModelSettings(
        range_sd_const_m=const,
        range_sd_per_m=per_m,
        angle_sd_rad=ang,
        ransac=r,
        vegetation=v,
        correlation_time_s=opts.correlation_time_s,
        alpha_resolution=opts.alpha_resolution,
        min_alpha_m=opts.min_alpha_m,
        simplify_resolution=opts.simplify_resolution,
    )
