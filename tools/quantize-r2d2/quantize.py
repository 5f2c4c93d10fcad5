"""INT8 static quantisation of the R2D2 ONNX models, calibrated on simulator frames, and the check
that decides which format is offered: Spearman agreement of M_feat with fp32 on every ONNX
Runtime CPU kernel path this machine can run, and the speed-up.

    .venv/bin/python tools/quantize-r2d2/quantize.py [--model faster2d2] [--formats u8s8,u8u8,...] [--keep]

Frames: `nighthawk sim` renders the culvert at several positions with a sweep of LED power and
exposure (including under- and over-exposure); they are downsampled to 160x120 with OpenCV's
INTER_AREA, like the pipeline's `downsample` node. Half calibrate, the other half (50) are held
out for evaluation, beside the 16 real 160x120 reference images of `shared/reference`.

Why more than one kernel path: ONNX Runtime's x86 U8S8 kernels on CPUs without VNNI (AVX2-only
AMD EPYC, for one) multiply with VPMADDUBSW, whose 16-bit pair sums saturate; with VNNI
(VPDPBUSD) or AMX they do not. So a model can be accurate on one machine and rank frames at
random on the next. The AVX2-without-VNNI path is run here under valgrind, whose virtual CPU
reports AVX2 and FMA but neither AVX-512 nor VNNI, so ONNX Runtime dispatches to exactly the
kernels such a CPU gets. The speed is measured natively only: timings under valgrind mean nothing.

With --keep the fastest format that cannot saturate on any ONNX Runtime CPU kernel and reaches
rho >= 0.98 on every path and every frame set is written to models/<name>_WASF_N16_int8.onnx, carrying in its metadata the
fp32 M_feat of the built-in check frames (operators/score/src/int8_check/) that `score/r2d2`
compares against when it loads the model.
"""
import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import onnx
import onnxruntime as ort
from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType, quantize_static

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT.parent / "shared" / "reference"
CHECK_FRAMES = ROOT / "operators" / "score" / "src" / "int8_check"
MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
FILES = {"r2d2": "r2d2_WASF_N16", "faster2d2": "faster2d2_WASF_N16"}
RHO_NEEDED = 0.98
# The metadata key `score/r2d2` reads; its value is JSON (see `check_metadata`).
CHECK_KEY = "nighthawk.int8_check"
# activation type, weight type, reduce_range, and whether no ONNX Runtime CPU kernel can saturate
# on it. U8S8 pair sums on x86 without VNNI (VPMADDUBSW) reach 2 * 255 * 127 > 32767; S8S8 goes
# through the same kernels there (its activations shifted to unsigned: every number in the table
# of models/README.md is the same as U8S8's). 7-bit weights (reduce_range) keep the sum at
# 2 * 255 * 64 = 32640, and U8U8 multiplies in 16 bits: those two cannot saturate, which is
# what ONNX Runtime's quantisation guide recommends against saturation.
FORMATS = {
    "u8s8": (QuantType.QUInt8, QuantType.QInt8, False, False),
    "u8s8-reduce-range": (QuantType.QUInt8, QuantType.QInt8, True, True),
    "u8u8": (QuantType.QUInt8, QuantType.QUInt8, False, True),
    "s8s8": (QuantType.QInt8, QuantType.QInt8, False, False),
}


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
                shutil.rmtree(out)
    return frames


def reference_frames() -> list[np.ndarray]:
    cases = json.loads((REFERENCE / "r2d2_expected.json").read_text())["cases"]
    return [cv2.imread(str(REFERENCE / case["image"]), cv2.IMREAD_GRAYSCALE)
            for case in cases if case["width"] == 160]


def check_frames() -> list[tuple[str, np.ndarray]]:
    """The frames `score/r2d2` scores when it loads an INT8 model, in its order (by name)."""
    return [(path.name, cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))
            for path in sorted(CHECK_FRAMES.glob("*.pgm"))]


def to_input(grey: np.ndarray) -> np.ndarray:
    rgb = np.repeat((grey.astype(np.float32) / 255.0)[..., None], 3, axis=2)
    return ((rgb - MEAN) / STD).transpose(2, 0, 1)[None].astype(np.float32)


class Frames(CalibrationDataReader):
    def __init__(self, frames):
        self.inputs = iter([{"image": to_input(f)} for f in frames])

    def get_next(self):
        return next(self.inputs, None)


def session(path: Path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def m_feat(session, frames):
    values = []
    for frame in frames:
        rep, rel = session.run(["repeatability", "reliability"], {"image": to_input(frame)})
        values.append(float(rep.mean()) * float(rel.mean()) ** 2)
    return np.array(values)


def ms_per_frame(session, frame, seconds=2.0):
    feed = {"image": to_input(frame)}
    session.run(None, feed)
    best = float("inf")
    # Fastest of short batches: the least disturbed by whatever else the shared machine does.
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        start = time.perf_counter()
        for _ in range(5):
            session.run(None, feed)
        best = min(best, (time.perf_counter() - start) / 5)
    return 1000.0 * best


def spearman(a, b):
    rank = lambda x: np.argsort(np.argsort(x)).astype(float)
    return float(np.corrcoef(rank(a), rank(b))[0, 1])


def evaluate(models: dict[str, Path], frame_sets: dict[str, list[np.ndarray]]) -> dict:
    """M_feat of every frame set under every model, on whatever kernels this process gets."""
    return {name: {set_name: m_feat(session(path), frames).tolist() for set_name, frames in frame_sets.items()}
            for name, path in models.items()}


def evaluate_emulated_avx2(models: dict[str, Path], frame_sets: dict[str, list[np.ndarray]], work: Path) -> dict:
    """`evaluate` in a child process under valgrind: the AVX2-without-VNNI kernels."""
    frames_file = work / "frames.npz"
    np.savez(frames_file, **{name: np.stack(frames) for name, frames in frame_sets.items()})
    request = work / "request.json"
    request.write_text(json.dumps({"models": {k: str(v) for k, v in models.items()}, "frames": str(frames_file)}))
    out = subprocess.run(["valgrind", "-q", "--error-limit=no", "--log-file=/dev/null", sys.executable,
                          __file__, "--evaluate", str(request)], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


CPUID_PROBE = r"""#include <cpuid.h>
#include <stdio.h>
int main(void) {
    unsigned a, b, c, d;
    __cpuid_count(7, 0, a, b, c, d);
    int vnni = ((b >> 16) & 1) | ((c >> 11) & 1);  /* AVX-512F, AVX512-VNNI */
    __cpuid_count(7, 1, a, b, c, d);
    vnni |= (a >> 4) & 1;                          /* AVX-VNNI */
    printf("%d\n", vnni);
    return 0;
}
"""


def emulated_cpu_lacks_vnni(work: Path) -> bool:
    """Whether valgrind's virtual CPU lacks AVX-512 and VNNI: checked through CPUID, not assumed
    (/proc/cpuinfo shows the host's flags even under valgrind)."""
    if shutil.which("valgrind") is None or shutil.which("gcc") is None:
        return False
    source, binary = work / "cpuid.c", work / "cpuid"
    source.write_text(CPUID_PROBE)
    subprocess.run(["gcc", "-O1", str(source), "-o", str(binary)], check=True)
    answer = subprocess.run(["valgrind", "-q", str(binary)], capture_output=True, text=True, check=True).stdout
    return answer.strip() == "0"


def quantize(fp32: Path, out: Path, calibration, fmt: str) -> None:
    activation, weight, reduce_range, _ = FORMATS[fmt]
    convolutions = [n.name for n in onnx.load(str(fp32)).graph.node if n.op_type == "Conv"]
    # The trunk's convolutions but the first and the heads. The heads: the descriptor map is
    # squared and fed to sigmoid/softplus outputs near saturation, where 8-bit steps are too
    # coarse (quantised, rho 0.02). The first: it sees the normalised image, where one 8-bit step
    # is about a grey level, so a dark frame loses its texture (quantised, rho 0.956 on the
    # reference images even where nothing saturates; fp32, 0.988).
    trunk = [name for name in convolutions[1:] if name != "heads"]
    # Percentile (99.999 %) rather than min/max ranges: a few bright outliers no longer stretch
    # the steps of every activation (largest M_feat error on the references 7.8 % → 1.9 %).
    quantize_static(str(fp32), str(out), Frames(calibration), quant_format=QuantFormat.QDQ,
                    activation_type=activation, weight_type=weight, per_channel=True,
                    reduce_range=reduce_range, op_types_to_quantize=["Conv"], nodes_to_quantize=trunk,
                    calibrate_method=CalibrationMethod.Percentile)


def check_metadata(fp32_session, fmt: str, tolerance: float) -> str:
    frames = check_frames()
    if not frames:
        raise SystemExit(f"error: no check frames (*.pgm) in {CHECK_FRAMES}")
    return json.dumps({
        "format": fmt,
        "frames": [name for name, _ in frames],
        "fp32_m_feat": m_feat(fp32_session, [frame for _, frame in frames]).tolist(),
        "max_relative_error": tolerance,
    })


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", choices=sorted(FILES), default="faster2d2")
    parser.add_argument("--formats", default=",".join(FORMATS), help="comma-separated, from: " + ", ".join(FORMATS))
    parser.add_argument("--nighthawk", default=str(ROOT / "target/release/nighthawk"))
    parser.add_argument("--keep", action="store_true")
    parser.add_argument("--check-tolerance", type=float, default=0.05,
                        help="largest relative M_feat error on a check frame that score/r2d2 accepts at load")
    parser.add_argument("--out-json", help="also write the measurements here")
    parser.add_argument("--evaluate", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.evaluate:
        request = json.loads(Path(args.evaluate).read_text())
        loaded = np.load(request["frames"])
        frame_sets = {name: list(loaded[name]) for name in loaded.files}
        print(json.dumps(evaluate({k: Path(v) for k, v in request["models"].items()}, frame_sets)))
        return 0
    formats = [f for f in args.formats.split(",") if f]
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise SystemExit(f"error: unknown format(s) {unknown}; choose from {list(FORMATS)}")
    fp32 = ROOT / "models" / f"{FILES[args.model]}.onnx"
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        frames = render_frames(Path(args.nighthawk), work)
        calibration = frames[0::2]
        frame_sets = {"sim": frames[1::2], "reference": reference_frames()}
        models = {"fp32": fp32}
        for fmt in formats:
            models[fmt] = work / f"int8_{fmt}.onnx"
            quantize(fp32, models[fmt], calibration, fmt)
        paths = {"native": evaluate(models, frame_sets)}
        if emulated_cpu_lacks_vnni(work):
            # fp32 has no saturating kernel: its values are the native ones (and the reference
            # images' agree with shared/reference within 1e-4 on every CPU, tests say).
            int8_models = {name: path for name, path in models.items() if name != "fp32"}
            emulated = evaluate_emulated_avx2(int8_models, frame_sets, work)
            paths["avx2-no-vnni (valgrind)"] = {"fp32": paths["native"]["fp32"], **emulated}
        else:
            print("warning: no valgrind (or gcc), or its CPU has AVX-512/VNNI here: the AVX2-without-VNNI path is not run",
                  file=sys.stderr)
        speed = {name: ms_per_frame(session(path), frame_sets["sim"][0]) for name, path in models.items()}
        table = {}
        for fmt in formats:
            row = {"ms_160x120_1_thread": round(speed[fmt], 2), "speedup": round(speed["fp32"] / speed[fmt], 2)}
            for path, values in paths.items():
                for set_name in frame_sets:
                    fp, q = np.array(values["fp32"][set_name]), np.array(values[fmt][set_name])
                    row[f"rho {set_name} {path}"] = round(spearman(fp, q), 4)
                    row[f"max rel err {set_name} {path}"] = round(float(np.max(np.abs(q - fp) / fp)), 4)
            row["cannot_saturate"] = FORMATS[fmt][3]
            # Accurate here is not enough: a format that can saturate may still do so on frames
            # (or kernels) this check has not seen.
            row["offered"] = all(v >= RHO_NEEDED for k, v in row.items() if k.startswith("rho")) \
                and speed[fmt] < speed["fp32"] and FORMATS[fmt][3]
            table[fmt] = row
        result = {
            "model": args.model,
            "cpu": cpu_name(),
            "frames_calibration": len(calibration),
            "frames_evaluation": {name: len(f) for name, f in frame_sets.items()},
            "kernel_paths": list(paths),
            "fp32_ms_160x120_1_thread": round(speed["fp32"], 2),
            "formats": table,
        }
        print(json.dumps(result, indent=1))
        if args.out_json:
            Path(args.out_json).write_text(json.dumps(result, indent=1) + "\n")
        if args.keep:
            offered = sorted((f for f in formats if table[f]["offered"]), key=lambda f: -table[f]["speedup"])
            if not offered:
                print("nothing kept: no format that cannot saturate reaches rho >= 0.98 on every path and is faster",
                      file=sys.stderr)
                return 1
            best = offered[0]
            model = onnx.load(str(models[best]))
            entry = model.metadata_props.add()
            entry.key, entry.value = CHECK_KEY, check_metadata(session(fp32), best, args.check_tolerance)
            target = ROOT / "models" / f"{FILES[args.model]}_int8.onnx"
            onnx.save(model, str(target))
            print(f"kept {best}: {target}")
    return 0


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


if __name__ == "__main__":
    sys.exit(main())
