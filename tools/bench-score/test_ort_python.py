"""The Python peer of `nighthawk bench score`: its protocol, and that its M_feat is the real one
(the independent reference values), so the benchmark compares like with like."""

import json
import os
import subprocess
import sys

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
REFERENCE = os.path.normpath(os.path.join(ROOT, "..", "shared", "reference"))
MODEL = os.path.join(ROOT, "models", "faster2d2_WASF_N16.onnx")


def start(frames):
    peer = subprocess.Popen(
        [sys.executable, os.path.join(HERE, "ort_python.py"), "--model", MODEL, "--threads", "1"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    for grey in frames:
        height, width = grey.shape
        peer.stdin.write(f"{width}x{height}\n".encode() + grey.tobytes())
    peer.stdin.write(b"\n")
    peer.stdin.flush()
    return peer


def test_the_peer_answers_timings_and_the_reference_m_feat():
    with open(os.path.join(REFERENCE, "r2d2_expected.json")) as f:
        case = next(c for c in json.load(f)["cases"] if c["image"] == "images/brick_160x120.png")
    grey = np.asarray(Image.open(os.path.join(REFERENCE, case["image"])))
    small = np.full((20, 24), 128, dtype=np.uint8)
    peer = start([grey, small])
    try:
        assert peer.stdout.readline().strip() == b"ready"
        for _ in range(2):
            peer.stdin.write(b"160x120\n")
            peer.stdin.flush()
            wall_ms, cpu_ms, run_ms, m_feat = (float(v) for v in peer.stdout.readline().split())
            assert 0 < run_ms <= wall_ms and cpu_ms > 0
            assert abs(m_feat - case["faster2d2_WASF_N16"]["m_feat"]) <= 1e-4
        peer.stdin.write(b"24x20\n")
        peer.stdin.flush()
        assert len(peer.stdout.readline().split()) == 4
        peer.stdin.write(b"640x480\n")
        peer.stdin.flush()
        peer.stdin.close()
        assert peer.wait(timeout=30) != 0
        assert b"unknown size '640x480'" in peer.stderr.read()
    finally:
        peer.kill()
        peer.wait()


def test_a_short_frame_is_refused_with_its_size():
    peer = subprocess.run(
        [sys.executable, os.path.join(HERE, "ort_python.py"), "--model", MODEL, "--threads", "1"],
        input=b"16x16\n" + bytes(100),
        capture_output=True,
        timeout=60,
    )
    assert peer.returncode != 0
    assert b"frame 16x16: got 100 bytes, expected 256" in peer.stderr
