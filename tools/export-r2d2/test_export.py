"""Tests of the R2D2 ONNX exporter and of the committed models/ files.

The reference values (shared/reference/r2d2_expected.json) were computed independently of this project;
they are the arbiter of the architecture details (dilations, pooling, upsampling, heads).
"""

import json
import os
import subprocess
import sys

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import export  # noqa: E402

ROOT = export.ROOT
SHARED = os.path.normpath(os.path.join(ROOT, "..", "shared"))
REFERENCE = os.path.join(SHARED, "reference")
CHECKPOINTS = os.path.join(SHARED, "models", "r2d2")
MODELS = os.path.join(ROOT, "models")
NAMES = export.DEFAULT_CHECKPOINTS
TOL = 1e-4

MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)[:, None, None]
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)[:, None, None]

with open(os.path.join(REFERENCE, "r2d2_expected.json")) as f:
    EXPECTED = json.load(f)


def to_input(gray):
    """The reference's input convention: gray u8 -> RGB, /255, ImageNet mean/std, NCHW float32."""
    assert gray.dtype == np.uint8 and gray.ndim == 2
    rgb = np.repeat(gray[None].astype(np.float32) / 255.0, 3, axis=0)
    return ((rgb - MEAN) / STD)[None].astype(np.float32)


def load_image(rel):
    return np.asarray(Image.open(os.path.join(REFERENCE, rel)))


_sessions = {}


def session(path):
    if path not in _sessions:
        _sessions[path] = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    return _sessions[path]


def committed(name, desc=False):
    return os.path.join(MODELS, name + ("_desc" if desc else "") + ".onnx")


def run(path, x):
    s = session(path)
    return dict(zip([o.name for o in s.get_outputs()], s.run(None, {"image": x})))


# (a) the committed models against the independent reference values ------------------------------

@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("case", EXPECTED["cases"], ids=lambda c: os.path.basename(c["image"]))
def test_reference_values(case, name):
    gray = load_image(case["image"])
    assert gray.shape == (case["height"], case["width"])
    out = run(committed(name), to_input(gray))
    want = case[name]
    rep, rel = out["repeatability"], out["reliability"]
    assert list(rep.shape) == want["output_shape"]
    assert list(rel.shape) == want["output_shape"]
    mean_rep, mean_rel = float(rep.mean(dtype=np.float64)), float(rel.mean(dtype=np.float64))
    assert abs(mean_rep - want["mean_repeatability"]) <= TOL
    assert abs(mean_rel - want["mean_reliability"]) <= TOL
    assert abs(mean_rep * mean_rel ** 2 - want["m_feat"]) <= TOL


def test_every_reference_image_is_a_case():
    images = sorted(f for f in os.listdir(os.path.join(REFERENCE, "images")) if f.endswith(".png"))
    assert sorted(os.path.basename(c["image"]) for c in EXPECTED["cases"]) == images


@pytest.mark.parametrize("name", NAMES)
def test_dynamic_size_odd_input(name):
    """H and W are dynamic; faster2d2 gives 2*floor(H/2) x 2*floor(W/2), r2d2 the full size."""
    x = np.random.default_rng(1).standard_normal((1, 3, 37, 51)).astype(np.float32)
    out = run(committed(name, desc=True), x)
    h, w = (37, 51) if name.startswith("r2d2") else (36, 50)
    assert out["repeatability"].shape == (1, 1, h, w)
    assert out["reliability"].shape == (1, 1, h, w)
    assert out["descriptors"].shape == (1, 128, h, w)
    for v in out.values():
        assert np.isfinite(v).all()
    assert ((out["repeatability"] >= 0) & (out["repeatability"] <= 1)).all()
    assert ((out["reliability"] >= 0) & (out["reliability"] <= 1)).all()


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("desc", [False, True])
def test_model_interface(name, desc):
    model = onnx.load(committed(name, desc))
    onnx.checker.check_model(model, full_check=True)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17
    (inp,) = model.graph.input
    assert inp.name == "image" and inp.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
    dims = inp.type.tensor_type.shape.dim
    assert [d.dim_value for d in dims[:2]] == [1, 3]
    assert all(d.dim_param and not d.dim_value for d in dims[2:])
    want = ["repeatability", "reliability"] + (["descriptors"] if desc else [])
    assert [o.name for o in model.graph.output] == want
    props = {p.key: p.value for p in model.metadata_props}
    assert props["license"] == "CC BY-NC-SA 3.0"


# (b) re-exporting reproduces the committed files ------------------------------------------------

@pytest.fixture(scope="module")
def reexported(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("reexport")
    jobs = export.default_jobs(CHECKPOINTS, str(out_dir))
    for ckpt, out, desc in jobs:
        export.export(ckpt, out, desc)
    return out_dir


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("desc", [False, True])
def test_reexport_is_byte_identical(reexported, name, desc):
    fresh = os.path.join(reexported, os.path.basename(committed(name, desc)))
    with open(fresh, "rb") as a, open(committed(name, desc), "rb") as b:
        assert a.read() == b.read(), "models/ is stale: run tools/export-r2d2/export.py"


@pytest.mark.parametrize("name", NAMES)
def test_reexport_gives_same_outputs(reexported, name):
    x = to_input(load_image(EXPECTED["cases"][0]["image"]))
    fresh = run(os.path.join(reexported, name + ".onnx"), x)
    old = run(committed(name), x)
    for k in ("repeatability", "reliability"):
        np.testing.assert_array_equal(fresh[k], old[k])


def test_export_is_deterministic(tmp_path):
    ckpt = os.path.join(CHECKPOINTS, "r2d2_WASF_N16.pt")
    a, b = str(tmp_path / "a.onnx"), str(tmp_path / "b.onnx")
    export.export(ckpt, a)
    export.export(ckpt, b)
    assert open(a, "rb").read() == open(b, "rb").read()


def test_cli_single_export(tmp_path):
    out = tmp_path / "sub" / "f.onnx"
    ckpt = os.path.join(CHECKPOINTS, "faster2d2_WASF_N16.pt")
    assert export.main(["--checkpoint", ckpt, "--out", str(out), "--descriptors"]) == 0
    assert out.read_bytes() == open(committed("faster2d2_WASF_N16", True), "rb").read()


# (c) descriptor models ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_descriptor_model(name):
    x = to_input(load_image(EXPECTED["cases"][0]["image"]))
    plain = run(committed(name), x)
    desc = run(committed(name, desc=True), x)
    for k in ("repeatability", "reliability"):
        np.testing.assert_allclose(desc[k], plain[k], rtol=0, atol=1e-6)
    d = desc["descriptors"]
    assert d.shape == (1, 128) + plain["repeatability"].shape[2:]
    norms = np.sqrt((d.astype(np.float64) ** 2).sum(axis=1))
    np.testing.assert_allclose(norms, 1.0, rtol=0, atol=1e-5)


# (d) bad checkpoints give a clear error naming the path --------------------------------------------

def _bad_checkpoints(tmp_path):
    real = open(os.path.join(CHECKPOINTS, "r2d2_WASF_N16.pt"), "rb").read()
    cases = {
        "empty.pt": b"",
        "text.pt": b"this is not a checkpoint\n" * 10,
        "random.pt": np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes(),
        "cut_in_pickle.pt": real[:3000],
        "cut_in_storages.pt": real[:-1000],
        "zip.pt": b"PK\x03\x04" + b"\0" * 100,
    }
    paths = []
    for fname, data in cases.items():
        p = tmp_path / fname
        p.write_bytes(data)
        paths.append(str(p))
    return paths


def test_bad_checkpoint_errors(tmp_path):
    for path in _bad_checkpoints(tmp_path) + [str(tmp_path / "missing.pt")]:
        with pytest.raises(export.ExportError) as e:
            export.load_checkpoint(path)
        assert path in str(e.value)
    with pytest.raises(export.ExportError, match="not found"):
        export.load_checkpoint(str(tmp_path / "missing.pt"))
    with pytest.raises(export.ExportError, match="truncated"):
        export.load_checkpoint(str(tmp_path / "cut_in_storages.pt"))


def test_malicious_pickle_is_refused(tmp_path):
    """The unpickler resolves only the globals a weights checkpoint needs."""
    import pickle
    p = tmp_path / "evil.pt"
    with open(p, "wb") as f:
        for obj in (export.LEGACY_MAGIC, export.LEGACY_PROTOCOL, {"little_endian": True}):
            pickle.dump(obj, f, protocol=2)
        f.write(b"\x80\x02cos\nsystem\nX\x04\x00\x00\x00trueq\x00\x85R.")
    with pytest.raises(export.ExportError, match="os.system"):
        export.load_checkpoint(str(p))


def test_cli_error_is_one_clear_line(tmp_path, capsys):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"\x80\x02garbage" * 50)
    out = tmp_path / "x.onnx"
    # The real command line, once: exit status 1, one line naming the file, no traceback.
    r = subprocess.run([sys.executable, os.path.join(HERE, "export.py"), "--checkpoint", str(bad),
                        "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 1
    assert r.stderr.startswith("error: ") and str(bad) in r.stderr
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    # A missing file, in-process.
    missing = str(tmp_path / "missing.pt")
    assert export.main(["--checkpoint", missing, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err == f"error: {missing}: checkpoint not found\n"
    assert not out.exists()


def test_mismatched_state_dict_is_refused():
    net, state = export.load_checkpoint(os.path.join(CHECKPOINTS, "r2d2_WASF_N16.pt"))
    with pytest.raises(export.ExportError, match="does not match its architecture"):
        export.build_model("Fast_Quad_L2Net_ConfCFS()", state)  # ops indices shift after the pool
    with pytest.raises(export.ExportError, match="has shape"):
        export.build_model("Quad_L2Net_ConfCFS(mchan=2)", state)
    with pytest.raises(export.ExportError, match="does not use"):
        export.build_model(net, dict(state, extra=np.zeros(1, np.float32)))
    with pytest.raises(export.ExportError, match="unsupported architecture"):
        export.build_model("L2_Net()", state)
