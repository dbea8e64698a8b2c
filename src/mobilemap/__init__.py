"""mobilemap: post-processing for mobile laser mapping with low-cost sensors."""

from mobilemap.errors import MobilemapError

__all__ = ["MobilemapError", "__version__"]
__version__ = "0.1.0"
