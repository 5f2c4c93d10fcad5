"""Feature tracks along a frame sequence, and their statistics per segment of the culvert mission.

Definitions (the report quotes them):

* **Link**: the verified correspondences between consecutive frames t and t+1 of the sequence — for ORB,
  AKAZE and R2D2 the one-to-one matches of ``features.correspond`` between the two frames' own detections;
  for KLT the points of frame t (tracks carried over plus fresh Shi–Tomasi corners topping the set up to
  ``max_corners``) that survive pyramidal LK, the 1 px forward–backward check and RANSAC.
* **Track**: a maximal chain of features linked frame to frame. Its **length** is the number of frames it
  is observed in, so a feature matched once (t → t+1) has length 2; a detection never linked is not a
  track. A track still alive in the last frame ends there (it is cut off, and counted with its length so
  far).
* **Mean track length l̄**: the mean length over all tracks of the sequence (≥ 2 by construction), or of
  the tracks that *start* in a segment.
* **Matches per frame**: the mean link size; a link belongs to the segment of frame t. For ORB, AKAZE and
  R2D2 this is exactly ``features.matches(frame t, frame t+1)``, the count the metric study correlates; for
  KLT it counts the surviving points of the tracked set, which for a pair without history (the study's)
  is the same as ``features.matches``.
* **Segments** of a pipe of length L (position 0 = entrance): outside (position < 0), entrance
  (0 ≤ position < 5 m), inside (5 m ≤ position < L − 5 m), exit (position ≥ L − 5 m, past the far end
  included). A position that fits both entrance and exit (a pipe shorter than 10 m) is entrance.
"""

import cv2
import numpy as np

import features

SEGMENTS = ("outside", "entrance", "inside", "exit")
PORTAL_M = 5.0


def segment(position_m, pipe_length_m):
    if position_m < 0:
        return "outside"
    if position_m < PORTAL_M:
        return "entrance"
    if position_m < pipe_length_m - PORTAL_M:
        return "inside"
    return "exit"


class Chains:
    """Builds tracks online from links, so a long mission never holds all its correspondences at once."""

    def __init__(self):
        self._frame = 0
        self._open = {}  # feature index in the current frame -> (start frame, length so far)
        self._ended = []

    def add(self, link):
        """Link frame t to t+1: a K×2 array of (feature index in t, feature index in t+1), one-to-one."""
        pairs = np.asarray(link, np.int64).reshape(-1, 2).tolist()
        carried = {}
        for ia, ib in pairs:
            start, length = self._open.get(ia, (self._frame, 1))
            carried[ib] = (start, length + 1)
        linked = {ia for ia, _ in pairs}
        self._ended.extend(track for ia, track in self._open.items() if ia not in linked)
        self._open = carried
        self._frame += 1

    def tracks(self):
        """Every track as (start frame, length), the ones alive at the last frame included; sorted."""
        return sorted(self._ended + list(self._open.values()))


class _DescriptorTracker:
    def __init__(self, detector, settings):
        self.detector, self.settings = detector, settings
        self.chains, self.counts, self._prev = Chains(), [], None

    def step(self, img):
        current = features.detect(img, self.detector, self.settings)
        if self._prev is not None:
            link = features.correspond(self._prev, current, self.settings)
            self.chains.add(link)
            self.counts.append(len(link))
        self._prev = current


class _KltTracker:
    def __init__(self, settings):
        self.settings = settings
        self.chains, self.counts = Chains(), []
        self._prev_img, self._points = None, None

    def step(self, img):
        if self._prev_img is None:
            self._points = features.corners(img, self.settings)
        else:
            kept, moved = features.klt_track(self._prev_img, img, self._points, self.settings)
            self.chains.add(np.stack([kept, np.arange(len(kept))], axis=1))
            self.counts.append(len(kept))
            self._points = np.concatenate([moved, self._top_up(img, moved)])
        self._prev_img = img

    def _top_up(self, img, tracked):
        """Fresh corners away from the tracked ones, so the set stays near max_corners."""
        missing = self.settings.max_corners - len(tracked)
        if missing <= 0:
            return np.zeros((0, 2), np.float32)
        mask = np.full(img.shape, 255, np.uint8)
        for x, y in np.round(tracked).astype(int).tolist():
            cv2.circle(mask, (x, y), self.settings.corner_min_distance, 0, -1)
        return features.corners(img, self.settings, max_corners=missing, mask=mask)


def tracker(detector, settings=features.DEFAULT):
    """A tracker with ``step(img)`` per frame; afterwards ``chains.tracks()`` and ``counts`` (per link)."""
    features.check_detector(detector)
    if detector == "klt":
        return _KltTracker(settings)
    return _DescriptorTracker(detector, settings)


def mean_or_none(values):
    return float(np.mean(values)) if len(values) else None


def summarise(tracks, counts, positions, pipe_length_m):
    """l̄ and matches per frame over the sequence and per segment.

    ``tracks``: (start frame, length) pairs; ``counts``: matches of link t (frame t → t+1);
    ``positions``: position_m of each frame of the sequence.
    """
    segment_of = [segment(p, pipe_length_m) for p in positions]
    lengths = [length for _, length in tracks]
    out = {
        "mean_track_length": mean_or_none(lengths),
        "tracks": len(lengths),
        "matches_per_frame": mean_or_none(counts),
        "links": len(counts),
        "segments": {},
    }
    for name in SEGMENTS:
        seg_lengths = [length for start, length in tracks if segment_of[start] == name]
        seg_counts = [c for t, c in enumerate(counts) if segment_of[t] == name]
        out["segments"][name] = {
            "frames": segment_of.count(name),
            "mean_track_length": mean_or_none(seg_lengths),
            "tracks": len(seg_lengths),
            "matches_per_frame": mean_or_none(seg_counts),
            "links": len(seg_counts),
        }
    return out
