"""ONNX Runtime's own Python API on the project's models: the peer `nighthawk bench score` compares against.

Prints one JSON object per line: {"model", "width", "height", "threads", "ms_per_frame"}.
"""
import argparse
import json
import time

import numpy as np
import onnxruntime as ort


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", action="append", required=True, help="name=path.onnx")
    parser.add_argument("--size", action="append", required=True, help="WIDTHxHEIGHT")
    parser.add_argument("--threads", action="append", type=int, required=True)
    parser.add_argument("--seconds", type=float, default=2.0, help="time budget per cell")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    for spec in args.model:
        name, path = spec.split("=", 1)
        for threads in args.threads:
            options = ort.SessionOptions()
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
            session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
            for size in args.size:
                width, height = (int(v) for v in size.split("x"))
                image = rng.normal(size=(1, 3, height, width)).astype(np.float32)
                session.run(None, {"image": image})
                runs, started = 0, time.perf_counter()
                while runs < 3 or time.perf_counter() - started < args.seconds:
                    session.run(None, {"image": image})
                    runs += 1
                elapsed = time.perf_counter() - started
                print(json.dumps({"model": name, "width": width, "height": height, "threads": threads,
                                  "ms_per_frame": 1000.0 * elapsed / runs}), flush=True)


if __name__ == "__main__":
    main()
