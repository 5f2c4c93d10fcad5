"""ONNX Runtime's own Python API on the project's models: the peer `nighthawk bench score` compares against.

Prints one JSON object per line: {"model", "width", "height", "threads", "ms_per_frame"}, where
ms_per_frame is the fastest call in the time budget (the statistic the Rust side reports too:
other tenants of a shared machine only ever add time).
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
                runs, started, fastest = 0, time.perf_counter(), float("inf")
                while runs < 3 or time.perf_counter() - started < args.seconds:
                    call = time.perf_counter()
                    session.run(None, {"image": image})
                    fastest = min(fastest, time.perf_counter() - call)
                    runs += 1
                print(json.dumps({"model": name, "width": width, "height": height, "threads": threads,
                                  "ms_per_frame": 1000.0 * fastest}), flush=True)


if __name__ == "__main__":
    main()
