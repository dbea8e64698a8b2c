"""Tie points between the photos of a strip: SIFT features, ratio test, RANSAC, tracks.

Each photo's SIFT keypoints (OpenCV) are matched with those of the next ``max_gap`` photos
(nearest and second-nearest descriptor, kept when their distance ratio is below ``ratio``);
the matches of a pair are kept when a fundamental matrix fits them by RANSAC (``ransac_px``) and
only its inliers stay. Matches chain into tracks (union-find on (photo, keypoint)); a track that
holds two keypoints of one photo is dropped (an ambiguous chain).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mobilemap.errors import ConfigError

__all__ = ["PairStats", "Tracks", "detect", "match_strip"]


@dataclass(frozen=True, eq=False)
class Tracks:
    """Observations of tie points: track ``point[i]`` seen in photo ``photo[i]`` at pixel
    ``px[i]`` (col, row)."""

    point: np.ndarray
    photo: np.ndarray
    px: np.ndarray
    n_points: int
    pairs: list[PairStats] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.point)


@dataclass(frozen=True)
class PairStats:
    """Matching of photos i and j: ratio-test matches and RANSAC inliers."""

    i: int
    j: int
    matches: int
    inliers: int


def _cv2():  # noqa: ANN202
    try:
        import cv2
    except ImportError:  # pragma: no cover
        raise ConfigError("tie points need OpenCV: pip install 'mobilemap[photo]'") from None
    return cv2


def detect(image: np.ndarray, n_features: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """SIFT keypoints (N, 2) pixel (col, row) and descriptors (N, 128) of a grey image."""
    cv2 = _cv2()
    sift = cv2.SIFT_create(nfeatures=int(n_features))
    kp, desc = sift.detectAndCompute(np.asarray(image, np.uint8), None)
    pts = np.array([k.pt for k in kp], float).reshape(-1, 2)
    if desc is None:
        desc = np.zeros((0, 128), np.float32)
    return pts, desc


def _match_pair(
    da: np.ndarray, db: np.ndarray, pa: np.ndarray, pb: np.ndarray, ratio: float, ransac_px: float
) -> tuple[np.ndarray, int]:
    cv2 = _cv2()
    if len(da) < 8 or len(db) < 8:
        return np.zeros((0, 2), int), 0
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
    good = np.array(
        [
            (m[0].queryIdx, m[0].trainIdx)
            for m in knn
            if len(m) == 2 and m[0].distance < ratio * m[1].distance
        ],
        int,
    ).reshape(-1, 2)
    if len(good) < 15:
        return np.zeros((0, 2), int), len(good)
    _, mask = cv2.findFundamentalMat(
        pa[good[:, 0]].astype(np.float32),
        pb[good[:, 1]].astype(np.float32),
        cv2.FM_RANSAC,
        ransac_px,
        0.999,
    )
    if mask is None:
        return np.zeros((0, 2), int), len(good)
    return good[mask.ravel().astype(bool)], len(good)


def match_strip(
    keypoints: list[tuple[np.ndarray, np.ndarray]],
    *,
    max_gap: int = 2,
    ratio: float = 0.75,
    ransac_px: float = 1.0,
    min_inliers: int = 20,
) -> Tracks:
    """Tracks of a strip of photos in their time order.

    Parameters
    ----------
    keypoints : list of (pts (N, 2), desc (N, 128)) per photo (:func:`detect`)
    max_gap : int
        Photo i is matched with photos i+1 .. i+max_gap.
    ratio, ransac_px : float
        Ratio test and RANSAC threshold (pixels).
    min_inliers : int
        A pair with fewer inliers contributes nothing (no overlap).
    """
    offs = np.cumsum([0] + [len(p) for p, _ in keypoints])
    parent = np.arange(offs[-1])

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    stats = []
    for i in range(len(keypoints)):
        for j in range(i + 1, min(i + 1 + max_gap, len(keypoints))):
            pa, da = keypoints[i]
            pb, db = keypoints[j]
            m, n_good = _match_pair(da, db, pa, pb, ratio, ransac_px)
            keep = len(m) >= min_inliers
            stats.append(PairStats(i, j, n_good, len(m) if keep else 0))
            if not keep:
                continue
            for a, b in m:
                ra, rb = find(int(offs[i] + a)), find(int(offs[j] + b))
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(a) for a in range(offs[-1])], int)
    photo = np.repeat(np.arange(len(keypoints)), np.diff(offs))
    uniq, inv = np.unique(roots, return_inverse=True)
    size = np.bincount(inv)
    # a track holding two keypoints of one photo is ambiguous
    order = np.lexsort((photo, inv))
    s_inv, s_ph = inv[order], photo[order]
    same = (np.diff(s_inv) == 0) & (np.diff(s_ph) == 0)
    bad = np.zeros(len(uniq), bool)
    bad[s_inv[1:][same]] = True
    ok_track = (size >= 2) & ~bad
    keep_obs = ok_track[inv]
    new_id = -np.ones(len(uniq), int)
    new_id[ok_track] = np.arange(int(ok_track.sum()))
    pts = np.concatenate([p for p, _ in keypoints]) if offs[-1] else np.zeros((0, 2))
    return Tracks(
        point=new_id[inv[keep_obs]],
        photo=photo[keep_obs],
        px=pts[keep_obs],
        n_points=int(ok_track.sum()),
        pairs=stats,
    )


def select_tracks(tracks: Tracks, max_points: int, seed: int = 0) -> Tracks:
    """At most ``max_points`` tracks: the longest first (ties in a seeded random order),
    renumbered from 0."""
    if tracks.n_points <= max_points:
        return tracks
    length = np.bincount(tracks.point, minlength=tracks.n_points)
    tie = np.random.default_rng(seed).random(tracks.n_points)
    keep = np.zeros(tracks.n_points, bool)
    keep[np.lexsort((tie, -length))[:max_points]] = True
    new_id = np.cumsum(keep) - 1
    sel = keep[tracks.point]
    return Tracks(
        new_id[tracks.point[sel]], tracks.photo[sel], tracks.px[sel], int(max_points), tracks.pairs
    )
