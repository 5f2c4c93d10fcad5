"""ONNX Runtime's own Python API on the project's models: the peer `nighthawk bench score` compares against.

It does the whole job the Rust scorer does, the way a Python user would write it: a grey uint8
frame is normalised into the [1,3,H,W] ImageNet tensor with numpy, `session.run` gives both maps,
and M_feat = mean(repeatability) · mean(reliability)².

Protocol (stdin binary, stdout text):
- start-up: for each frame, a line "WIDTHxHEIGHT" followed by WIDTH·HEIGHT raw grey bytes, then an
  empty line; the peer loads the model and prints "ready".
- each request: a line "WIDTHxHEIGHT"; the answer is "WALL_MS CPU_MS RUN_MS M_FEAT" for one M_feat
  of that frame: its wall-clock time, this process's CPU time (all threads), and the wall-clock time
  of `session.run` alone.
The benchmark alternates one Rust call and one of these, so both sides share the machine's
conditions whatever its other tenants do, and checks M_FEAT against its own.
"""
import argparse
import sys
import time

import numpy as np
import onnxruntime as ort

MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32).reshape(1, 3, 1, 1)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32).reshape(1, 3, 1, 1)


def m_feat(session: ort.InferenceSession, grey: np.ndarray) -> tuple[float, float]:
    """M_feat of a grey uint8 frame, and the seconds `session.run` took."""
    image = ((grey.astype(np.float32) / np.float32(255.0))[None, None] - MEAN) / STD
    started = time.perf_counter()
    repeatability, reliability = session.run(["repeatability", "reliability"], {"image": image})
    run = time.perf_counter() - started
    value = float(repeatability.mean(dtype=np.float64)) * float(reliability.mean(dtype=np.float64)) ** 2
    return value, run


def read_frames(stream) -> dict:
    frames = {}
    while True:
        line = stream.readline()
        if not line:
            raise SystemExit("stdin closed before the empty line that ends the frames")
        size = line.strip().decode()
        if not size:
            return frames
        width, height = (int(v) for v in size.split("x"))
        pixels = stream.read(width * height)
        if len(pixels) != width * height:
            raise SystemExit(f"frame {size}: got {len(pixels)} bytes, expected {width * height}")
        frames[size] = np.frombuffer(pixels, dtype=np.uint8).reshape(height, width)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", required=True, help="path.onnx")
    parser.add_argument("--threads", type=int, required=True)
    args = parser.parse_args()
    frames = read_frames(sys.stdin.buffer)
    options = ort.SessionOptions()
    options.intra_op_num_threads = args.threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(args.model, options, providers=["CPUExecutionProvider"])
    print("ready", flush=True)
    for line in sys.stdin.buffer:
        size = line.strip().decode()
        if size not in frames:
            raise SystemExit(f"unknown size {size!r}; started with {sorted(frames)}")
        wall, cpu = time.perf_counter(), time.process_time()
        value, run = m_feat(session, frames[size])
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        print(f"{1000.0 * wall} {1000.0 * cpu} {1000.0 * run} {value!r}", flush=True)


if __name__ == "__main__":
    main()
