"""Where the real recordings live (../shared/realdata, see its README), for the reader tests.

``MOBILEMAP_REALDATA`` overrides; otherwise the ``shared/realdata`` folder beside the checkout,
then the workplace's ``/work/shared/realdata``.
"""

from __future__ import annotations

import os
from pathlib import Path


def _find() -> Path:
    env = os.environ.get("MOBILEMAP_REALDATA")
    if env:
        return Path(env)
    beside = Path(__file__).resolve().parents[2] / "shared" / "realdata"
    return beside if beside.is_dir() else Path("/work/shared/realdata")


REAL = _find()
