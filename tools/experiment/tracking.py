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
* **Surface track**: a track every observation of which lies on a pixel that saw a surface (the pipe's
  wall or floor, the headwall, the ground outside) in the simulator's mask of that frame, not the sky or the
  exit disc, whose image stands still while the robot walks.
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
        # feature index in the current frame -> (start frame, length so far, on a surface all along)
        self._open = {}
        self._ended = []

    def add(self, link, surface_a=None, surface_b=None):
        """Link frame t to t+1: a K×2 array of (feature index in t, feature index in t+1), one-to-one.
        ``surface_a`` / ``surface_b``: per feature of t / t+1, whether it lies on a surface (None: all do)."""
        pairs = np.asarray(link, np.int64).reshape(-1, 2).tolist()
        carried = {}
        for ia, ib in pairs:
            on_a = True if surface_a is None else bool(surface_a[ia])
            start, length, surface = self._open.get(ia, (self._frame, 1, on_a))
            on_b = True if surface_b is None else bool(surface_b[ib])
            carried[ib] = (start, length + 1, surface and on_b)
        linked = {ia for ia, _ in pairs}
        self._ended.extend(track for ia, track in self._open.items() if ia not in linked)
        self._open = carried
        self._frame += 1

    def tracks(self):
        """Every track as (start frame, length, surface), the ones alive at the last frame included; sorted."""
        return sorted(self._ended + list(self._open.values()))


def on_surface(points, mask):
    """Per point (N×2, x y), whether the mask is set at its pixel (None without a mask)."""
    if mask is None:
        return None
    if len(points) == 0:
        return np.zeros(0, bool)
    h, w = mask.shape
    x = np.clip(np.round(points[:, 0]).astype(int), 0, w - 1)
    y = np.clip(np.round(points[:, 1]).astype(int), 0, h - 1)
    return mask[y, x] > 0


class _DescriptorTracker:
    def __init__(self, detector, settings):
        self.detector, self.settings = detector, settings
        self.chains, self.counts, self._prev, self._prev_surface = Chains(), [], None, None

    def step(self, img, mask=None):
        """Adds a frame; returns its detections (for visual odometry to reuse)."""
        current = features.detect(img, self.detector, self.settings)
        surface = on_surface(current.points, mask)
        if self._prev is not None:
            link = features.correspond(self._prev, current, self.settings)
            self.chains.add(link, self._prev_surface, surface)
            self.counts.append(len(link))
        self._prev, self._prev_surface = current, surface
        return current


class _KltTracker:
    def __init__(self, settings):
        self.settings = settings
        self.chains, self.counts = Chains(), []
        self._prev_img, self._prev_mask, self._points = None, None, None

    def step(self, img, mask=None):
        """Adds a frame; returns None (KLT has no detections to reuse)."""
        if self._prev_img is None:
            self._points = features.corners(img, self.settings)
        else:
            kept, moved = features.klt_track(self._prev_img, img, self._points, self.settings)
            self.chains.add(np.stack([kept, np.arange(len(kept))], axis=1),
                            on_surface(self._points, self._prev_mask), on_surface(moved, mask))
            self.counts.append(len(kept))
            self._points = np.concatenate([moved, self._top_up(img, moved)])
        self._prev_img, self._prev_mask = img, mask
        return None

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
    """A tracker with ``step(img, mask)`` per frame; afterwards ``chains.tracks()`` and ``counts`` (per link)."""
    features.check_detector(detector)
    if detector == "klt":
        return _KltTracker(settings)
    return _DescriptorTracker(detector, settings)


def mean_or_none(values):
    return float(np.mean(values)) if len(values) else None


def summarise(tracks, counts, positions, pipe_length_m):
    """l̄ and matches per frame over the sequence and per segment.

    ``tracks``: (start frame, length, surface) triples; ``counts``: matches of link t (frame t → t+1);
    ``positions``: position_m of each frame of the sequence.
    """
    segment_of = [segment(p, pipe_length_m) for p in positions]
    lengths = [length for _, length, _ in tracks]
    surface_lengths = [length for _, length, surface in tracks if surface]
    out = {
        "mean_track_length": mean_or_none(lengths),
        "tracks": len(lengths),
        "mean_surface_track_length": mean_or_none(surface_lengths),
        "surface_tracks": len(surface_lengths),
        "matches_per_frame": mean_or_none(counts),
        "links": len(counts),
        "segments": {},
    }
    for name in SEGMENTS:
        seg_lengths = [length for start, length, _ in tracks if segment_of[start] == name]
        seg_surface = [length for start, length, surface in tracks if surface and segment_of[start] == name]
        seg_counts = [c for t, c in enumerate(counts) if segment_of[t] == name]
        out["segments"][name] = {
            "frames": segment_of.count(name),
            "mean_track_length": mean_or_none(seg_lengths),
            "tracks": len(seg_lengths),
            "mean_surface_track_length": mean_or_none(seg_surface),
            "surface_tracks": len(seg_surface),
            "matches_per_frame": mean_or_none(seg_counts),
            "links": len(seg_counts),
        }
    return out
