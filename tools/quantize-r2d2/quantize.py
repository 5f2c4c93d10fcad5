"""INT8 static quantisation of the R2D2 ONNX models, calibrated on simulator frames, and the check
that decides whether it is offered: speed-up and Spearman agreement of M_feat with fp32.

    .venv/bin/python tools/quantize-r2d2/quantize.py [--model faster2d2] [--keep]

Frames: `nighthawk sim` renders the culvert at several positions with a sweep of LED power and
exposure (including under- and over-exposure); they are downsampled to 160x120 with OpenCV's
INTER_AREA, like the pipeline's `downsample` node. Half calibrate, the other half evaluate.
With --keep the quantised model is written to models/<name>_WASF_N16_int8.onnx, but only if it
is faster and its Spearman rho against fp32 is at least 0.98.
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

ROOT = Path(__file__).resolve().parents[2]
MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
FILES = {"r2d2": "r2d2_WASF_N16", "faster2d2": "faster2d2_WASF_N16"}


def render_frames(nighthawk: Path, work: Path) -> list[np.ndarray]:
    config = work / "sim.yaml"
    config.write_text("pipe_length_m: 24\ntexture_mm: 5\nthreads: 2\n")
    frames = []
    for position in (-3.0, 0.5, 3.0, 8.0, 12.0):
        for led in (0.0, 0.25, 0.5, 1.0):
            for exposure in (100, 500, 2000, 8000, 30000):
                out = work / f"p{position}_l{led}_e{exposure}"
                subprocess.run(
                    [str(nighthawk), "sim", "--config", str(config), "--frames", "3", "--every", "3",
                     "--start-m", str(position), "--led-power", str(led), "--exposure-us", str(exposure),
                     "--out", str(out)],
                    check=True, stdout=subprocess.DEVNULL)
                grey = cv2.imread(str(out / "frame_000000.png"), cv2.IMREAD_GRAYSCALE)
                # Frame 0 already has the LED and exposure asked for on the command line.
                frames.append(cv2.resize(grey, (160, 120), interpolation=cv2.INTER_AREA))
    return frames


def to_input(grey: np.ndarray) -> np.ndarray:
    rgb = np.repeat((grey.astype(np.float32) / 255.0)[..., None], 3, axis=2)
    return ((rgb - MEAN) / STD).transpose(2, 0, 1)[None].astype(np.float32)


class Frames(CalibrationDataReader):
    def __init__(self, frames):
        self.inputs = iter([{"image": to_input(f)} for f in frames])

    def get_next(self):
        return next(self.inputs, None)


def m_feat(session, frames):
    values = []
    for frame in frames:
        rep, rel = session.run(["repeatability", "reliability"], {"image": to_input(frame)})
        values.append(float(rep.mean()) * float(rel.mean()) ** 2)
    return np.array(values)


def ms_per_frame(session, frame, seconds=2.0):
    feed = {"image": to_input(frame)}
    session.run(None, feed)
    runs, start = 0, time.perf_counter()
    while runs < 3 or time.perf_counter() - start < seconds:
        session.run(None, feed)
        runs += 1
    return 1000.0 * (time.perf_counter() - start) / runs


def spearman(a, b):
    rank = lambda x: np.argsort(np.argsort(x)).astype(float)
    return float(np.corrcoef(rank(a), rank(b))[0, 1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", choices=sorted(FILES), default="faster2d2")
    parser.add_argument("--nighthawk", default=str(ROOT / "target/release/nighthawk"))
    parser.add_argument("--keep", action="store_true")
    args = parser.parse_args()
    fp32 = ROOT / "models" / f"{FILES[args.model]}.onnx"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        frames = render_frames(Path(args.nighthawk), work)
        calibration, evaluation = frames[0::2], frames[1::2]
        int8 = work / "int8.onnx"
        # Only the convolutions of the trunk: the descriptor map is squared and fed to heads whose
        # sigmoid/softplus outputs sit close to their saturation, where 8-bit steps are too coarse.
        trunk = [n.name for n in onnx.load(str(fp32)).graph.node if n.op_type == "Conv" and n.name != "heads"]
        quantize_static(str(fp32), str(int8), Frames(calibration), quant_format=QuantFormat.QDQ,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, per_channel=True,
                        op_types_to_quantize=["Conv"], nodes_to_quantize=trunk)
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        sessions = {name: ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
                    for name, path in (("fp32", fp32), ("int8", int8))}
        values = {name: m_feat(session, evaluation) for name, session in sessions.items()}
        speed = {name: ms_per_frame(session, evaluation[0]) for name, session in sessions.items()}
        rho = spearman(values["fp32"], values["int8"])
        result = {
            "model": args.model,
            "frames_calibration": len(calibration),
            "frames_evaluation": len(evaluation),
            "fp32_ms_160x120_1_thread": round(speed["fp32"], 2),
            "int8_ms_160x120_1_thread": round(speed["int8"], 2),
            "speedup": round(speed["fp32"] / speed["int8"], 2),
            "spearman_m_feat": round(rho, 4),
            "max_abs_m_feat_difference": round(float(np.abs(values["fp32"] - values["int8"]).max()), 4),
        }
        holds = rho >= 0.98 and speed["int8"] < speed["fp32"]
        result["offered"] = bool(holds)
        print(json.dumps(result, indent=1))
        if args.keep and holds:
            target = ROOT / "models" / f"{FILES[args.model]}_int8.onnx"
            target.write_bytes(int8.read_bytes())
            print(f"kept: {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
