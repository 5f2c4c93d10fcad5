"""The two score peers of `nighthawk bench score` (ONNX Runtime's Python API, and the Rust path
behind `nighthawk bench score-peer` that `--instructions` counts): their common protocol, and that
both answer the real M_feat (the independent reference values), so the benchmark compares like
with like. The Rust peer is the debug binary `cargo test` builds before these tests run."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
REFERENCE = os.path.normpath(os.path.join(ROOT, "..", "shared", "reference"))
MODEL = os.path.join(ROOT, "models", "faster2d2_WASF_N16.onnx")
PEERS = {
    "python": [sys.executable, os.path.join(HERE, "ort_python.py")],
    "rust": [os.path.join(ROOT, "target", "debug", "nighthawk"), "bench", "score-peer"],
}


def command(side):
    return PEERS[side] + ["--model", MODEL, "--threads", "1"]


def start(side, frames):
    peer = subprocess.Popen(
        command(side),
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


@pytest.mark.parametrize("side", sorted(PEERS))
def test_the_peer_answers_timings_and_the_reference_m_feat(side):
    with open(os.path.join(REFERENCE, "r2d2_expected.json")) as f:
        case = next(c for c in json.load(f)["cases"] if c["image"] == "images/brick_160x120.png")
    grey = np.asarray(Image.open(os.path.join(REFERENCE, case["image"])))
    small = np.full((20, 24), 128, dtype=np.uint8)
    peer = start(side, [grey, small])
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
        assert b"unknown size" in peer.stderr.read()
    finally:
        peer.kill()
        peer.wait()


@pytest.mark.parametrize("side", sorted(PEERS))
def test_a_short_frame_is_refused_with_its_size(side):
    peer = subprocess.run(
        command(side),
        input=b"16x16\n" + bytes(100),
        capture_output=True,
        timeout=60,
    )
    assert peer.returncode != 0
    assert b"frame 16x16: got 100 bytes, expected 256" in peer.stderr, peer.stderr
