#!/usr/bin/env python3
"""Export the R2D2 authors' PyTorch checkpoints to ONNX, without torch.

    python tools/export-r2d2/export.py                      # both checkpoints -> models/ (4 files)
    python tools/export-r2d2/export.py --checkpoint X.pt --out X.onnx [--descriptors]

The checkpoints (NAVER's r2d2_WASF_N16.pt and faster2d2_WASF_N16.pt) use PyTorch's legacy, pre-1.6
serialisation: pickles (magic number, protocol version, system info, the object, the list of storage
keys) followed by the raw storages. A restricted unpickler reads them into numpy arrays; it resolves
only the few globals such a checkpoint names, so loading one runs no code from the file.

The network is rebuilt from the architecture in the checkpoint's `net` string, following PatchNet's
construction rules in naver/r2d2 (nets/patchnet.py): strides are turned into dilations so the output
keeps the input resolution (Quad_L2Net_ConfCFS), or, for Fast_Quad_L2Net_ConfCFS, the third conv block
is followed by a 2x2 max-pool and the 128-d map is upsampled x2 bilinearly before the heads. BatchNorm
(affine=False, eps 1e-5) is folded into the preceding convolution.

Outputs: repeatability = s/(1+s) with s = softplus(sal(x^2)); reliability = softmax(clf(x^2))[1],
computed as sigmoid((w1-w0).x^2 + (b1-b0)), which is the same function; optional descriptors =
x / max(||x||_2, 1e-12) over channels (torch's F.normalize).

The ONNX file depends only on the checkpoint's contents: same checkpoint, byte-identical file.
"""

import argparse
import ast
import collections
import os
import pickle
import struct
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 17
BN_EPS = 1e-5
NORMALIZE_EPS = 1e-12
LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
LEGACY_PROTOCOL = 1001
PRODUCER = "nighthawk tools/export-r2d2"
PRODUCER_VERSION = "1"
LICENCE = (
    "Derived from the R2D2 pretrained weights (Revaud et al., NeurIPS 2019) published by NAVER; "
    "Creative Commons BY-NC-SA 3.0, non-commercial use only. See models/LICENSE."
)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEFAULT_CHECKPOINT_DIR = os.path.join(ROOT, "..", "shared", "models", "r2d2")
DEFAULT_OUT_DIR = os.path.join(ROOT, "models")
DEFAULT_CHECKPOINTS = ("r2d2_WASF_N16", "faster2d2_WASF_N16")


class ExportError(Exception):
    """A problem with a checkpoint or an export, with a message meant for a person."""


# ---------------------------------------------------------------------------------------------
# Reading the legacy checkpoint
# ---------------------------------------------------------------------------------------------

_STORAGE_DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


class _StorageType:
    def __init__(self, name):
        self.name = name
        self.dtype = np.dtype(_STORAGE_DTYPES[name]).newbyteorder("<")


class _Storage:
    """A storage whose data is filled in once the raw storages after the pickles are read."""

    def __init__(self, dtype, numel):
        self.dtype = dtype
        self.numel = numel
        self.data = None


class _StorageView:
    def __init__(self, root, offset, size):
        self.root, self.offset, self.size = root, offset, size


class _LazyTensor:
    def __init__(self, storage, offset, size, stride):
        self.storage, self.offset, self.size, self.stride = storage, offset, tuple(size), tuple(stride)

    def materialise(self):
        storage, offset = self.storage, self.offset
        if isinstance(storage, _StorageView):
            storage, offset = storage.root, storage.offset + offset
        flat = storage.data
        if flat is None:
            raise ExportError("a tensor refers to a storage that the file never provides")
        if not self.size:
            if offset >= flat.size:
                raise ExportError("a tensor lies outside its storage")
            return np.array(flat[offset])
        if any(n == 0 for n in self.size):
            return np.zeros(self.size, dtype=flat.dtype)
        last = offset + sum((n - 1) * s for n, s in zip(self.size, self.stride))
        if offset < 0 or last >= flat.size or any(s < 0 for s in self.stride):
            raise ExportError("a tensor lies outside its storage")
        view = np.lib.stride_tricks.as_strided(
            flat[offset:],
            shape=self.size,
            strides=[s * flat.itemsize for s in self.stride],
            writeable=False,
        )
        return np.ascontiguousarray(view)


def _rebuild_tensor(storage, storage_offset, size, stride, *_rest):
    return _LazyTensor(storage, storage_offset, size, stride)


def _rebuild_parameter(data, requires_grad=False, backward_hooks=None, *_rest):
    return data


class _CheckpointUnpickler(pickle.Unpickler):
    _GLOBALS = {
        ("collections", "OrderedDict"): collections.OrderedDict,
        ("collections", "defaultdict"): collections.defaultdict,
        ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor,
        ("torch._utils", "_rebuild_tensor"): _rebuild_tensor,
        ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
        ("torch.nn.parameter", "Parameter"): _rebuild_parameter,
    }
    for _builtins in ("__builtin__", "builtins"):
        for _name, _obj in (("list", list), ("dict", dict), ("tuple", tuple), ("set", set),
                            ("float", float), ("int", int)):
            _GLOBALS[(_builtins, _name)] = _obj

    def __init__(self, f, storages):
        super().__init__(f)
        self.storages = storages

    def find_class(self, module, name):
        if module == "torch" and name in _STORAGE_DTYPES:
            return _StorageType(name)
        try:
            return self._GLOBALS[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(f"refers to {module}.{name}, which a checkpoint of weights does not need")

    def persistent_load(self, pid):
        if not isinstance(pid, tuple) or not pid:
            raise pickle.UnpicklingError(f"unexpected persistent id {pid!r}")
        if pid[0] == "module":
            return pid[1]
        if pid[0] != "storage" or len(pid) != 6:
            raise pickle.UnpicklingError(f"unexpected persistent id {pid[0]!r}")
        _, storage_type, key, _location, numel, view = pid
        if not isinstance(storage_type, _StorageType):
            raise pickle.UnpicklingError("storage of an unknown type")
        if key not in self.storages:
            self.storages[key] = _Storage(storage_type.dtype, int(numel))
        root = self.storages[key]
        if view is not None:
            _view_key, offset, size = view
            return _StorageView(root, int(offset), int(size))
        return root


def _materialise(obj):
    if isinstance(obj, _LazyTensor):
        return obj.materialise()
    if isinstance(obj, dict):
        for k in list(obj):
            obj[k] = _materialise(obj[k])
        return obj
    if isinstance(obj, list):
        return [_materialise(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_materialise(v) for v in obj)
    return obj


def _read_legacy(f):
    try:
        magic = pickle.load(f)
    except Exception:
        raise ExportError("does not start with a pickle: not a legacy (pre-1.6) PyTorch checkpoint")
    if magic != LEGACY_MAGIC:
        raise ExportError("wrong magic number: not a legacy (pre-1.6) PyTorch checkpoint")
    protocol = pickle.load(f)
    if protocol != LEGACY_PROTOCOL:
        raise ExportError(f"unsupported serialisation protocol {protocol!r}")
    sys_info = pickle.load(f)
    if not isinstance(sys_info, dict) or not sys_info.get("little_endian", False):
        raise ExportError("big-endian or unknown system info; only little-endian checkpoints are supported")
    storages = {}
    obj = _CheckpointUnpickler(f, storages).load()
    keys = pickle.load(f)
    if not isinstance(keys, list):
        raise ExportError("the list of storage keys is missing")
    for key in keys:
        storage = storages.get(key)
        if storage is None:
            raise ExportError(f"storage {key!r} is listed but no tensor uses it")
        header = f.read(8)
        if len(header) != 8:
            raise ExportError("truncated: the file ends before all its storages")
        (numel,) = struct.unpack("<q", header)
        if numel != storage.numel:
            raise ExportError(f"storage {key!r} holds {numel} elements where {storage.numel} were announced")
        nbytes = numel * storage.dtype.itemsize
        raw = f.read(nbytes)
        if len(raw) != nbytes:
            raise ExportError("truncated: the file ends before all its storages")
        storage.data = np.frombuffer(raw, dtype=storage.dtype)
    return _materialise(obj)


def load_checkpoint(path):
    """Return (net, state_dict) of a legacy R2D2 checkpoint: the `net` string and {name: ndarray},
    names without any "module." prefix. Raises ExportError naming the path on any problem."""
    if not os.path.exists(path):
        raise ExportError(f"{path}: checkpoint not found")
    if not os.path.isfile(path):
        raise ExportError(f"{path}: not a file")
    try:
        with open(path, "rb") as f:
            if f.read(4) == b"PK\x03\x04":
                raise ExportError("a zip-format (PyTorch >= 1.6) checkpoint; only the legacy format is supported")
            f.seek(0)
            ckpt = _read_legacy(f)
    except ExportError as e:
        raise ExportError(f"{path}: {e}") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, KeyError, IndexError,
            AttributeError, struct.error, MemoryError, OverflowError) as e:
        raise ExportError(f"{path}: corrupt or not a PyTorch checkpoint ({type(e).__name__}: {e})") from None
    except OSError as e:
        raise ExportError(f"{path}: cannot read ({e.strerror or e})") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "net" not in ckpt:
        raise ExportError(f"{path}: not an R2D2 checkpoint (expected a dict with 'net' and 'state_dict')")
    state = collections.OrderedDict()
    for name, value in ckpt["state_dict"].items():
        if not isinstance(value, np.ndarray):
            raise ExportError(f"{path}: state_dict entry {name!r} is not a tensor")
        state[name[len("module."):] if name.startswith("module.") else name] = value
    return ckpt["net"], state


# ---------------------------------------------------------------------------------------------
# Architecture (PatchNet construction rules of naver/r2d2, nets/patchnet.py)
# ---------------------------------------------------------------------------------------------

_ARCHS = {
    "Quad_L2Net_ConfCFS": dict(dim=128, mchan=4, relu22=False),
    "Fast_Quad_L2Net_ConfCFS": dict(dim=128, mchan=4, relu22=False, downsample_factor=2),
}


def parse_net(net):
    """'Quad_L2Net_ConfCFS()' or 'Fast_Quad_L2Net_ConfCFS(dim=128)' -> (name, keyword arguments)."""
    try:
        call = ast.parse(net.strip(), mode="eval").body
        if not isinstance(call, ast.Call) or not isinstance(call.func, ast.Name) or call.args:
            raise ValueError
        kwargs = {kw.arg: ast.literal_eval(kw.value) for kw in call.keywords}
    except (SyntaxError, ValueError):
        raise ExportError(f"cannot parse the architecture {net!r}")
    name = call.func.id
    if name not in _ARCHS:
        raise ExportError(f"unsupported architecture {name} (supported: {', '.join(sorted(_ARCHS))})")
    params = dict(_ARCHS[name])
    unknown = set(kwargs) - set(params)
    if unknown:
        raise ExportError(f"unsupported arguments {sorted(unknown)} in {net!r}")
    params.update(kwargs)
    return name, params


def layer_plan(name, params):
    """The ops list of the network, as PatchNet builds it: dicts with kind conv/bn/relu/maxpool/upsample,
    in the same order (and so with the same indices) as the module's `ops`."""
    mc, dim, relu22 = params["mchan"], params["dim"], params["relu22"]
    ops = []
    dilation = 1

    def add_conv(outd, k=3, stride=1, bn=True, relu=True, k_pool=1):
        nonlocal dilation
        d = dilation
        ops.append(dict(kind="conv", k=k, dilation=d, pad=((k - 1) * d) // 2, out=outd))
        dilation *= stride  # dilated=True: the stride becomes the dilation of the following layers
        if bn:
            ops.append(dict(kind="bn"))
        if relu:
            ops.append(dict(kind="relu"))
        if k_pool > 1:
            ops.append(dict(kind="maxpool", k=k_pool))

    if name == "Quad_L2Net_ConfCFS":
        add_conv(8 * mc)
        add_conv(8 * mc)
        add_conv(16 * mc, stride=2)
        add_conv(16 * mc)
        add_conv(32 * mc, stride=2)
        add_conv(32 * mc)
    else:
        f = params["downsample_factor"]
        add_conv(8 * mc)
        add_conv(8 * mc)
        add_conv(16 * mc, k_pool=f)
        add_conv(16 * mc)
        add_conv(32 * mc, stride=2)
        add_conv(32 * mc)
    add_conv(32 * mc, k=2, stride=2, relu=relu22)
    add_conv(32 * mc, k=2, stride=2, relu=relu22)
    add_conv(dim, k=2, stride=2, bn=False, relu=False)
    if name == "Fast_Quad_L2Net_ConfCFS":
        ops.append(dict(kind="upsample", scale=params["downsample_factor"]))
    return ops


def _take(state, used, key, shape, path_hint):
    if key not in state:
        raise ExportError(f"{path_hint}: state_dict has no {key!r}; the checkpoint does not match its architecture")
    value = state[key]
    if tuple(value.shape) != tuple(shape):
        raise ExportError(f"{path_hint}: {key!r} has shape {tuple(value.shape)}, expected {tuple(shape)}")
    used.add(key)
    return value.astype(np.float64)


def build_model(net, state, descriptors=False, source="checkpoint"):
    """The ONNX model of checkpoint (net, state)."""
    name, params = parse_net(net)
    plan = layer_plan(name, params)
    used = set()
    initializers = []
    nodes = []

    def const(tname, array):
        initializers.append(numpy_helper.from_array(np.ascontiguousarray(array, dtype=np.float32), tname))
        return tname

    x = "image"
    chan = 3
    conv_no = 0
    i = 0
    while i < len(plan):
        op = plan[i]
        kind = op["kind"]
        if kind == "conv":
            k, out, conv_index = op["k"], op["out"], i
            w = _take(state, used, f"ops.{i}.weight", (out, chan, k, k), source)
            b = _take(state, used, f"ops.{i}.bias", (out,), source)
            folded = ""
            if i + 1 < len(plan) and plan[i + 1]["kind"] == "bn":
                mean = _take(state, used, f"ops.{i + 1}.running_mean", (out,), source)
                var = _take(state, used, f"ops.{i + 1}.running_var", (out,), source)
                used.add(f"ops.{i + 1}.num_batches_tracked")
                for affine in ("weight", "bias"):
                    if f"ops.{i + 1}.{affine}" in state:
                        raise ExportError(f"{source}: BatchNorm ops.{i + 1} is affine; expected affine=False")
                scale = 1.0 / np.sqrt(var + BN_EPS)
                w = w * scale[:, None, None, None]
                b = (b - mean) * scale
                folded = f" + BatchNorm ops.{i + 1} folded"
                i += 1
            y = f"conv{conv_no}"
            nodes.append(helper.make_node(
                "Conv", [x, const(f"{y}.weight", w), const(f"{y}.bias", b)], [y], name=y,
                kernel_shape=[k, k], dilations=[op["dilation"]] * 2, pads=[op["pad"]] * 4, strides=[1, 1],
                doc_string=f"ops.{conv_index}{folded}"))
            x, chan = y, out
            conv_no += 1
        elif kind == "bn":
            raise ExportError(f"{source}: BatchNorm ops.{i} does not follow a convolution")
        elif kind == "relu":
            y = f"relu{conv_no - 1}"
            nodes.append(helper.make_node("Relu", [x], [y], name=y))
            x = y
        elif kind == "maxpool":
            y = "maxpool"
            nodes.append(helper.make_node("MaxPool", [x], [y], name=y, kernel_shape=[op["k"]] * 2,
                                          strides=[op["k"]] * 2))
            x = y
        elif kind == "upsample":
            # torch Upsample(scale_factor, 'bilinear', align_corners=False) == Resize linear, pytorch_half_pixel.
            s = float(op["scale"])
            y = "upsample"
            nodes.append(helper.make_node(
                "Resize", [x, "", const("upsample.scales", np.array([1, 1, s, s]))], [y], name=y,
                mode="linear", coordinate_transformation_mode="pytorch_half_pixel"))
            x = y
        i += 1

    dim = params["dim"]
    clf_w = _take(state, used, "clf.weight", (2, dim, 1, 1), source)
    clf_b = _take(state, used, "clf.bias", (2,), source)
    sal_w = _take(state, used, "sal.weight", (1, dim, 1, 1), source)
    sal_b = _take(state, used, "sal.bias", (1,), source)
    leftover = sorted(set(state) - used)
    if leftover:
        raise ExportError(f"{source}: state_dict has entries the architecture does not use: {leftover}")

    # One 1x1 conv on x^2 gives both head logits: channel 0 = sal, channel 1 = clf[1] - clf[0]
    # (softmax over 2 channels, channel 1 == sigmoid of the difference).
    head_w = np.concatenate([sal_w, clf_w[1:2] - clf_w[0:1]], axis=0)
    head_b = np.concatenate([sal_b, clf_b[1:2] - clf_b[0:1]])
    nodes += [
        helper.make_node("Mul", [x, x], ["x_squared"], name="square"),
        helper.make_node("Conv", ["x_squared", const("heads.weight", head_w), const("heads.bias", head_b)],
                         ["head_logits"], name="heads", kernel_shape=[1, 1],
                         doc_string="sal and clf[1]-clf[0] as one 1x1 conv"),
        helper.make_node("Split", ["head_logits", const_int64(initializers, "heads.split", [1, 1])],
                         ["sal_logit", "clf_logit"], name="split_heads", axis=1),
        helper.make_node("Softplus", ["sal_logit"], ["sal_softplus"], name="softplus"),
        helper.make_node("Add", ["sal_softplus", const("one", np.array(1.0))], ["sal_softplus_1"], name="add_one"),
        helper.make_node("Div", ["sal_softplus", "sal_softplus_1"], ["repeatability"], name="repeatability"),
        helper.make_node("Sigmoid", ["clf_logit"], ["reliability"], name="reliability"),
    ]
    out_h, out_w = ("H", "W") if name == "Quad_L2Net_ConfCFS" else ("H_out", "W_out")
    outputs = [
        helper.make_tensor_value_info("repeatability", TensorProto.FLOAT, [1, 1, out_h, out_w]),
        helper.make_tensor_value_info("reliability", TensorProto.FLOAT, [1, 1, out_h, out_w]),
    ]
    if descriptors:
        nodes += [
            helper.make_node("ReduceL2", [x], ["desc_norm"], name="desc_norm", axes=[1], keepdims=1),
            helper.make_node("Max", ["desc_norm", const("normalize_eps", np.array(NORMALIZE_EPS))],
                             ["desc_norm_eps"], name="desc_norm_eps"),
            helper.make_node("Div", [x, "desc_norm_eps"], ["descriptors"], name="descriptors"),
        ]
        outputs.append(helper.make_tensor_value_info("descriptors", TensorProto.FLOAT, [1, dim, out_h, out_w]))

    graph = helper.make_graph(
        nodes, name,
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, "H", "W"])],
        outputs, initializer=initializers,
        doc_string=("R2D2 " + name + ". Input: RGB /255, ImageNet mean/std normalised, NCHW float32. "
                    "Outputs: repeatability, reliability" + (", descriptors (L2-normalised)" if descriptors else "")
                    + ("; output size 2*floor(H/2) x 2*floor(W/2)" if name != "Quad_L2Net_ConfCFS" else "")))
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name=PRODUCER, producer_version=PRODUCER_VERSION,
                              doc_string=LICENCE)
    model.ir_version = 8  # the IR of opset 17: readable by older runtimes too
    helper.set_model_props(model, {"license": "CC BY-NC-SA 3.0", "source": os.path.basename(source),
                                   "architecture": net})
    onnx.checker.check_model(model, full_check=True)
    return model


def const_int64(initializers, tname, values):
    initializers.append(numpy_helper.from_array(np.array(values, dtype=np.int64), tname))
    return tname


def export(checkpoint, out, descriptors=False):
    net, state = load_checkpoint(checkpoint)
    model = build_model(net, state, descriptors=descriptors, source=checkpoint)
    data = model.SerializeToString(deterministic=True)
    tmp = out + ".tmp"
    try:
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, out)
    except OSError as e:
        raise ExportError(f"{out}: cannot write ({e.strerror or e})") from None
    return out


def default_jobs(checkpoint_dir=DEFAULT_CHECKPOINT_DIR, out_dir=DEFAULT_OUT_DIR):
    """(checkpoint, out, descriptors) of the default export: both checkpoints, with and without descriptors."""
    jobs = []
    for stem in DEFAULT_CHECKPOINTS:
        ckpt = os.path.join(checkpoint_dir, stem + ".pt")
        jobs.append((ckpt, os.path.join(out_dir, stem + ".onnx"), False))
        jobs.append((ckpt, os.path.join(out_dir, stem + "_desc.onnx"), True))
    return jobs


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", help="legacy PyTorch R2D2 checkpoint (.pt)")
    p.add_argument("--out", help="ONNX file to write")
    p.add_argument("--descriptors", action="store_true", help="also output the L2-normalised 128-d descriptors")
    args = p.parse_args(argv)
    if (args.checkpoint is None) != (args.out is None):
        p.error("--checkpoint and --out go together (or give neither to export both default checkpoints)")
    if args.checkpoint is None:
        if args.descriptors:
            p.error("--descriptors needs --checkpoint and --out (the default export writes both variants)")
        jobs = default_jobs()
    else:
        jobs = [(args.checkpoint, args.out, args.descriptors)]
    try:
        for ckpt, out, desc in jobs:
            export(ckpt, out, desc)
            print(f"{os.path.relpath(out)}: {os.path.getsize(out)} bytes from {os.path.relpath(ckpt)}")
    except ExportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
