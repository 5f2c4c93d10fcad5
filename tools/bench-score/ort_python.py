"""ONNX Runtime's own Python API on the project's models: the peer `nighthawk bench score` compares against.

Loads one model with one intra-op thread count, prints "ready", then answers each line
"WIDTHxHEIGHT" on stdin with the milliseconds of one session.run on an input of that size. The
benchmark alternates one Rust call and one of these, so both sides share the machine's
conditions whatever its other tenants do.
"""
import argparse
import sys
import time

import numpy as np
import onnxruntime as ort


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", required=True, help="path.onnx")
    parser.add_argument("--size", action="append", required=True, help="WIDTHxHEIGHT")
    parser.add_argument("--threads", type=int, required=True)
    args = parser.parse_args()
    options = ort.SessionOptions()
    options.intra_op_num_threads = args.threads
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(args.model, options, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    images = {}
    for size in args.size:
        width, height = (int(v) for v in size.split("x"))
        images[size] = rng.normal(size=(1, 3, height, width)).astype(np.float32)
    print("ready", flush=True)
    for line in sys.stdin:
        size = line.strip()
        if size not in images:
            raise SystemExit(f"unknown size {size!r}; started with {sorted(images)}")
        started = time.perf_counter()
        session.run(None, {"image": images[size]})
        print(1000.0 * (time.perf_counter() - started), flush=True)


if __name__ == "__main__":
    main()
