"""Where the clock fit's delays come from, and what the fit of the laptop clock returns.

:func:`rtk_delays`: the ZDA fit's delays from the arguments, else ``[options.sync]``, else the
defaults of :mod:`mobilemap.sync.clock_sources` (see :mod:`mobilemap.pipeline.clock_step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from mobilemap.errors import ConfigError
from mobilemap.project import number_option
from mobilemap.sync.clock import ClockCrossCheck, ClockFit
from mobilemap.sync.clock_sources import (
    DEFAULT_LOGGER_DELAY_S,
    DEFAULT_RTK_BAUD,
    DEFAULT_RTK_OUTPUT_DELAY_S,
    DEFAULT_SD_LOGGER_DELAY_S,
    DEFAULT_SD_RTK_OUTPUT_DELAY_S,
)

__all__ = ["LaptopClockFit", "rtk_delays"]


@dataclass(frozen=True, eq=False)
class LaptopClockFit:
    """The laptop clock the pipeline uses, and the other fit when there is one.

    Attributes
    ----------
    fit : ClockFit
        The fit of the chosen source.
    source : {"ahrs", "zda"}
        The chosen source.
    logger_delay_source : str
        Where the chosen source's logger delay came from (``"argument"``, ``"options"``,
        ``"default"``; ``"options (ahrs)"`` for a ZDA fit using the AHRS logger's).
    fits : dict of str to ClockFit
        Every fit made (``"ahrs"``, ``"zda"``).
    delay_sources : dict of str to str
        Where each delay came from, by option name (``"rtk_output_delay_s"``...).
    cross_check : ClockCrossCheck or None
        AHRS minus ZDA GPS time at the middle of the survey, when both were fitted.
    warnings : list of str
        The other source's failure (under ``on_error`` "warn"/"skip"), or an inconsistent
        cross-check.
    """

    fit: ClockFit
    source: str
    logger_delay_source: str
    fits: dict[str, ClockFit]
    delay_sources: dict[str, str] = field(default_factory=dict)
    cross_check: ClockCrossCheck | None = None
    warnings: list[str] = field(default_factory=list)


def rtk_delays(
    opt: dict[str, Any],
    output_delay_s: float | None,
    sd_output_delay_s: float | None,
    logger_delay_s: float | None,
    sd_logger_delay_s: float | None,
) -> tuple[float, float, float, float, float, dict[str, str]]:
    """(output delay, its sd, logger delay, its sd, baud, sources) for a ZDA fit."""
    src: dict[str, str] = {}
    if output_delay_s is not None:
        d_out, src["rtk_output_delay_s"] = float(output_delay_s), "argument"
    elif "rtk_output_delay_s" in opt:
        d_out, src["rtk_output_delay_s"] = (
            number_option(opt, "rtk_output_delay_s", section="sync"),
            "options",
        )
    else:
        d_out, src["rtk_output_delay_s"] = DEFAULT_RTK_OUTPUT_DELAY_S, "default"
    if sd_output_delay_s is not None:
        sd_out = float(sd_output_delay_s)
    elif "sd_rtk_output_delay_s" in opt:
        sd_out = number_option(opt, "sd_rtk_output_delay_s", section="sync")
    else:
        sd_out = DEFAULT_SD_RTK_OUTPUT_DELAY_S  # also for a delay given without its sd
    if logger_delay_s is not None:
        ld, src["rtk_logger_delay_s"] = float(logger_delay_s), "argument"
        sd_ld = float(sd_logger_delay_s) if sd_logger_delay_s is not None else 0.0
    else:
        for key, name in (("rtk", "options"), ("ahrs", "options (ahrs)")):
            if f"{key}_logger_delay_s" in opt:
                ld, src["rtk_logger_delay_s"] = (
                    number_option(opt, f"{key}_logger_delay_s", section="sync"),
                    name,
                )
                sd_key = f"sd_{key}_logger_delay_s"
                sd_ld = number_option(opt, sd_key, section="sync") if sd_key in opt else 0.0
                break
        else:
            ld, src["rtk_logger_delay_s"] = DEFAULT_LOGGER_DELAY_S, "default"
            sd_ld = DEFAULT_SD_LOGGER_DELAY_S
        if sd_logger_delay_s is not None:
            sd_ld = float(sd_logger_delay_s)
    if "rtk_baud" in opt:
        baud, src["rtk_baud"] = number_option(opt, "rtk_baud", section="sync"), "options"
    else:
        baud, src["rtk_baud"] = float(DEFAULT_RTK_BAUD), "default"
    for name, v in (("rtk_output_delay_s", d_out), ("rtk_logger_delay_s", ld), ("rtk_baud", baud)):
        if not (math.isfinite(v) and v >= 0.0) or (name == "rtk_baud" and v <= 0.0):
            raise ConfigError(f"{name} = {v!r}: expected a non-negative number (baud > 0)")
    if not (sd_out >= 0.0 and sd_ld >= 0.0):
        raise ConfigError(f"delay sds must be non-negative, got {sd_out!r} and {sd_ld!r}")
    return d_out, sd_out, ld, sd_ld, baud, src
