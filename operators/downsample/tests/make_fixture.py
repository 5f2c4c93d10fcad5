#!/usr/bin/env python3
"""Writes fixtures/inter_area.json: OpenCV's INTER_AREA results that tests/inter_area.rs checks
nighthawk-downsample against.

Run with the repository's venv (tools/requirements.txt pins opencv-python-headless 4.x):
    .venv/bin/python operators/downsample/tests/make_fixture.py

Inputs are not stored: they follow a seeded rule that the Rust test reproduces (see `pixels`).
Expected outputs are stored base64-encoded, row-major, no padding:
- `gray` / `rgb`: cv2.resize(INTER_AREA) of the input converted to float64 exactly as the crate
  converts it (mono8 as is, mono16 / 257, Rec. 601 luma 0.299 R + 0.587 G + 0.114 B for grey
  from colour), rounded half away from zero and clamped to 0..255. This is the crate's contract,
  so its output must equal these bit for bit.
- `opencv_8bit_diffs`: where OpenCV's own 8-bit resize (mono8 -> grey, rgb8 -> rgb) differs
  from the above, as [sample index, OpenCV's value]. It accumulates in float32 and rounds halves
  to even, so it may differ by 1; the test checks that it never differs by more.
"""

import base64
import json
import pathlib

import cv2
import numpy as np

GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def splitmix64(seed, count):
    """Outputs 1..=count of splitmix64 started at `seed` (counter form, wrapping u64)."""
    with np.errstate(over="ignore"):
        z = np.uint64(seed) + np.arange(1, count + 1, dtype=np.uint64) * GOLDEN
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


def pixels(fmt, seed, width, height):
    """Sample k (row-major, channels interleaved) = ramp + noise, with noise from the k-th
    splitmix64 output. 8-bit: ramp (x, y, x + y for channels 0, 1, 2) scaled to 0..=191, plus
    the top 6 bits of the output (0..=254 in all). mono16: x ramp scaled to 0..=49151 plus the
    top 14 bits (0..=65534)."""
    channels = 3 if fmt == "rgb8" else 1
    z = splitmix64(seed, width * height * channels).reshape(height, width, channels)
    y, x = np.mgrid[0:height, 0:width].astype(np.int64)
    if fmt == "mono16":
        ramp = (x * 49151) // (width - 1)
        return (ramp + (z[:, :, 0] >> np.uint64(50)).astype(np.int64)).astype(np.uint16)
    ramps = [(x * 191) // (width - 1), (y * 191) // (height - 1), ((x + y) * 191) // (width + height - 2)]
    noise = (z >> np.uint64(58)).astype(np.int64)
    img = np.stack([ramps[c] + noise[:, :, c] for c in range(channels)], axis=2).astype(np.uint8)
    return img[:, :, 0] if channels == 1 else img


def round_half_away(values):
    fraction = values - np.floor(values)
    return np.clip(np.where(fraction >= 0.5, np.ceil(values), np.floor(values)), 0, 255).astype(np.uint8)


def area(img, out_width, out_height):
    return cv2.resize(img, (out_width, out_height), interpolation=cv2.INTER_AREA)


def b64(array):
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def case(name, fmt, seed, size, out_size, rgb=False):
    (width, height), (out_width, out_height) = size, out_size
    img = pixels(fmt, seed, width, height)
    entry = {"name": name, "format": fmt, "seed": seed, "width": width, "height": height,
             "out_width": out_width, "out_height": out_height}
    if fmt == "mono16":
        grey = img.astype(np.float64) / 257.0
    elif fmt == "rgb8":
        f = img.astype(np.float64)
        grey = 0.299 * f[:, :, 0] + 0.587 * f[:, :, 1] + 0.114 * f[:, :, 2]
    else:
        grey = img.astype(np.float64)
    entry["gray"] = b64(round_half_away(area(grey, out_width, out_height)))
    native = None
    if rgb:
        expected = round_half_away(area(img.astype(np.float64), out_width, out_height))
        entry["rgb"] = b64(expected)
        native = area(img, out_width, out_height)
    elif fmt == "mono8":
        expected = round_half_away(area(grey, out_width, out_height))
        native = area(img, out_width, out_height)
    if native is not None:
        expected, native = expected.reshape(-1), native.reshape(-1)
        where = np.flatnonzero(expected != native)
        entry["opencv_8bit_diffs"] = [[int(i), int(native[i])] for i in where]
    return entry


def main():
    cases = [
        case("mono8 640x480 to 160x120 (factor 4)", "mono8", 1, (640, 480), (160, 120)),
        case("mono8 641x479 to 160x120", "mono8", 2, (641, 479), (160, 120)),
        case("mono8 320x240 to 100x75 (factor 3.2)", "mono8", 3, (320, 240), (100, 75)),
        case("mono8 64x48 to 32x24 (factor 2)", "mono8", 4, (64, 48), (32, 24)),
        case("mono8 37x29 to 10x7", "mono8", 5, (37, 29), (10, 7)),
        case("mono8 81x61 to 81x20 (x kept)", "mono8", 6, (81, 61), (81, 20)),
        case("mono8 300x200 to 7x3", "mono8", 7, (300, 200), (7, 3)),
        case("rgb8 640x480 to 160x120 (factor 4)", "rgb8", 8, (640, 480), (160, 120)),
        case("rgb8 641x479 to 160x120", "rgb8", 9, (641, 479), (160, 120), rgb=True),
        case("rgb8 320x240 to 100x75", "rgb8", 10, (320, 240), (100, 75), rgb=True),
        case("rgb8 64x48 to 32x24 (factor 2)", "rgb8", 11, (64, 48), (32, 24), rgb=True),
        case("mono16 320x240 to 100x75", "mono16", 12, (320, 240), (100, 75)),
    ]
    fixture = {
        "what": "cv2.resize INTER_AREA outputs for nighthawk-downsample's tests; see make_fixture.py",
        "opencv": cv2.__version__,
        "cases": cases,
    }
    out = pathlib.Path(__file__).with_name("fixtures") / "inter_area.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(fixture, separators=(",", ":")) + "\n")
    print(f"wrote {out} ({out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
