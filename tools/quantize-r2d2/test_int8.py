"""The shipped INT8 model against fp32 on every ONNX Runtime CPU kernel path this machine can run,
and the load-time check of `score/r2d2` against models that are wrong on them.

Kernel paths: the native one (whatever this CPU has: AMX, AVX512-VNNI, AVX-VNNI, or AVX2 alone),
and AVX2 without VNNI, under valgrind, whose virtual CPU reports AVX2 and FMA but no AVX-512
and no VNNI, so ONNX Runtime dispatches to the kernels of an AVX2-only AMD EPYC. A path that
cannot run here is skipped with the reason, never passed silently.
"""
import json
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
from onnxruntime.quantization import QuantFormat, QuantType, quantize_static

from quantize import CHECK_KEY, Frames, emulated_cpu_lacks_vnni

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT.parent / "shared" / "reference"
NIGHTHAWK = ROOT / "target" / "debug" / "nighthawk"
INT8 = ROOT / "models" / "faster2d2_WASF_N16_int8.onnx"
def reference_cases():
    cases = json.loads((REFERENCE / "r2d2_expected.json").read_text())["cases"]
    return [case for case in cases if case["width"] == 160]


def spearman(a, b):
    rank = lambda x: np.argsort(np.argsort(x)).astype(float)
    return float(np.corrcoef(rank(np.array(a)), rank(np.array(b)))[0, 1])


@pytest.fixture(scope="module")
def nighthawk():
    if not NIGHTHAWK.is_file():
        pytest.fail(f"{NIGHTHAWK} is missing: build it with `cargo build` (tools/test-all does)")
    return NIGHTHAWK


@pytest.fixture(scope="module")
def avx2_without_vnni(tmp_path_factory):
    """The command prefix that runs a program on AVX2-without-VNNI kernels, or a skip."""
    for tool in ("valgrind", "gcc"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not installed: the AVX2-without-VNNI kernel path was NOT run")
    if not emulated_cpu_lacks_vnni(tmp_path_factory.mktemp("cpuid")):
        pytest.skip("valgrind's virtual CPU reports AVX-512 or VNNI here: the AVX2-without-VNNI path was NOT run")
    return ["valgrind", "-q", "--error-limit=no", "--log-file=/dev/null"]


def score(nighthawk, model, images, prefix=()):
    """`nighthawk score` of the images with `model`: (M_feat per image, or None if refused; stderr)."""
    run = subprocess.run([*prefix, str(nighthawk), "score", "--metric", "r2d2", "--model", str(model), "--json",
                          *map(str, images)], capture_output=True, text=True, timeout=900)
    if run.returncode != 0:
        return None, run.stderr
    return [json.loads(line)["m_feat"] for line in run.stdout.splitlines()], run.stderr


def assert_ranks_like_fp32(nighthawk, prefix):
    cases = reference_cases()
    values, stderr = score(nighthawk, "faster2d2-int8", [REFERENCE / c["image"] for c in cases], prefix)
    assert values is not None, f"the INT8 model was refused: {stderr}"
    rho = spearman(values, [c["faster2d2_WASF_N16"]["m_feat"] for c in cases])
    assert rho >= 0.98, f"Spearman {rho} between int8 and fp32 on {len(cases)} reference images"


def test_the_int8_model_ranks_the_references_like_fp32_on_this_cpu(nighthawk):
    assert_ranks_like_fp32(nighthawk, ())


def test_the_int8_model_ranks_the_references_like_fp32_on_avx2_without_vnni(nighthawk, avx2_without_vnni):
    assert_ranks_like_fp32(nighthawk, avx2_without_vnni)


def with_check_of_the_shipped_model(model: onnx.ModelProto) -> onnx.ModelProto:
    shipped = {p.key: p.value for p in onnx.load(str(INT8)).metadata_props}
    assert CHECK_KEY in shipped, f"{INT8} carries no {CHECK_KEY}: re-run quantize.py --keep"
    del model.metadata_props[:]
    entry = model.metadata_props.add()
    entry.key, entry.value = CHECK_KEY, shipped[CHECK_KEY]
    return model


def test_a_model_with_scrambled_weights_is_refused_at_load(nighthawk, tmp_path):
    model = onnx.load(str(INT8))
    rng = np.random.default_rng(7)
    scrambled = 0
    for tensor in model.graph.initializer:
        values = onnx.numpy_helper.to_array(tensor)
        # The quantised convolution weights: int8 tensors of rank 4.
        if values.dtype in (np.int8, np.uint8) and values.ndim == 4:
            tensor.CopyFrom(onnx.numpy_helper.from_array(rng.permutation(values.ravel()).reshape(values.shape),
                                                         tensor.name))
            scrambled += 1
    assert scrambled >= 4, "no int8 convolution weights found to scramble"
    damaged = tmp_path / "scrambled_int8.onnx"
    onnx.save(with_check_of_the_shipped_model(model), str(damaged))
    values, stderr = score(nighthawk, damaged, [REFERENCE / reference_cases()[0]["image"]])
    assert values is None, "a model with scrambled weights was accepted"
    for part in ("not accurate on this CPU", "check frame", "faster2d2", "avx2"):
        assert part in stderr, f"`{part}` missing from: {stderr}"


def test_the_shipped_model_without_its_check_metadata_is_refused(nighthawk, tmp_path):
    model = onnx.load(str(INT8))
    del model.metadata_props[:]
    models = tmp_path / "models"
    models.mkdir()
    onnx.save(model, str(models / INT8.name))
    run = subprocess.run([str(nighthawk), "score", "--metric", "r2d2", "--model", "faster2d2-int8", "--json",
                          str(REFERENCE / reference_cases()[0]["image"])], capture_output=True, text=True,
                         env={"NIGHTHAWK_MODELS": str(models), "PATH": "/usr/bin:/bin"}, timeout=120)
    assert run.returncode != 0 and CHECK_KEY in run.stderr, run.stderr


def test_a_saturating_u8s8_model_is_refused_on_avx2_without_vnni(nighthawk, avx2_without_vnni, tmp_path):
    """The failure the check exists for: U8S8 without reduce_range, the format the project
    shipped before, calibrated here on the reference images, is refused on the kernels that
    saturate it, and accepted on VNNI/AMX kernels, which do not (where this CPU has them)."""

    frames = [cv2.imread(str(REFERENCE / c["image"]), cv2.IMREAD_GRAYSCALE) for c in reference_cases()]
    fp32 = ROOT / "models" / "faster2d2_WASF_N16.onnx"
    u8s8 = tmp_path / "u8s8.onnx"
    trunk = [n.name for n in onnx.load(str(fp32)).graph.node if n.op_type == "Conv" and n.name != "heads"]
    quantize_static(str(fp32), str(u8s8), Frames(frames), quant_format=QuantFormat.QDQ, activation_type=QuantType.QUInt8,
                    weight_type=QuantType.QInt8, per_channel=True, op_types_to_quantize=["Conv"],
                    nodes_to_quantize=trunk)
    onnx.save(with_check_of_the_shipped_model(onnx.load(str(u8s8))), str(u8s8))
    image = [REFERENCE / reference_cases()[0]["image"]]
    values, stderr = score(nighthawk, u8s8, image, avx2_without_vnni)
    assert values is None, "the saturating U8S8 model was accepted on AVX2 without VNNI"
    assert "not accurate on this CPU" in stderr and "-avx512vnni" in stderr, stderr
    # On kernels that do not saturate the same model passes: saturation, not the model, is refused.
    flags = Path("/proc/cpuinfo").read_text().split()
    if {"avx512_vnni", "avx_vnni", "amx_int8"} & set(flags):
        values, stderr = score(nighthawk, u8s8, image)
        assert values is not None, f"refused on this CPU's VNNI/AMX kernels too: {stderr}"
