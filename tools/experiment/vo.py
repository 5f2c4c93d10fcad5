"""Visual odometry against the simulator's ground truth.

For a pair of frames, the relative camera motion is estimated from matched points: an essential matrix by
RANSAC with the known intrinsics, then ``cv2.recoverPose``. It is compared with the true relative pose from
``frames.csv``: the rotation error is the angle of R_est·R_trueᵀ, and the translation-direction error is the
angle between the two unit translations (monocular VO has no scale). A pair **fails** when it has fewer than
``MIN_INLIERS`` inliers or a rotation error above ``MAX_ROTATION_ERROR_DEG``.

Frames: the simulator's camera has x right, y up, z forward; OpenCV's has y down. Poses in ``frames.csv``
are the camera's position in the pipe's frame and the quaternion (w, x, y, z) that turns camera axes into
the pipe's.
"""

import collections
import math

import cv2
import numpy as np

MIN_INLIERS = 20
MAX_ROTATION_ERROR_DEG = 2.0
# Below this much true motion (metres) a translation direction means nothing.
MIN_BASELINE_M = 1e-3
_FLIP_Y = np.diag([1.0, -1.0, 1.0])
# "Walked" pairs: each frame with the first later one the camera is at least this fraction of one walking
# frame (speed / fps) away from. A mission that never pauses gets its consecutive pairs (its camera always
# moves about one walking frame). Around a pause the robot slows down and starts again, and consecutive
# frames there have almost no parallax: an essential matrix cannot be found from them whatever the image.
# Pairing them further apart judges every mode on the parallax of walking.
WALKED_FRACTION = 0.9
# A frame still waiting for its partner after this many evaluated frames is given up (a robot that
# stands still while walking frames keep coming); the count of those is reported.
WALKED_MAX_WAIT = 150


def intrinsics(width, height, hfov_deg):
    """The pinhole the simulator renders with: square pixels, principal point at the image centre (pixel
    centres at integers, as OpenCV counts them)."""
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0.0, width / 2 - 0.5], [0.0, f, height / 2 - 0.5], [0.0, 0.0, 1.0]])


def rotation(quaternion):
    w, x, y, z = quaternion
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def relative_pose(pose_a, pose_b):
    """(R, t) in OpenCV's camera convention with X_b = R·X_a + t, from two (position, quaternion) poses."""
    (pa, qa), (pb, qb) = pose_a, pose_b
    ra, rb = rotation(qa), rotation(qb)
    r = rb.T @ ra
    t = rb.T @ (np.asarray(pa, float) - np.asarray(pb, float))
    return _FLIP_Y @ r @ _FLIP_Y, _FLIP_Y @ t


def angle_deg(r):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1) / 2))))


def estimate(points_a, points_b, k, seed=0):
    """(R, t, inliers) from matched pixel coordinates, or None when no essential matrix is found."""
    points_a = np.asarray(points_a, np.float64).reshape(-1, 2)
    points_b = np.asarray(points_b, np.float64).reshape(-1, 2)
    if len(points_a) < 5:
        return None
    cv2.setRNGSeed(seed)
    e, mask = cv2.findEssentialMat(points_a, points_b, k, method=cv2.RANSAC, prob=0.999, threshold=1.0)
    if e is None or e.shape[0] < 3 or mask is None:
        return None
    # Several solutions come stacked; the first is the one RANSAC's inliers support best.
    inliers, r, t, _ = cv2.recoverPose(e[:3], points_a, points_b, k, mask=mask.copy())
    return r, t.ravel(), int(inliers)


def evaluate_pair(points_a, points_b, k, truth, seed=0):
    """The errors of the VO estimate for one pair against ``truth`` = (R, t) from ``relative_pose``."""
    found = estimate(points_a, points_b, k, seed)
    r_true, t_true = truth
    out = {"matches": int(len(points_a)), "inliers": 0, "rotation_error_deg": None,
           "translation_error_deg": None, "failed": True}
    if found is None:
        return out
    r, t, inliers = found
    out["inliers"] = inliers
    out["rotation_error_deg"] = angle_deg(r @ r_true.T)
    baseline = float(np.linalg.norm(t_true))
    if baseline >= MIN_BASELINE_M and np.linalg.norm(t) > 0:
        cosine = float(np.dot(t, t_true) / (np.linalg.norm(t) * baseline))
        out["translation_error_deg"] = math.degrees(math.acos(max(-1.0, min(1.0, cosine))))
    out["failed"] = inliers < MIN_INLIERS or out["rotation_error_deg"] > MAX_ROTATION_ERROR_DEG
    return out


def summarise(pairs):
    """Failure rate and median errors over a list of ``evaluate_pair`` results."""
    if not pairs:
        return {"pairs": 0, "failure_rate": None, "median_rotation_error_deg": None,
                "median_translation_error_deg": None, "median_inliers": None}
    rotation_errors = [p["rotation_error_deg"] for p in pairs if p["rotation_error_deg"] is not None]
    translation_errors = [p["translation_error_deg"] for p in pairs if p["translation_error_deg"] is not None]
    return {
        "pairs": len(pairs),
        "failure_rate": sum(p["failed"] for p in pairs) / len(pairs),
        "median_rotation_error_deg": float(np.median(rotation_errors)) if rotation_errors else None,
        "median_translation_error_deg": float(np.median(translation_errors)) if translation_errors else None,
        "median_inliers": float(np.median([p["inliers"] for p in pairs])),
    }


class WalkedPairs:
    """Pairs each frame with the first later frame its camera has moved ``WALKED_FRACTION`` of a walking
    frame from. ``add`` takes every evaluated frame in order and returns the earlier frames it completes,
    as ``(item, pose, lag)`` with lag the number of frames between them (1: consecutive)."""

    def __init__(self, walking_frame_m):
        self.min_baseline_m = WALKED_FRACTION * walking_frame_m
        self.pending = collections.deque()
        self.index = 0
        self.given_up = 0

    def add(self, item, pose):
        position = np.asarray(pose[0], float)
        done, waiting = [], collections.deque()
        for entry in self.pending:
            start, entry_pose, entry_item = entry
            if np.linalg.norm(position - np.asarray(entry_pose[0], float)) >= self.min_baseline_m:
                done.append((entry_item, entry_pose, self.index - start))
            elif self.index - start < WALKED_MAX_WAIT:
                waiting.append(entry)
            else:
                self.given_up += 1
        waiting.append((self.index, pose, item))
        self.pending = waiting
        self.index += 1
        return done
