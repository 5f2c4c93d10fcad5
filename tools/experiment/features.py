"""Feature matching between two grey frames with OpenCV's detectors and R2D2's own keypoints.

Every detector answers the same question — how many correspondences between frame A and frame B survive a
geometric check — so their counts can be compared with each other and with the image-utility metrics:

* ``orb`` / ``akaze``: OpenCV's detector + binary descriptor, brute-force Hamming k=2 matching, Lowe ratio
  test (best < 0.8 × second best), one-to-one (a B feature claimed by several A features keeps the closest),
  then RANSAC fundamental-matrix inliers.
* ``klt``: Shi–Tomasi corners (``goodFeaturesToTrack``) of A tracked into B by pyramidal Lucas–Kanade, kept if
  tracking B back to A lands within 1 px of the start (forward–backward check), then RANSAC inliers.
* ``r2d2`` / ``faster2d2``: R2D2's detector (3×3 local maxima of repeatability with repeatability ≥ 0.7 and
  reliability ≥ 0.7, the best 1000 by repeatability × reliability) and its 128-d descriptors from the
  ``models/*_desc.onnx`` network, mutual-nearest-neighbour matching, then RANSAC inliers.

RANSAC needs 8 correspondences; with fewer (dark, blank or noise frames) the count is 0 — no geometry can
vouch for them — and no function here raises for a frame that simply has too little to match.
"""

import os
from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
DETECTORS = ("orb", "klt", "akaze", "r2d2", "faster2d2")
BINARY = ("orb", "akaze")
NETWORKS = {
    "r2d2": os.path.join(ROOT, "models", "r2d2_WASF_N16_desc.onnx"),
    "faster2d2": os.path.join(ROOT, "models", "faster2d2_WASF_N16_desc.onnx"),
}
MIN_RANSAC = 8
RANSAC_SEED = 0
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)[:, None, None]
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)[:, None, None]


@dataclass(frozen=True)
class Settings:
    """Every tunable of the matchers, recorded in results.json so a number can be traced to its recipe."""

    orb_features: int = 1000
    max_corners: int = 1000
    corner_quality: float = 0.01
    corner_min_distance: int = 7
    klt_window: int = 21
    klt_levels: int = 3
    fb_max_px: float = 1.0
    ratio: float = 0.8
    ransac_px: float = 1.0
    ransac_confidence: float = 0.999
    ransac_iterations: int = 2000
    r2d2_threshold: float = 0.7
    r2d2_keypoints: int = 1000
    # R2D2 at full 640x480 costs seconds a frame on a laptop CPU; wider frames are area-downsampled to this
    # width first (issue 9 measured the detector at 320x200). Narrower frames are used as they are.
    r2d2_width: int = 320


DEFAULT = Settings()


@dataclass(frozen=True)
class Features:
    """Keypoints (N×2 float32, x/y in the pixels of the image they were detected in) and their descriptors."""

    points: np.ndarray
    descriptors: np.ndarray

    def __len__(self):
        return len(self.points)


def check_detector(name):
    if name not in DETECTORS:
        raise ValueError(f"unknown detector {name!r}; expected one of {', '.join(DETECTORS)}")


def _empty(dim, dtype):
    return Features(np.zeros((0, 2), np.float32), np.zeros((0, dim), dtype))


def _opencv_features(img, detector, settings):
    if detector == "orb":
        algo = cv2.ORB_create(nfeatures=settings.orb_features)
    else:
        algo = cv2.AKAZE_create()
    keypoints, descriptors = algo.detectAndCompute(img, None)
    if descriptors is None or not keypoints:
        return _empty(algo.descriptorSize(), np.uint8)
    return Features(np.array([k.pt for k in keypoints], np.float32), descriptors)


_sessions = {}


def _session(detector):
    if detector not in _sessions:
        import onnxruntime as ort

        path = NETWORKS[detector]
        if not os.path.exists(path):
            raise FileNotFoundError(f"{path}: R2D2 descriptor model missing (tools/export-r2d2 writes it)")
        options = ort.SessionOptions()
        # One thread keeps the floating-point reduction order, hence the 0.7 threshold decisions, fixed.
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        _sessions[detector] = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    return _sessions[detector]


def r2d2_input(img, settings=DEFAULT):
    """The frame as the network sees it: area-downsampled to ``settings.r2d2_width`` if wider."""
    h, w = img.shape
    if w <= settings.r2d2_width:
        return img
    size = (settings.r2d2_width, max(1, round(h * settings.r2d2_width / w)))
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def r2d2_maps(img, detector, settings=DEFAULT):
    """Repeatability, reliability (H×W) and descriptors (128×H×W) of the network input of ``img``."""
    small = r2d2_input(img, settings)
    rgb = np.repeat(small[None].astype(np.float32) / 255.0, 3, axis=0)
    x = ((rgb - IMAGENET_MEAN) / IMAGENET_STD)[None].astype(np.float32)
    session = _session(detector)
    out = dict(zip([o.name for o in session.get_outputs()], session.run(None, {"image": x})))
    return out["repeatability"][0, 0], out["reliability"][0, 0], out["descriptors"][0]


def r2d2_keypoints(rep, rel, settings=DEFAULT):
    """Indices (ys, xs) of R2D2 detections, best first: 3×3 maxima over the thresholds, top-k by rep·rel."""
    maxima = rep == cv2.dilate(rep, np.ones((3, 3), np.uint8))
    keep = maxima & (rep >= settings.r2d2_threshold) & (rel >= settings.r2d2_threshold)
    ys, xs = np.nonzero(keep)
    order = np.argsort(-(rep[ys, xs] * rel[ys, xs]), kind="stable")[: settings.r2d2_keypoints]
    return ys[order], xs[order]


def _r2d2_features(img, detector, settings):
    rep, rel, desc = r2d2_maps(img, detector, settings)
    ys, xs = r2d2_keypoints(rep, rel, settings)
    # The Fast-R2D2 head may return a map a pixel smaller than an odd-sized input; place its keypoints in
    # the network input's pixels so the RANSAC threshold means the same for both models.
    h_in, w_in = r2d2_input(img, settings).shape
    scale = np.array([w_in / rep.shape[1], h_in / rep.shape[0]], np.float32)
    points = (np.stack([xs, ys], axis=1).astype(np.float32) + 0.5) * scale - 0.5
    return Features(points, np.ascontiguousarray(desc[:, ys, xs].T))


def detect(img, detector, settings=DEFAULT):
    """Keypoints + descriptors of a descriptor-based detector (``orb``, ``akaze``, ``r2d2``, ``faster2d2``)."""
    check_detector(detector)
    if detector == "klt":
        raise ValueError("klt has no descriptors: use corners() and klt_track()")
    if detector in BINARY:
        return _opencv_features(img, detector, settings)
    return _r2d2_features(img, detector, settings)


def ransac_inliers(points_a, points_b, settings=DEFAULT):
    """Boolean mask of the correspondences consistent with one fundamental matrix (all False if < 8)."""
    n = len(points_a)
    if n < MIN_RANSAC:
        return np.zeros(n, bool)
    # Seeded per call, so a count does not depend on which matches were computed before it.
    cv2.setRNGSeed(RANSAC_SEED)
    f, mask = cv2.findFundamentalMat(
        np.float32(points_a), np.float32(points_b), cv2.FM_RANSAC,
        settings.ransac_px, settings.ransac_confidence, settings.ransac_iterations,
    )
    # On failure OpenCV returns F = None and leaves the mask uninitialised.
    if f is None or mask is None:
        return np.zeros(n, bool)
    return mask.ravel() != 0


def _putative_binary(fa, fb, settings):
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(fa.descriptors, fb.descriptors, k=2)
    best = {}
    for pair in pairs:
        if len(pair) < 2:
            continue
        m, second = pair
        if m.distance < settings.ratio * second.distance:
            held = best.get(m.trainIdx)
            if held is None or (m.distance, m.queryIdx) < (held.distance, held.queryIdx):
                best[m.trainIdx] = m
    chosen = sorted(best.values(), key=lambda m: m.queryIdx)
    return np.array([[m.queryIdx, m.trainIdx] for m in chosen], np.int64).reshape(-1, 2)


def _putative_mutual(fa, fb):
    similarity = fa.descriptors @ fb.descriptors.T
    ab = np.argmax(similarity, axis=1)
    ba = np.argmax(similarity, axis=0)
    ia = np.nonzero(ba[ab] == np.arange(len(fa)))[0]
    return np.stack([ia, ab[ia]], axis=1).astype(np.int64)


def correspond(fa, fb, settings=DEFAULT):
    """Verified one-to-one correspondences between two frames' features, as a K×2 array of (ia, ib)."""
    if len(fa) < 2 or len(fb) < 2:
        return np.zeros((0, 2), np.int64)
    if fa.descriptors.dtype == np.uint8:
        pairs = _putative_binary(fa, fb, settings)
    else:
        pairs = _putative_mutual(fa, fb)
    keep = ransac_inliers(fa.points[pairs[:, 0]], fb.points[pairs[:, 1]], settings)
    return pairs[keep]


def corners(img, settings=DEFAULT, max_corners=None, mask=None):
    """Shi–Tomasi corners (N×2 float32); ``mask`` (uint8, 0 = forbidden) keeps them off existing tracks."""
    found = cv2.goodFeaturesToTrack(
        img, max_corners or settings.max_corners, settings.corner_quality, settings.corner_min_distance,
        mask=mask,
    )
    return np.zeros((0, 2), np.float32) if found is None else found.reshape(-1, 2)


def klt_track(img_a, img_b, points_a, settings=DEFAULT):
    """Track ``points_a`` from A into B; returns (indices into points_a, their B positions) that survive."""
    if len(points_a) < MIN_RANSAC:
        return np.zeros(0, np.int64), np.zeros((0, 2), np.float32)
    params = dict(
        winSize=(settings.klt_window, settings.klt_window), maxLevel=settings.klt_levels,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01),
    )
    p0 = np.float32(points_a).reshape(-1, 1, 2)
    p1, ok_fwd, _ = cv2.calcOpticalFlowPyrLK(img_a, img_b, p0, None, **params)
    back, ok_back, _ = cv2.calcOpticalFlowPyrLK(img_b, img_a, p1, None, **params)
    fb_error = np.linalg.norm((back - p0).reshape(-1, 2), axis=1)
    good = np.nonzero((ok_fwd.ravel() == 1) & (ok_back.ravel() == 1) & (fb_error <= settings.fb_max_px))[0]
    p1 = p1.reshape(-1, 2)
    keep = ransac_inliers(p0.reshape(-1, 2)[good], p1[good], settings)
    return good[keep], p1[good[keep]]


def matched_points(img_a, img_b, detector, settings=DEFAULT, features_a=None, features_b=None):
    """Pixel coordinates (N×2 each, A then B) of the verified correspondences between two frames: ORB, AKAZE
    and R2D2 match their detections (given, or detected here); KLT tracks A's corners into B."""
    if detector == "klt":
        points = corners(img_a, settings)
        kept, moved = klt_track(img_a, img_b, points, settings)
        return points[kept], moved
    fa = features_a if features_a is not None else detect(img_a, detector, settings)
    fb = features_b if features_b is not None else detect(img_b, detector, settings)
    pairs = correspond(fa, fb, settings)
    return fa.points[pairs[:, 0]], fb.points[pairs[:, 1]]


def matches(img_a, img_b, detector, settings=DEFAULT):
    """Verified correspondences between two grey uint8 frames for one detector (0 when there are too few)."""
    check_detector(detector)
    if detector == "klt":
        return len(klt_track(img_a, img_b, corners(img_a, settings), settings)[0])
    return len(correspond(detect(img_a, detector, settings), detect(img_b, detector, settings), settings))


def load_gray(path, shape: Optional[tuple] = None):
    """A Mono8 PNG as a 2-D uint8 array; ``shape`` (h, w), if given, is enforced. Colour is an error."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: image not found")
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"{path}: not a readable image")
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"{path}: expected a Mono8 (8-bit grey) image, got shape {img.shape} {img.dtype}")
    if shape is not None and img.shape != tuple(shape):
        raise ValueError(f"{path}: expected {shape[1]}x{shape[0]} (run.json width x height), "
                         f"got {img.shape[1]}x{img.shape[0]}")
    return img
