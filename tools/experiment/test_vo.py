"""The VO error computation against known motion, and VO failure on a pair with nothing to track."""

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import features  # noqa: E402
import vo  # noqa: E402

WIDTH, HEIGHT, HFOV_DEG = 320, 240, 63.7


def quaternion(axis, angle_deg):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    half = math.radians(angle_deg) / 2
    return (math.cos(half), *(math.sin(half) * axis))


def synthetic_pair(k_render, seed=3):
    """Points on a pipe-like cloud seen from two walking poses, projected with ``k_render``."""
    rng = np.random.default_rng(seed)
    # Pose a looks along the pipe (z), pose b 20 cm on (five frames at 1.2 m/s), turned 1.5° in roll and
    # 1° in yaw.
    base = quaternion([1, 0, 0], 8.0)  # the camera's 8° downward tilt: rotation about x
    pose_a = ((0.0, -0.15, 10.0), base)
    turn = vo.rotation(quaternion([0, 0, 1], 1.5)) @ vo.rotation(quaternion([0, 1, 0], 1.0))
    r_b = vo.rotation(base) @ turn
    w = math.sqrt(max(0.0, 1 + np.trace(r_b))) / 2
    q_b = (w, (r_b[2, 1] - r_b[1, 2]) / (4 * w), (r_b[0, 2] - r_b[2, 0]) / (4 * w),
           (r_b[1, 0] - r_b[0, 1]) / (4 * w))
    pose_b = ((0.01, -0.14, 10.2), q_b)
    # Points on the wall of a 1 m pipe, 0.5–6 m ahead.
    angle = rng.uniform(0, 2 * math.pi, 400)
    world = np.stack([0.5 * np.sin(angle), -0.5 * np.cos(angle), 10.5 + rng.uniform(0, 5.5, 400)], axis=1)
    flip = np.diag([1.0, -1.0, 1.0])
    pixels = []
    for position, q in (pose_a, pose_b):
        camera = (vo.rotation(q).T @ (world - np.asarray(position)).T).T @ flip
        projected = (k_render @ (camera / camera[:, 2:3]).T).T[:, :2]
        pixels.append(projected)
    keep = np.all([(p[:, 0] > 0) & (p[:, 0] < WIDTH) & (p[:, 1] > 0) & (p[:, 1] < HEIGHT)
                   for p in pixels], axis=0)
    noise = rng.normal(0, 0.3, (2, keep.sum(), 2))
    return pixels[0][keep] + noise[0], pixels[1][keep] + noise[1], vo.relative_pose(pose_a, pose_b)


def test_vo_recovers_a_known_relative_pose_and_a_wrong_intrinsic_matrix_breaks_it():
    k = vo.intrinsics(WIDTH, HEIGHT, HFOV_DEG)
    a, b, truth = synthetic_pair(k)
    assert len(a) > 100
    assert vo.angle_deg(truth[0]) > 1.5  # the pair really turns
    good = vo.evaluate_pair(a, b, k, truth)
    assert not good["failed"], good
    assert good["rotation_error_deg"] < 0.5, good
    assert good["translation_error_deg"] < 5.0, good
    wrong = k.copy()
    wrong[0, 0] = wrong[1, 1] = k[0, 0] * 0.6
    bad = vo.evaluate_pair(a, b, wrong, truth)
    assert bad["rotation_error_deg"] is None or bad["rotation_error_deg"] > 0.5, bad


def test_the_frozen_exit_disc_alone_gives_vo_failure():
    img = np.zeros((HEIGHT, WIDTH), np.uint8)
    yy, xx = np.mgrid[:HEIGHT, :WIDTH]
    img[(xx - WIDTH / 2) ** 2 + (yy - HEIGHT / 2 + 10) ** 2 < 36] = 255
    k = vo.intrinsics(WIDTH, HEIGHT, HFOV_DEG)
    truth = (np.eye(3), np.array([0.0, 0.0, -0.013]))  # 1.3 cm forward in a frame period
    for detector in ("orb", "klt", "akaze"):
        a, b = features.matched_points(img, img.copy(), detector)
        result = vo.evaluate_pair(a, b, k, truth)
        assert result["failed"], (detector, result)


def test_summaries_count_failures_and_take_medians():
    pairs = [{"inliers": 50, "rotation_error_deg": 0.1, "translation_error_deg": 3.0, "failed": False},
             {"inliers": 5, "rotation_error_deg": 4.0, "translation_error_deg": None, "failed": True}]
    s = vo.summarise(pairs)
    assert s["pairs"] == 2 and s["failure_rate"] == 0.5
    assert s["median_rotation_error_deg"] == 2.05 and s["median_translation_error_deg"] == 3.0
    assert vo.summarise([])["failure_rate"] is None


def walk(positions_z):
    """Poses along the pipe axis at the given z (m), looking along it."""
    return [((0.0, 0.0, z), (1.0, 0.0, 0.0, 0.0)) for z in positions_z]


def test_walked_pairs_of_a_steady_walk_are_the_consecutive_ones():
    step = 0.4 / 30
    pairs = vo.WalkedPairs(step)
    completed = [pairs.add(i, pose) for i, pose in enumerate(walk(step * np.arange(20)))]
    assert completed[0] == []
    for i, done in enumerate(completed[1:], start=1):
        assert [(item, lag) for item, _, lag in done] == [(i - 1, 1)]


def test_walked_pairs_reach_past_the_slow_frames_of_a_pause():
    step = 0.4 / 30
    # Walking, slowing to a stop (0.5, 0.25, 0, 0 steps), then walking again.
    z = np.cumsum([0, 1, 1, 0.5, 0.25, 0, 0, 1, 1, 1]) * step
    pairs = vo.WalkedPairs(step)
    partner = {}
    for i, pose in enumerate(walk(z)):
        for item, _, lag in pairs.add(i, pose):
            partner[item] = (i, lag)
    assert partner[0] == (1, 1) and partner[1] == (2, 1)
    # Frame 2 is 0.5 steps from 3, 0.75 from 4 and 5: its first partner at least 0.9 steps on is 7.
    assert partner[2] == (7, 5)
    assert partner[3] == (7, 4) and partner[4] == (7, 3) and partner[6] == (7, 1)
    assert 9 not in partner and pairs.given_up == 0


def test_walked_pairs_give_up_on_a_camera_that_stays_put():
    pairs = vo.WalkedPairs(0.01)
    for i, pose in enumerate(walk([0.0] * (vo.WALKED_MAX_WAIT + 3))):
        assert pairs.add(i, pose) == []
    assert pairs.given_up == 3
