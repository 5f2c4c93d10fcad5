"""Evaluate a `nighthawk experiment` directory: feature tracking per configuration, the metric study, a report.

    python tools/experiment/evaluate.py DIR [--detectors orb,klt,akaze]
                                            [--study-detectors orb,klt,akaze,r2d2,faster2d2]
                                            [--max-frames N] [--include-paused] [--r2d2-width 320]
                                            [--jobs N]

Reads DIR/run.json, DIR/<config>/frames.csv + scores.csv for every configuration of run.json, and, when they
exist, DIR/sweep/frames.csv and DIR/real/frames.csv (metric study). Writes DIR/results.json (every number),
DIR/report.md and the plots DIR/mission.png, DIR/tracks.png, DIR/metric_study.png (and
DIR/metric_study_real.png). Same input and options ⇒ the same results.json, byte for byte.
"""

import argparse
import collections
import csv
import dataclasses
import functools
import json
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import features  # noqa: E402
import tracking  # noqa: E402
import vo  # noqa: E402

RUN_KEYS = {
    "commit": str, "seed": int, "configs": list, "fps": (int, float), "led_watts": (int, float),
    "pipe_length_m": (int, float), "start_m": (int, float), "width": int, "height": int, "command": str,
    "sim": dict,
}
FRAME_COLUMNS = ("seq", "time_s", "position_m", "led_power", "exposure_us", "gain_db", "mean_intensity",
                 "ambient_lx", "paused", "auto_exposure", "file")
# The simulator's ground truth, for visual odometry (older recordings lack it: no VO then).
POSE_COLUMNS = ("x_m", "y_m", "qw", "qx", "qy", "qz")
# Frame pairs VO is measured on: consecutive evaluated frames, five apart, and "walked" pairs (each frame
# with the first one a walking frame's travel on, vo.WalkedPairs), by their key in results.json.
VO_STRIDES = (1, 5)
VO_PAIRINGS = tuple(f"stride_{stride}" for stride in VO_STRIDES) + ("walked",)
PAIRING_LABELS = {"stride_1": "stride 1", "stride_5": "stride 5", "walked": "walked pairs"}
# The camera's field of view when run.json does not give it (capture/sim's default).
DEFAULT_HFOV_DEG = 63.7
SCORE_COLUMNS = ("frame_seq", "value", "mean_repeatability", "mean_reliability", "state", "episode")
STUDY_COLUMNS = ("position_m", "led_power", "exposure_us", "pair", "file")
STATES = ("NORMAL", "OPTIMIZING", "ABORTED")
# Study name -> (folder, title, what position_m means there).
STUDIES = {"sim": ("sweep", "simulator sweep", "positions"), "real": ("real", "real images", "scenes")}

# The paper's culvert results; its l̄ is one number per configuration, from its own tracker. Its
# 14.98 ms is AE & P=0's ("despite a standard exposure time (Δt = 14.98 ms)", of auto-exposure
# without the LED, in its results section); it gives no Δt for AE & P=1.
PAPER = {
    "ae-p0": {"label": "AE & P=0", "mean_track_length": 2.33, "mean_exposure_ms": 14.98, "mean_led_power": 0.0},
    "ae-p1": {"label": "AE & P=1", "mean_track_length": 4.70, "mean_led_power": 1.0},
    "nighthawk": {"label": "NightHawk", "mean_track_length": 6.94, "mean_exposure_ms": 7.77,
                  "mean_led_power": 0.54},
}
DETECTOR_LABELS = {"orb": "ORB", "klt": "Shi–Tomasi/KLT", "akaze": "AKAZE", "r2d2": "R2D2 descriptors",
                   "faster2d2": "Fast-R2D2 descriptors"}
DEFINITIONS = {
    "link": "verified correspondences between consecutive evaluated frames t and t+1 (ORB/AKAZE: Lowe 0.8 + "
            "one-to-one + RANSAC fundamental inliers; KLT: tracked points passing the 1 px forward-backward "
            "check + RANSAC; R2D2: mutual nearest neighbours + RANSAC)",
    "track_length": "number of frames a feature stays linked frame to frame (a feature matched once has "
                    "length 2; unlinked detections are not tracks; tracks alive at the last frame count with "
                    "their length so far)",
    "mean_track_length": "mean length over all tracks; per segment over the tracks that start in it",
    "matches_per_frame": "mean link size; a link belongs to the segment of frame t (ORB/AKAZE/R2D2: exactly "
                         "features.matches(frame t, frame t+1), the count the metric study uses; KLT: the "
                         "surviving points of the tracked set, carried tracks plus fresh corners up to 1000)",
    "segments": "outside: position < 0; entrance: 0 <= position < 5 m; inside: 5 m <= position < L - 5 m; "
                "exit: position >= L - 5 m (entrance wins where both fit); L = pipe_length_m",
    "evaluated_frames": "frames of frames.csv with a saved image, in seq order, without the paused ones "
                        "unless --include-paused (a pause does not move the camera, so its frames would "
                        "lengthen tracks for free); the frames before and after a pause are linked directly",
    "mean_exposure_ms, mean_led_power, mean_intensity": "means over all frames of frames.csv",
    "led_energy_wh": "sum over all frames of led_power * led_watts / fps / 3600",
    "grey_p10_<segment>, grey_p90_<segment>, mean_score_<segment>": "10th and 90th percentiles of the "
                                                                    "frames' mean grey in a segment, and the "
                                                                    "mean of their scores (scores.csv value)",
    "brightness_jumps": "fraction of consecutive frames of frames.csv whose mean grey differs by more than 5 % "
                        "(of the first, at least 1 grey level): what breaks a tracker's brightness constancy",
    "episodes": "distinct episode ids among the OPTIMIZING rows of scores.csv",
    "episodes triggered": "episodes after the first (the start-up one), by the segment of the position "
                          "where their first OPTIMIZING frame was taken",
    "paused_s": "frames with paused = true, divided by fps",
    "surface tracks": "tracks every observation of which lies on a pixel the simulator's mask marks as a "
                      "surface (pipe wall or floor, headwall, ground outside), not the sky or the exit disc",
    "vo": "for each pair of evaluated frames (consecutive, stride 1, and 5 apart), the relative pose from the "
          "detector's matches (essential matrix by RANSAC with the known intrinsics, 1 px, then recoverPose) "
          "against the true one from frames.csv: rotation error = angle of R_est R_true^T, translation "
          "error = angle between the unit translations; a pair fails with fewer than 20 inliers or a rotation "
          "error above 2 degrees; a pair belongs to the segment of its first frame. Walked pairs: each frame with "
          "the first later one the camera is at least 0.9 walking frames (speed / fps) away from, so that the "
          "slow frames around a pause, whose consecutive pairs have no parallax, are paired further apart; a "
          "mission that never pauses gets exactly its stride-1 pairs",
    "noise_sigma, median_snr": "Immerkaer's noise estimate of each evaluated frame, and the median of "
                               "frame mean / noise sigma over the evaluated frames",
    "spearman": "per position, Spearman rho between a metric (on the pair-0 frame) and the matches between "
                "the pair-0 and pair-1 frames over the (P, exposure) grid; undefined (null) where either "
                "is constant or fewer than 3 settings; summarised by median, min, max, IQR across positions",
}


class ExperimentError(Exception):
    """A missing or malformed input; the message names the file and what was expected."""


def progress(message):
    print(f"[evaluate] {message}", file=sys.stderr, flush=True)


# --- reading the directory --------------------------------------------------------------------------------

def load_run(directory):
    path = os.path.join(directory, "run.json")
    if not os.path.isdir(directory):
        raise ExperimentError(f"{directory}: not a directory (expected the output folder of `nighthawk "
                              f"experiment`)")
    if not os.path.exists(path):
        raise ExperimentError(f"{path}: missing; expected the run description written by `nighthawk "
                              f"experiment`")
    try:
        with open(path) as f:
            run = json.load(f)
    except json.JSONDecodeError as e:
        raise ExperimentError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(run, dict):
        raise ExperimentError(f"{path}: expected a JSON object")
    for key, kind in RUN_KEYS.items():
        if key not in run:
            raise ExperimentError(f"{path}: key {key!r} missing (expected keys: {', '.join(RUN_KEYS)})")
        if not isinstance(run[key], kind) or isinstance(run[key], bool):
            raise ExperimentError(f"{path}: {key!r} should be {getattr(kind, '__name__', 'a number')}, "
                                  f"got {run[key]!r}")
    if not run["configs"] or not all(isinstance(c, str) and c for c in run["configs"]):
        raise ExperimentError(f"{path}: 'configs' should be a non-empty list of folder names")
    if run["fps"] <= 0:
        raise ExperimentError(f"{path}: 'fps' should be positive, got {run['fps']}")
    return run


def read_csv(path, required, what):
    """Header and rows (with their line numbers) of a CSV that must have the ``required`` columns."""
    if not os.path.exists(path):
        raise ExperimentError(f"{path}: missing; expected {what} with header {','.join(required)}")
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise ExperimentError(f"{path}: empty; expected header {','.join(required)}")
        header = [h.strip() for h in header]
        missing = [c for c in required if c not in header]
        if missing:
            raise ExperimentError(f"{path}: header lacks {', '.join(missing)}; expected {','.join(required)}")
        rows = []
        for line, values in enumerate(reader, start=2):
            if not values:
                continue
            if len(values) != len(header):
                raise ExperimentError(f"{path} line {line}: {len(values)} fields, the header has {len(header)}")
            rows.append((line, dict(zip(header, (v.strip() for v in values)))))
    return header, rows


class Cell:
    """Typed access to one CSV row, with errors that point at the file, line and column."""

    def __init__(self, path, line, row):
        self.path, self.line, self.row = path, line, row

    def fail(self, column, expected):
        raise ExperimentError(f"{self.path} line {self.line}: {column} = {self.row[column]!r}, "
                              f"expected {expected}")

    def float(self, column):
        try:
            return float(self.row[column])
        except ValueError:
            self.fail(column, "a number")

    def int(self, column):
        try:
            return int(self.row[column])
        except ValueError:
            self.fail(column, "an integer")

    def bool(self, column):
        value = self.row[column]
        if value not in ("true", "false"):
            self.fail(column, "true or false")
        return value == "true"

    def choice(self, column, allowed):
        if self.row[column] not in allowed:
            self.fail(column, " / ".join(allowed))
        return self.row[column]


@dataclasses.dataclass
class Mission:
    frames: list
    scores: dict  # seq -> score row


def walking_frame(run):
    """How far the walking camera moves per frame (m): the commanded speed over the frame rate; None for a
    run.json that does not give the speed (no walked pairs then)."""
    try:
        speed_m_s = float(run["sim"]["speed_m_s"])
    except (KeyError, TypeError, ValueError):
        return None
    return speed_m_s / run["fps"] if speed_m_s > 0 else None


def load_mission(directory, config, max_frames):
    folder = os.path.join(directory, config)
    if not os.path.isdir(folder):
        raise ExperimentError(f"{folder}: missing; run.json lists configuration {config!r}")
    path = os.path.join(folder, "frames.csv")
    _, rows = read_csv(path, FRAME_COLUMNS, "per-frame metadata of the mission")
    frames, seen = [], set()
    for line, row in rows[:max_frames]:
        cell = Cell(path, line, row)
        frame = {
            "seq": cell.int("seq"), "position_m": cell.float("position_m"), "led_power": cell.float("led_power"),
            "exposure_us": cell.float("exposure_us"), "gain_db": cell.float("gain_db"),
            "mean_intensity": cell.float("mean_intensity"), "paused": cell.bool("paused"),
            "auto_exposure": cell.bool("auto_exposure"), "file": row["file"], "mask": row.get("mask", ""),
            "pose": None,
        }
        if all(c in row for c in POSE_COLUMNS):
            frame["pose"] = ((cell.float("x_m"), cell.float("y_m"), frame["position_m"]),
                             tuple(cell.float(c) for c in ("qw", "qx", "qy", "qz")))
        if frame["seq"] in seen:
            raise ExperimentError(f"{path} line {line}: seq {frame['seq']} appears twice")
        seen.add(frame["seq"])
        frames.append(frame)
    if not frames:
        raise ExperimentError(f"{path}: no frames")
    frames.sort(key=lambda f: f["seq"])

    path = os.path.join(folder, "scores.csv")
    _, rows = read_csv(path, SCORE_COLUMNS, "the score of each frame")
    last = frames[-1]["seq"]
    scores = {}
    for line, row in rows:
        cell = Cell(path, line, row)
        seq = cell.int("frame_seq")
        if seq > last and max_frames is not None:
            continue
        if seq not in seen:
            raise ExperimentError(f"{path} line {line}: frame_seq {seq} is not a seq of frames.csv")
        state = cell.choice("state", STATES)
        if state == "OPTIMIZING" and not row["episode"]:
            cell.fail("episode", "an episode id on an OPTIMIZING row")
        scores[seq] = {"value": cell.float("value"), "state": state, "episode": row["episode"]}
    return Mission(frames, scores)


def load_study(directory, name):
    """Samples of a metric study: each pair-0 row with the pair-1 row right after it.

    The setting (P, Δt) and the metrics come from the pair-0 row; the pair-1 row only has to be at the same
    position (its recorded P may differ in the last digit while the LED settles).
    """
    folder = os.path.join(directory, name)
    path = os.path.join(folder, "frames.csv")
    header, rows = read_csv(path, STUDY_COLUMNS, "the metric study's frames")
    metrics = header[header.index("file") + 1:]
    if not metrics:
        raise ExperimentError(f"{path}: no metric columns after 'file'")
    if not rows:
        raise ExperimentError(f"{path}: no frames")
    samples = []
    for i in range(0, len(rows), 2):
        line, row = rows[i]
        first = Cell(path, line, row)
        if first.int("pair") != 0:
            first.fail("pair", "0 (rows come in pairs: pair 0, then pair 1 of the same setting)")
        if i + 1 == len(rows):
            raise ExperimentError(f"{path} line {line}: a pair-0 frame without the pair-1 frame after it")
        next_line, next_row = rows[i + 1]
        second = Cell(path, next_line, next_row)
        if second.int("pair") != 1:
            second.fail("pair", "1 (the second frame of the pair started on the line before)")
        if second.float("position_m") != first.float("position_m"):
            second.fail("position_m", f"{row['position_m']}, the position of its pair-0 frame")
        samples.append({"position_m": first.float("position_m"), "led_power": first.float("led_power"),
                        "exposure_us": first.float("exposure_us"),
                        "files": (os.path.join(folder, row["file"]), os.path.join(folder, next_row["file"])),
                        "metrics": {m: _metric(first, m) for m in metrics}})
    return metrics, samples


def _metric(cell, column):
    """A metric value; empty or non-finite ones are missing (the row leaves that metric's correlation)."""
    if cell.row[column] == "":
        return None
    value = cell.float(column)
    return value if math.isfinite(value) else None


def _load_image(path, shape=None):
    try:
        return features.load_gray(path, shape)
    except (FileNotFoundError, ValueError) as e:
        raise ExperimentError(str(e)) from e


# --- numbers ------------------------------------------------------------------------------------------------

def noise_sigma(img):
    """Immerkaer's (1996) estimate of additive noise: a Laplacian-difference kernel blind to linear ramps."""
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float64)
    response = cv2.filter2D(img.astype(np.float64), -1, kernel)[1:-1, 1:-1]
    return math.sqrt(math.pi / 2) * float(np.abs(response).mean()) / 6


def is_auto_exposure(frames):
    return sum(f["auto_exposure"] for f in frames) * 2 > len(frames)


def evaluate_mission(directory, config, mission, run, options):
    frames, fps = mission.frames, run["fps"]
    summary = {
        "frames": len(frames),
        "duration_s": len(frames) / fps,
        "auto_exposure": is_auto_exposure(frames),
        "mean_exposure_ms": float(np.mean([f["exposure_us"] for f in frames])) / 1000,
        "mean_led_power": float(np.mean([f["led_power"] for f in frames])),
        "led_energy_wh": sum(f["led_power"] for f in frames) * run["led_watts"] / fps / 3600,
        "mean_intensity": float(np.mean([f["mean_intensity"] for f in frames])),
        "mean_gain_db": float(np.mean([f["gain_db"] for f in frames])),
        "episodes": len({s["episode"] for s in mission.scores.values() if s["state"] == "OPTIMIZING"}),
        "paused_s": sum(f["paused"] for f in frames) / fps,
        "scored_frames": len(mission.scores),
        "mean_value": tracking.mean_or_none([s["value"] for s in mission.scores.values()
                                             if math.isfinite(s["value"])]),
    }
    sequence = [f for f in frames if f["file"] and (options.include_paused or not f["paused"])]
    summary["evaluated_frames"] = len(sequence)
    trackers = {d: tracking.tracker(d, options.settings) for d in options.detectors}
    k = vo.intrinsics(run["width"], run["height"], run.get("hfov_deg", DEFAULT_HFOV_DEG))
    # Per detector, the last frames (image, detections, pose, segment) for the VO pairs.
    history = {d: collections.deque(maxlen=max(VO_STRIDES) + 1) for d in options.detectors}
    vo_pairs = {d: {pairing: [] for pairing in VO_PAIRINGS} for d in options.detectors}
    walking_frame_m = walking_frame(run)
    walked = {d: vo.WalkedPairs(walking_frame_m) for d in options.detectors} if walking_frame_m else {}
    sigmas, snrs = [], []
    shape = (run["height"], run["width"])
    started = time.monotonic()
    for i, frame in enumerate(sequence):
        img = _load_image(os.path.join(directory, config, frame["file"]), shape)
        mask = (_load_image(os.path.join(directory, config, frame["mask"]), shape) if frame["mask"]
                else None)
        sigma = noise_sigma(img)
        sigmas.append(sigma)
        if sigma > 0:
            snrs.append(float(img.mean()) / sigma)
        where = tracking.segment(frame["position_m"], run["pipe_length_m"])
        for d, t in trackers.items():
            found = t.step(img, mask)
            if frame["pose"] is None:
                continue
            history[d].append((img, found, frame["pose"], where))
            for stride in VO_STRIDES:
                if len(history[d]) > stride:
                    (img_a, found_a, pose_a, where_a), (_, found_b, pose_b, _) = history[d][-1 - stride], \
                        history[d][-1]
                    a, b = features.matched_points(img_a, img, d, options.settings, found_a, found_b)
                    pair = vo.evaluate_pair(a, b, k, vo.relative_pose(pose_a, pose_b), seed=i)
                    pair["segment"] = where_a
                    vo_pairs[d][f"stride_{stride}"].append(pair)
            if d in walked:
                for (img_a, found_a, where_a), pose_a, lag in walked[d].add((img, found, where), frame["pose"]):
                    if lag == 1:
                        # The stride-1 pair just computed: same frames, same RANSAC seed.
                        vo_pairs[d]["walked"].append(vo_pairs[d]["stride_1"][-1])
                        continue
                    a, b = features.matched_points(img_a, img, d, options.settings, found_a, found)
                    pair = vo.evaluate_pair(a, b, k, vo.relative_pose(pose_a, frame["pose"]), seed=i)
                    pair["segment"] = where_a
                    vo_pairs[d]["walked"].append(pair)
        if (i + 1) % 200 == 0 or i + 1 == len(sequence):
            elapsed = time.monotonic() - started
            eta = elapsed / (i + 1) * (len(sequence) - i - 1)
            progress(f"{config}: {i + 1}/{len(sequence)} frames tracked "
                     f"({100 * (i + 1) / len(sequence):.0f} %, ETA {eta / 60:.1f} min)")
    summary["noise_sigma"] = tracking.mean_or_none(sigmas)
    summary["median_snr"] = float(np.median(snrs)) if snrs else None
    positions = [f["position_m"] for f in sequence]
    summary["detectors"] = {
        d: tracking.summarise(t.chains.tracks(), t.counts, positions, run["pipe_length_m"])
        for d, t in trackers.items()
    }
    for d in options.detectors:
        summary["detectors"][d]["vo"] = {
            pairing: {
                "all": vo.summarise(pairs),
                "segments": {name: vo.summarise([p for p in pairs if p["segment"] == name])
                             for name in tracking.SEGMENTS},
            }
            for pairing, pairs in vo_pairs[d].items() if pairs
        } if any(vo_pairs[d].values()) else None
        found = summary["detectors"][d]["vo"]
        # Walked pairs exist only where walked[d] made them.
        if found and "walked" in found:
            found["walked"]["given_up"] = walked[d].given_up
    return summary


def ranks(values):
    """Ranks from 1, ties sharing their mean rank (as Spearman's ρ needs)."""
    unique, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    return (first + (counts + 1) / 2)[inverse]


def spearman(x, y):
    """Spearman ρ over the pairs where x is known; None where it is undefined (constant or < 3 pairs)."""
    pairs = [(a, b) for a, b in zip(x, y) if a is not None]
    if len(pairs) < 3:
        return None
    a, b = np.array(pairs, np.float64).T
    if np.all(a == a[0]) or np.all(b == b[0]):
        return None
    return float(np.corrcoef(ranks(a), ranks(b))[0, 1])


def spread(values):
    known = [v for v in values if v is not None]
    if not known:
        return {"median": None, "min": None, "max": None, "q25": None, "q75": None, "positions": 0}
    q25, median, q75 = (float(q) for q in np.percentile(known, [25, 50, 75]))
    return {"median": median, "min": float(min(known)), "max": float(max(known)), "q25": q25, "q75": q75,
            "positions": len(known)}


def in_parallel(function, jobs, *iterables):
    """``map(function, *iterables)`` in order, in ``jobs`` worker processes when jobs > 1.

    Every call is self-contained (RANSAC is reseeded per call, ONNX runs single-threaded), so the number of
    jobs changes no result.
    """
    if jobs <= 1:
        yield from map(function, *iterables)
        return
    # spawn, not fork: a forked child can inherit OpenCV's or onnxruntime's thread pools mid-use.
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield from pool.map(function, *iterables)


def sample_matches(sample, detectors, settings):
    a, b = (_load_image(p) for p in sample["files"])
    return {d: features.matches(a, b, d, settings) for d in detectors}


def evaluate_study(directory, name, options):
    metrics, samples = load_study(directory, STUDIES[name][0])
    task = functools.partial(sample_matches, detectors=options.study_detectors, settings=options.settings)
    for i, (sample, found) in enumerate(zip(samples, in_parallel(task, options.jobs, samples))):
        sample["matches"] = found
        if (i + 1) % 10 == 0 or i + 1 == len(samples):
            progress(f"{name} metric study: {i + 1}/{len(samples)} settings matched")
    positions = sorted({s["position_m"] for s in samples})
    rho = {}
    for metric in metrics:
        rho[metric] = {}
        for d in options.study_detectors:
            per_position = []
            for p in positions:
                at = [s for s in samples if s["position_m"] == p]
                per_position.append(spearman([s["metrics"][metric] for s in at], [s["matches"][d] for s in at]))
            rho[metric][d] = {"per_position": per_position, **spread(per_position)}
    return {
        "positions": positions,
        "metrics": metrics,
        "detectors": list(options.study_detectors),
        "rho": rho,
        "samples": [{k: s[k] for k in ("position_m", "led_power", "exposure_us", "metrics", "matches")}
                    for s in samples],
    }


# --- findings: sentences computed from the numbers ----------------------------------------------------------

# NightHawk's own variants, which the paper did not run.
LABELS = {"nighthawk-walking": "NightHawk, walking mode", "nighthawk-motion": "NightHawk, motion-aware",
          "nighthawk-noise-aware": "NightHawk, motion- and noise-aware",
          "nighthawk-power": "NightHawk, motion-aware, LED power penalised",
          "nighthawk-single-shot": "NightHawk, single-shot (never pausing)"}


def label(config):
    if config in PAPER:
        return f"{PAPER[config]['label']} ({config})"
    return f"{LABELS[config]} ({config})" if config in LABELS else config


def percent(a, b):
    if b == 0:
        return "n/a (baseline 0)"
    return f"{(a / b - 1) * 100:+.1f} %"


def ranking_findings(configs, results, detectors, key, what):
    lines = []
    for d in detectors:
        ranked = sorted(((-results[c]["detectors"][d][key], i, c) for i, c in enumerate(configs)
                         if results[c]["detectors"][d][key] is not None))
        if len(ranked) < 2:
            continue
        best_value, best = -ranked[0][0], ranked[0][2]
        others = "; ".join(f"{percent(best_value, -v)} over {label(c)} ({-v:.2f})" for v, _, c in ranked[1:])
        lines.append(f"{DETECTOR_LABELS[d]}, {what}: {label(best)} leads with {best_value:.2f}; {others}.")
    return lines


def against_auto_exposure(configs, results):
    """(optimised, auto-exposure) configuration pairs, in run.json's order."""
    baselines = [b for b in configs if results[b]["auto_exposure"]]
    return [(c, b) for c in configs if not results[c]["auto_exposure"] for b in baselines]


def comparison_findings(configs, results, detectors):
    """Each optimised configuration against each auto-exposure one, beside the paper's gain where known."""
    lines = []
    for c, b in against_auto_exposure(configs, results):
        parts = []
        for d in detectors:
            x, y = (results[k]["detectors"][d]["mean_track_length"] for k in (c, b))
            if x is not None and y is not None:
                parts.append(f"{DETECTOR_LABELS[d]} {percent(x, y)}")
        if not parts:
            continue
        paper = ""
        if c in PAPER and b in PAPER:
            paper = (f" (the paper: {percent(PAPER[c]['mean_track_length'], PAPER[b]['mean_track_length'])}"
                     f", l̄ {PAPER[c]['mean_track_length']} vs {PAPER[b]['mean_track_length']})")
        lines.append(f"l̄ of {label(c)} relative to {label(b)}: {', '.join(parts)}{paper}.")
    return lines


def brightness_findings(configs, results, detectors):
    """Did each optimised configuration choose darker, noisier frames than an auto-exposure one did?"""
    lines = []
    for c, b in against_auto_exposure(configs, results):
        r, base = results[c], results[b]
        ratio = r["mean_intensity"] / base["mean_intensity"] if base["mean_intensity"] > 0 else math.inf
        verdict = "darker than" if ratio < 0.75 else "brighter than" if ratio > 1.33 else "about as bright as"
        text = (f"{label(c)} against {label(b)}: mean grey {r['mean_intensity']:.1f} vs "
                f"{base['mean_intensity']:.1f}, {verdict} the auto-exposed frames "
                f"({percent(r['mean_intensity'], base['mean_intensity'])}); mean exposure "
                f"{r['mean_exposure_ms']:.2f} vs {base['mean_exposure_ms']:.2f} ms; mean LED power "
                f"{r['mean_led_power'] * 100:.0f} vs {base['mean_led_power'] * 100:.0f} %")
        snr = (r["median_snr"], base["median_snr"])
        noisier = None not in snr and snr[0] < snr[1]
        if None not in snr:
            text += f"; median SNR {snr[0]:.1f} vs {snr[1]:.1f}"
        lines.append(text + ".")
        lost = [d for d in detectors if None not in (r["detectors"][d]["mean_track_length"],
                                                     base["detectors"][d]["mean_track_length"])
                and base["detectors"][d]["mean_track_length"] > r["detectors"][d]["mean_track_length"]]
        if ratio < 0.75 and noisier and len(lost) * 2 > len(detectors):
            lines.append(f"{label(c)} chose darker, noisier frames than {label(b)} and tracked worse with "
                         f"{', '.join(DETECTOR_LABELS[d] for d in lost)}: the objective it maximised rewarded "
                         f"settings that hurt tracking (issue 9 measured this of plain M_feat).")
    return lines


def study_findings(name, study):
    lines = []
    metrics, detectors = study["metrics"], study["detectors"]
    for d in detectors:
        known = [(study["rho"][m][d]["median"], m) for m in metrics if study["rho"][m][d]["median"] is not None]
        if not known:
            continue
        best_rho, best = max(known, key=lambda t: (t[0], -metrics.index(t[1])))
        s = study["rho"][best][d]
        inverted = [m for rho, m in known if rho < 0]
        text = (f"{STUDIES[name][1]}, {DETECTOR_LABELS[d]}: best metric {best} (median ρ {best_rho:+.2f}, "
                f"{s['min']:+.2f} … {s['max']:+.2f} over {s['positions']} {STUDIES[name][2]})")
        if inverted:
            text += f"; inverted (median ρ < 0): {', '.join(inverted)}"
        lines.append(text + ".")
    overall = []
    for m in metrics:
        medians = [study["rho"][m][d]["median"] for d in detectors]
        if all(v is not None for v in medians):
            overall.append((float(np.mean(medians)), m))
    if overall:
        rho, m = max(overall, key=lambda t: (t[0], -metrics.index(t[1])))
        lines.append(f"{STUDIES[name][1]}: across all detectors the best metric is {m} (mean of the medians "
                     f"{rho:+.2f}).")
    return lines


# --- plots ----------------------------------------------------------------------------------------------------

def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def optimizing_spans(mission):
    """(first, last) position of each run of consecutive OPTIMIZING frames."""
    spans, start, previous = [], None, None
    for f in mission.frames:
        optimizing = mission.scores.get(f["seq"], {}).get("state") == "OPTIMIZING"
        if optimizing and start is None:
            start = f["position_m"]
        if not optimizing and start is not None:
            spans.append((start, previous))
            start = None
        previous = f["position_m"]
    if start is not None:
        spans.append((start, previous))
    return spans


def plot_mission(path, configs, missions, run):
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    colours = plt.get_cmap("tab10")
    xs = [f["position_m"] for c in configs for f in missions[c].frames]
    min_width = 0.004 * (max(xs) - min(xs) or 1.0)
    for i, c in enumerate(configs):
        m, colour = missions[c], colours(i)
        scored = [f for f in m.frames if f["seq"] in m.scores]
        axes[0].plot([f["position_m"] for f in scored], [m.scores[f["seq"]]["value"] for f in scored],
                     color=colour, lw=1, label=label(c))
        axes[1].plot([f["position_m"] for f in m.frames], [f["led_power"] for f in m.frames], color=colour, lw=1)
        axes[2].plot([f["position_m"] for f in m.frames], [f["exposure_us"] / 1000 for f in m.frames],
                     color=colour, lw=1)
        # A paused episode does not move the robot: widen its span so it stays visible on a position axis.
        for a, b in optimizing_spans(m):
            centre, half = (a + b) / 2, max(b - a, min_width) / 2
            for ax in axes:
                ax.axvspan(centre - half, centre + half, color=colour, alpha=0.18, lw=0)
    exposures = [f["exposure_us"] for c in configs for f in missions[c].frames if f["exposure_us"] > 0]
    if exposures and max(exposures) > 20 * min(exposures):
        axes[2].set_yscale("log")
    for ax, ylabel in zip(axes, ("M (score value)", "LED power P", "exposure Δt (ms)")):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        for x in (0.0, run["pipe_length_m"]):
            ax.axvline(x, color="0.4", ls="--", lw=0.8)
    axes[1].set_ylim(-0.05, 1.05)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title("Mission: shaded = optimising episodes; dashed = pipe entrance and far end")
    axes[2].set_xlabel("position along the pipe (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_bars(path, groups, series, values, errors, ylabel, title, references=None):
    """Grouped bars: one group per ``groups`` entry, one bar per ``series`` entry; ``values[s][g]``."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(min(16, max(7, 0.6 * len(groups) * len(series))), 4.5))
    colours = plt.get_cmap("tab10")
    width = 0.8 / len(series)
    x = np.arange(len(groups))
    for i, s in enumerate(series):
        heights = [np.nan if v is None else v for v in values[s]]
        kwargs = {}
        if errors is not None:
            kwargs = dict(yerr=np.array([[np.nan if e is None else e for e in pair] for pair in errors[s]]).T,
                          capsize=2, ecolor="0.3")
        ax.bar(x - 0.4 + width * (i + 0.5), heights, width, color=colours(i % 10), label=s, **kwargs)
        if references and references.get(s) is not None:
            ax.axhline(references[s], color=colours(i % 10), ls="--", lw=1)
    ax.set_xticks(x, groups)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.axhline(0, color="0.2", lw=0.6)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=min(5, len(series)), loc="upper center", bbox_to_anchor=(0.5, -0.1))
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_tracks(path, configs, results, detectors):
    values = {label(c): [results[c]["detectors"][d]["mean_track_length"] for d in detectors] for c in configs}
    references = {label(c): PAPER[c]["mean_track_length"] for c in configs if c in PAPER}
    plot_bars(path, [DETECTOR_LABELS[d] for d in detectors], list(values), values, None,
              "mean track length l̄ (frames)", "l̄ per configuration and detector (dashed: the paper's l̄)",
              references)


def plot_study(path, name, study):
    detectors, metrics, rho = study["detectors"], study["metrics"], study["rho"]
    values = {m: [rho[m][d]["median"] for d in detectors] for m in metrics}
    errors = {m: [(None, None) if rho[m][d]["median"] is None
                  else (rho[m][d]["median"] - rho[m][d]["min"], rho[m][d]["max"] - rho[m][d]["median"])
                  for d in detectors] for m in metrics}
    plot_bars(path, [DETECTOR_LABELS[d] for d in detectors], metrics, values, errors,
              "Spearman ρ with matches", f"Metric study ({STUDIES[name][1]}): median over "
              f"{len(study['positions'])} {STUDIES[name][2]}, bars = min…max", None)


# --- report -----------------------------------------------------------------------------------------------------

def fmt(value, digits=2):
    return "–" if value is None else f"{value:.{digits}f}"


def table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def summary_table(configs, results, detectors):
    def paper(c, key, scale=1.0, digits=2):
        value = PAPER.get(c, {}).get(key)
        return "–" if value is None else fmt(value * scale, digits)

    rows = [["l̄ (frames), the paper"] + [paper(c, "mean_track_length") for c in configs]]
    rows += [[f"l̄ (frames), {DETECTOR_LABELS[d]}"]
             + [fmt(results[c]["detectors"][d]["mean_track_length"]) for c in configs] for d in detectors]
    rows += [[f"surface l̄ (frames), {DETECTOR_LABELS[d]}"]
             + [fmt(results[c]["detectors"][d].get("mean_surface_track_length")) for c in configs]
             for d in detectors]
    rows += [[f"tracks, {DETECTOR_LABELS[d]}"] + [results[c]["detectors"][d]["tracks"] for c in configs]
             for d in detectors]

    def vo_cell(c, d, pairing, key, scale=1.0, digits=2):
        found = (results[c]["detectors"][d].get("vo") or {}).get(pairing)
        value = None if found is None else found["all"][key]
        return fmt(None if value is None else value * scale, digits)

    for pairing in VO_PAIRINGS:
        name = PAIRING_LABELS[pairing]
        rows += [[f"VO failure rate (%), {name}, {DETECTOR_LABELS[d]}"]
                 + [vo_cell(c, d, pairing, "failure_rate", 100, 1) for c in configs] for d in detectors]
        rows += [[f"VO median rotation error (°), {name}, {DETECTOR_LABELS[d]}"]
                 + [vo_cell(c, d, pairing, "median_rotation_error_deg", 1, 3) for c in configs]
                 for d in detectors]
    rows += [[f"matches per frame, {DETECTOR_LABELS[d]}"]
             + [fmt(results[c]["detectors"][d]["matches_per_frame"], 1) for c in configs] for d in detectors]
    rows += [
        ["mean Δt (ms), the paper"] + [paper(c, "mean_exposure_ms") for c in configs],
        ["mean Δt (ms)"] + [fmt(results[c]["mean_exposure_ms"]) for c in configs],
        ["mean LED power (%), the paper"] + [paper(c, "mean_led_power", 100, 0) for c in configs],
        ["mean LED power (%)"] + [fmt(results[c]["mean_led_power"] * 100, 1) for c in configs],
        ["LED energy (Wh)"] + [fmt(results[c]["led_energy_wh"], 4) for c in configs],
        ["episodes"] + [results[c]["episodes"] for c in configs],
    ] + [
        [f"episodes triggered {segment}" + (" (after the start-up one)" if segment == "outside" else "")]
        + [results[c][f"episodes_{segment}"] for c in configs] for segment in tracking.SEGMENTS
    ] + [
        ["time paused (s)"] + [fmt(results[c]["paused_s"], 1) for c in configs],
        ["time paused (% of mission)"] + [fmt(100 * results[c]["paused_fraction"], 1) for c in configs],
        ["brightness jumps > 5 % (% of frame pairs)"] + [fmt(100 * results[c]["brightness_jumps"], 1)
                                                         for c in configs],
        ["evaluations per episode"] + [fmt(results[c]["evaluations_per_episode"], 1)
                                       if results[c]["evaluations_per_episode"] is not None else "–"
                                       for c in configs],
        ["recorded by commit"] + [results[c]["recorded_by"] or "–" for c in configs],
        ["mean intensity (grey)"] + [fmt(results[c]["mean_intensity"], 1) for c in configs],
        ["median SNR (mean / noise σ)"] + [fmt(results[c]["median_snr"], 1) for c in configs],
        ["frames (evaluated)"] + [f"{results[c]['frames']} ({results[c]['evaluated_frames']})" for c in configs],
        ["mission time (s)"] + [fmt(results[c]["duration_s"], 1) for c in configs],
    ]
    return table(["quantity"] + [label(c) for c in configs], rows)


def segment_tables(configs, results, detectors):
    out = []
    for key, title, digits in (("mean_track_length", "Mean track length l̄ (frames) by segment", 2),
                               ("matches_per_frame", "Matches per frame by segment", 1)):
        rows = [[label(c), DETECTOR_LABELS[d]]
                + [fmt(results[c]["detectors"][d]["segments"][s][key], digits) for s in tracking.SEGMENTS]
                for c in configs for d in detectors]
        out.append(f"### {title}\n\n" + table(["configuration", "detector", *tracking.SEGMENTS], rows))
    frames = [[label(c)] + [results[c]["detectors"][detectors[0]]["segments"][s]["frames"]
                            for s in tracking.SEGMENTS] for c in configs]
    out.append("### Evaluated frames by segment\n\n" + table(["configuration", *tracking.SEGMENTS], frames))
    return "\n\n".join(out)


def study_section(name, study, image):
    head = ["metric"] + [DETECTOR_LABELS[d] for d in study["detectors"]]
    rows = []
    for m in study["metrics"]:
        row = [m]
        for d in study["detectors"]:
            s = study["rho"][m][d]
            row.append("–" if s["median"] is None else
                       f"{s['median']:+.2f} ({s['min']:+.2f} … {s['max']:+.2f}; IQR {s['q25']:+.2f} … "
                       f"{s['q75']:+.2f}; n={s['positions']})")
        rows.append(row)
    positions, unit = ", ".join(fmt(p, 1) for p in study["positions"]), STUDIES[name][2]
    return (f"## Metric study: {STUDIES[name][1]}\n\n"
            f"{len(study['samples'])} (P, Δt) settings at {len(study['positions'])} {unit} ({positions}). "
            f"Cells: median Spearman ρ across {unit} (min … max; IQR; {unit} where ρ is defined).\n\n"
            f"{table(head, rows)}\n\n![metric study]({image})")


def write_report(path, run, configs, results, options, studies, findings):
    d = options.detectors
    parts = [
        "# NightHawk experiment report",
        "## Run\n\n" + table(["item", "value"], [
            ["commit", f"`{run['commit']}`"], ["seed", run["seed"]], ["command", f"`{run['command']}`"],
            ["configurations", ", ".join(label(c) for c in configs)], ["fps", run["fps"]],
            ["LED", f"{run['led_watts']} W at P = 1"], ["pipe length", f"{run['pipe_length_m']} m"],
            ["start", f"{run['start_m']} m"], ["frame size", f"{run['width']}x{run['height']}"],
            *([key, f"`{json.dumps(value)}`"] for key, value in run.items() if key not in RUN_KEYS),
            ["evaluation", f"detectors {','.join(d)}; study detectors {','.join(options.study_detectors)}; "
                           f"max frames {options.max_frames or 'all'}; paused frames "
                           f"{'included' if options.include_paused else 'excluded'}; R2D2 input width ≤ "
                           f"{options.settings.r2d2_width} px"],
        ]) + "\n\nSimulator configuration:\n\n```json\n" + json.dumps(run["sim"], indent=2, sort_keys=True)
        + "\n```",
        "## Definitions\n\n" + "\n".join(f"- **{k}**: {v}" for k, v in DEFINITIONS.items()),
        "## Results per configuration, beside the paper\n\n" + summary_table(configs, results, d)
        + "\n\n![mission](mission.png)\n\n![tracks](tracks.png)",
        "## Per segment\n\n" + segment_tables(configs, results, d),
    ]
    parts += [study_section(name, study, f"metric_study{'' if name == 'sim' else '_' + name}.png")
              for name, study in studies.items()]
    parts.append("## Findings\n\nComputed from the numbers above.\n\n" + "\n".join(f"- {f}" for f in findings))
    with open(path, "w") as f:
        f.write("\n\n".join(parts) + "\n")


# --- command line -----------------------------------------------------------------------------------------------

def detector_list(text):
    names = [n.strip() for n in text.split(",") if n.strip()]
    for n in names:
        if n not in features.DETECTORS:
            raise argparse.ArgumentTypeError(f"unknown detector {n!r}; expected some of {','.join(features.DETECTORS)}")
    if not names:
        raise argparse.ArgumentTypeError("no detector given")
    return names


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dir", help="the experiment folder (run.json, one folder per configuration, sweep/, real/)")
    p.add_argument("--detectors", type=detector_list, default=["orb", "klt", "akaze"],
                   help="detectors for the missions' tracks (default orb,klt,akaze)")
    p.add_argument("--study-detectors", type=detector_list, default=list(features.DETECTORS),
                   help=f"detectors for the metric study (default {','.join(features.DETECTORS)})")
    p.add_argument("--max-frames", type=int, default=None,
                   help="only the first N rows of each configuration's frames.csv (a quick look)")
    p.add_argument("--include-paused", action="store_true",
                   help="track through paused frames too (default: skip them)")
    p.add_argument("--r2d2-width", type=int, default=features.DEFAULT.r2d2_width,
                   help="downsample wider frames to this width before R2D2 (default %(default)s)")
    p.add_argument("--reuse", action="store_true",
                   help="take a configuration's numbers from an earlier results.json of this folder when its "
                        "run.json, options and the mission's frames.csv are unchanged (an interrupted "
                        "evaluation resumes; the metric study is always recomputed)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes (configurations and study settings run in parallel; default 1)")
    args = p.parse_args(argv)
    if args.max_frames is not None and args.max_frames < 2:
        p.error("--max-frames must be at least 2")
    args.settings = dataclasses.replace(features.DEFAULT, r2d2_width=args.r2d2_width)
    return args


def mission_fingerprint(directory, config):
    """What an evaluation of a mission depends on besides the options: its frames.csv (size, mtime)."""
    path = os.path.join(directory, config, "frames.csv")
    stat = os.stat(path)
    return {"frames_csv_bytes": stat.st_size, "frames_csv_mtime_ns": stat.st_mtime_ns}


def episode_starts(mission, pipe_length_m):
    """Where each optimisation episode began: the segment of its first OPTIMIZING frame. The first
    episode is the start-up one; the rest are the trigger's."""
    first_seq = {}
    for seq, score in sorted(mission.scores.items()):
        if score["state"] == "OPTIMIZING":
            first_seq.setdefault(score["episode"], seq)
    position = {f["seq"]: f["position_m"] for f in mission.frames}
    starts = [position[seq] for _, seq in sorted(first_seq.items()) if seq in position]
    counts = {f"episodes_{segment}": 0 for segment in tracking.SEGMENTS}
    for position_m in starts[1:]:
        counts[f"episodes_{tracking.segment(position_m, pipe_length_m)}"] += 1
    return {"episode_start_m": starts, **counts}


def mission_facts(directory, config, result, mission, pipe_length_m):
    """Cheap facts read afresh even when the tracking numbers are reused: the optimiser's evaluations
    per episode (from the console's summary.json), where episodes began, the fraction of the mission
    paused, how often the brightness jumps between frames, the spread of mean grey and the mean score per
    segment, and the commit that recorded the mission (its recording.json)."""
    grey = [f["mean_intensity"] for f in mission.frames]
    jumps = [abs(b - a) > 0.05 * max(a, 1.0) for a, b in zip(grey, grey[1:])]
    # Where the score's landscape is flat, an optimiser's brightness is free to wander: its spread per
    # segment beside the score the frames got.
    spread = {}
    for seg in tracking.SEGMENTS:
        frames = [f for f in mission.frames if tracking.segment(f["position_m"], pipe_length_m) == seg]
        values = [f["mean_intensity"] for f in frames]
        scored = [mission.scores[f["seq"]]["value"] for f in frames if f["seq"] in mission.scores]
        spread[f"grey_p10_{seg}"] = float(np.percentile(values, 10)) if values else None
        spread[f"grey_p90_{seg}"] = float(np.percentile(values, 90)) if values else None
        spread[f"mean_score_{seg}"] = float(np.mean(scored)) if scored else None
    facts = {"paused_fraction": result["paused_s"] / result["duration_s"] if result["duration_s"] else 0.0,
             "brightness_jumps": float(np.mean(jumps)) if jumps else 0.0, **spread,
             "evaluations_per_episode": None, "episode_evaluations": [], "recorded_by": None,
             **episode_starts(mission, pipe_length_m)}
    try:
        with open(os.path.join(directory, config, "summary.json")) as f:
            episodes = json.load(f).get("episodes", [])
        facts["episode_evaluations"] = [int(e["evaluations"]) for e in episodes]
        if episodes:
            facts["evaluations_per_episode"] = float(np.mean(facts["episode_evaluations"]))
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        pass
    try:
        with open(os.path.join(directory, config, "recording.json")) as f:
            facts["recorded_by"] = json.load(f).get("source")
    except (OSError, json.JSONDecodeError, AttributeError):
        pass
    return facts


def reusable_results(directory, run, settings, inputs):
    """The configurations of an earlier results.json that were evaluated from the same inputs."""
    path = os.path.join(directory, "results.json")
    try:
        with open(path) as f:
            earlier = json.load(f)
    except (OSError, json.JSONDecodeError):
        return {}
    # A run that adds configurations (or is evaluated at a later commit) keeps the numbers of the
    # missions it did not re-record: each mission's inputs are fingerprinted below.
    def world(r):
        # hfov_deg as a number: runs before 6c558d3 wrote the f32's binary tail (63.70000076293945).
        return {k: round(v, 5) if k == "hfov_deg" else v for k, v in (r or {}).items()
                if k not in ("configs", "commit", "command")}
    if world(earlier.get("run")) != world(run) or earlier.get("options") != settings:
        return {}
    return {c: r for c, r in earlier.get("configs", {}).items()
            if c in inputs and earlier.get("inputs", {}).get(c) == inputs[c]}


def evaluate(directory, options):
    run = load_run(directory)
    configs = run["configs"]
    missions = {c: load_mission(directory, c, options.max_frames) for c in configs}
    # The pairings are in the settings so that numbers from before a pairing existed are not reused.
    settings = {"detectors": options.detectors, "study_detectors": options.study_detectors,
                "vo_pairings": list(VO_PAIRINGS),
                "max_frames": options.max_frames, "include_paused": options.include_paused,
                "settings": dataclasses.asdict(options.settings)}
    inputs = {c: mission_fingerprint(directory, c) for c in configs}
    results = reusable_results(directory, run, settings, inputs) if options.reuse else {}
    if results:
        progress(f"reusing the numbers of {', '.join(results)} from results.json")
    todo = [c for c in configs if c not in results]
    task = functools.partial(evaluate_mission, directory, run=run, options=options)
    results.update(zip(todo, in_parallel(task, options.jobs, todo, [missions[c] for c in todo])))
    results = {c: {**results[c], **mission_facts(directory, c, results[c], missions[c], run["pipe_length_m"])}
               for c in configs}
    studies = {name: evaluate_study(directory, name, options) for name, (folder, _, _) in STUDIES.items()
               if os.path.exists(os.path.join(directory, folder, "frames.csv"))}
    findings = (ranking_findings(configs, results, options.detectors, "mean_track_length", "l̄")
                + ranking_findings(configs, results, options.detectors, "matches_per_frame", "matches per frame")
                + comparison_findings(configs, results, options.detectors)
                + brightness_findings(configs, results, options.detectors))
    for name, study in studies.items():
        findings += study_findings(name, study)
    output = {
        "run": run,
        "options": settings,
        "inputs": inputs,
        "definitions": DEFINITIONS,
        "paper": PAPER,
        "configs": results,
        "metric_study": studies,
        "findings": findings,
    }
    with open(os.path.join(directory, "results.json"), "w") as f:
        json.dump(output, f, indent=2, ensure_ascii=False, allow_nan=False)
        f.write("\n")
    progress("plotting")
    plot_mission(os.path.join(directory, "mission.png"), configs, missions, run)
    plot_tracks(os.path.join(directory, "tracks.png"), configs, results, options.detectors)
    for name, study in studies.items():
        plot_study(os.path.join(directory, f"metric_study{'' if name == 'sim' else '_' + name}.png"), name, study)
    write_report(os.path.join(directory, "report.md"), run, configs, results, options, studies, findings)
    progress(f"wrote {os.path.join(directory, 'report.md')} and results.json")
    return output


def main(argv=None):
    options = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        evaluate(options.dir, options)
    except ExperimentError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
