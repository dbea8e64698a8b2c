"""Synchronisation (thesis 7.5, 11.2): a GPS time for every laser shot and every photo.

- :mod:`.clock`: the laptop clock against GPS time from the AHRS arrival stamps;
- :mod:`.columns`: columns of a shot stream from the horizontal-angle jumps (7.5.2);
- :mod:`.shots`: shot times from the ``.bin`` announcements, pauses, shot period;
- :mod:`.latency`: the scanner's announcement latency from the bench of 7.5.4;
- :mod:`.camera`: photo times from the computer's file times or EXIF sub-seconds (11.2);
- :mod:`.plot`: a figure of the synchronisation.

Stages take and return containers; they never open files.
"""

from mobilemap.sync.camera import CameraTimes, camera_times, exif2pc_s
from mobilemap.sync.clock import ClockFit, fit_laptop_clock, serial_wire_time_s
from mobilemap.sync.columns import ColumnCheck, ColumnSplit, check_columns, split_columns
from mobilemap.sync.latency import LatencyEstimate, detect_turns, estimate_latency
from mobilemap.sync.shots import ShotTiming, estimate_shot_times, shot_slots, timestamp_shots

__all__ = [
    "CameraTimes",
    "ClockFit",
    "ColumnCheck",
    "ColumnSplit",
    "LatencyEstimate",
    "ShotTiming",
    "camera_times",
    "check_columns",
    "detect_turns",
    "estimate_latency",
    "estimate_shot_times",
    "exif2pc_s",
    "fit_laptop_clock",
    "serial_wire_time_s",
    "shot_slots",
    "split_columns",
    "timestamp_shots",
]
