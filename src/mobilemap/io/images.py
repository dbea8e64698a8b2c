"""Photos as grey images for feature matching (OpenCV, the ``photo`` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mobilemap.errors import ConfigError, ParseError

__all__ = ["read_grey"]


def read_grey(path: str | Path) -> np.ndarray:
    """The photo at ``path`` as an (H, W) uint8 grey image.

    Raises
    ------
    ConfigError
        OpenCV is not installed (``pip install mobilemap[photo]``).
    ParseError
        No such file, or a file OpenCV cannot decode as an image.
    """
    try:
        import cv2
    except ImportError:  # pragma: no cover - the photo extra is in the test extras
        raise ConfigError("reading photos needs OpenCV: pip install 'mobilemap[photo]'") from None
    p = Path(path)
    if not p.is_file():
        raise ParseError("no such photo", source=str(p))
    data = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE) if data.size else None
    if img is None:
        raise ParseError("not an image OpenCV can decode (damaged or not a photo)", source=str(p))
    return np.asarray(img, dtype=np.uint8)
