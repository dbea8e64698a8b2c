"""Test-wide settings: property-based tests are derandomised so every run checks the same cases
(set HYPOTHESIS_PROFILE=explore to draw new ones)."""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
