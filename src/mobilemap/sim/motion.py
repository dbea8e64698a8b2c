"""The true motion of the platform's navigation centre: :class:`mobilemap.records.Motion`.

The container lives in :mod:`mobilemap.records` so that the truth files are read without the
simulator; this module keeps the simulator's historical import path for it.
"""

from mobilemap.records import Motion

__all__ = ["Motion"]
