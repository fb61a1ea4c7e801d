"""ONNX export with fixed input shapes, onnxruntime checks and timing, int8 QOp-std quantisation.

tract 0.23 runs the f32 files; for int8 it runs real integer kernels only for QLinearConv and
QLinearMatMul graphs without com.microsoft ops ("QOp-std"; tract has no com.microsoft contrib
ops and runs QDQ graphs as fake quantisation in f32). The quantiser turns Gemm into
com.microsoft QGemm, so Gemm is first rewritten as MatMul + Add.
"""

from __future__ import annotations

import contextlib
import io
import logging
import statistics
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import helper, numpy_helper
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat,
                                      QuantType, quantize_static)

EXPORT_TOLERANCE = 1e-4  # max |ORT - PyTorch| accepted for an f32 export


class ExportError(RuntimeError):
    """An exported graph does not reproduce the PyTorch model or uses an unsupported op."""


def export_onnx(model: torch.nn.Module, example: torch.Tensor, path: Path, input_name: str,
                output_name: str) -> Path:
    """Export ``model`` at the fixed shape of ``example`` (dynamo exporter, then its optimiser)."""
    model.eval()
    # The exporter prints its progress and warns about torchvision; neither is actionable here.
    logging.getLogger("torch.onnx").setLevel(logging.ERROR)
    with torch.no_grad(), contextlib.redirect_stdout(io.StringIO()):
        prog = torch.onnx.export(model, (example,), dynamo=True, input_names=[input_name],
                                 output_names=[output_name], verbose=False)
        prog.optimize()
    prog.save(str(path))
    extra = list(path.parent.glob(path.name + ".data"))
    if extra:
        raise ExportError(f"{path}: the exporter wrote external data {extra}; expected one file")
    return path


def session(path: Path, threads: int = 1) -> ort.InferenceSession:
    """A CPU onnxruntime session with ``threads`` intra-op threads and no inter-op threads."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def ort_run(path: Path, x: np.ndarray, threads: int = 1) -> np.ndarray:
    """Run the single-input, single-output graph at ``path`` on ``x``."""
    sess = session(path, threads)
    return sess.run(None, {sess.get_inputs()[0].name: np.ascontiguousarray(x)})[0]


def check_against_torch(path: Path, model: torch.nn.Module, x: np.ndarray,
                        tol: float = EXPORT_TOLERANCE) -> float:
    """Max absolute difference between onnxruntime and PyTorch on ``x``; raises above ``tol``."""
    model.eval()
    with torch.no_grad():
        expected = model(torch.from_numpy(x)).numpy()
    got = ort_run(path, x)
    if got.shape != expected.shape:
        raise ExportError(f"{path}: output shape {got.shape}, PyTorch gives {expected.shape}")
    diff = float(np.max(np.abs(got - expected)))
    if not diff <= tol:
        raise ExportError(f"{path}: max |ORT - PyTorch| = {diff:.3g} exceeds {tol:g}")
    return diff


def ort_time_ms(path: Path, x: np.ndarray, runs: int = 50, threads: int = 1) -> float:
    """Median wall time of one ``session.run`` in ms, after 5 warm-up runs."""
    sess = session(path, threads)
    feed = {sess.get_inputs()[0].name: np.ascontiguousarray(x)}
    for _ in range(5):
        sess.run(None, feed)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        sess.run(None, feed)
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def io_signature(path: Path) -> dict:
    """Names, shapes and element types of a graph's (single) input and output."""
    model = onnx.load(str(path))

    def describe(value: onnx.ValueInfoProto) -> dict:
        t = value.type.tensor_type
        return {"name": value.name, "shape": [d.dim_value for d in t.shape.dim],
                "dtype": helper.tensor_dtype_to_np_dtype(t.elem_type).name}

    return {"input": describe(model.graph.input[0]), "output": describe(model.graph.output[0]),
            "opset": max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx"))}


def nonstandard_ops(model: onnx.ModelProto) -> list[str]:
    """``domain::op`` of every node outside the default ONNX domain (e.g. com.microsoft)."""
    return sorted({f"{n.domain}::{n.op_type}" for n in model.graph.node
                   if n.domain not in ("", "ai.onnx")})


def gemm_to_matmul_add(model: onnx.ModelProto) -> onnx.ModelProto:
    """Rewrite every ``Gemm(A, B, C)`` as ``MatMul(A, B') + C`` with ``B'`` pre-transposed.

    Only the form the exporter writes for ``nn.Linear`` is accepted: alpha = beta = 1, no
    transA, and B an initializer.
    """
    graph = model.graph
    inits = {t.name: t for t in graph.initializer}
    new_nodes = []
    for node in graph.node:
        if node.op_type != "Gemm":
            new_nodes.append(node)
            continue
        attrs = {a.name: helper.get_attribute_value(a) for a in node.attribute}
        if attrs.get("alpha", 1.0) != 1.0 or attrs.get("beta", 1.0) != 1.0 or attrs.get("transA", 0):
            raise ExportError(f"Gemm {node.name}: only alpha = beta = 1, transA = 0 is supported")
        a, b = node.input[0], node.input[1]
        if b not in inits:
            raise ExportError(f"Gemm {node.name}: weight {b} is not an initializer")
        weight = numpy_helper.to_array(inits[b])
        if attrs.get("transB", 0):
            weight = weight.T
        w_name = f"{b}_matmul"
        graph.initializer.append(numpy_helper.from_array(np.ascontiguousarray(weight), w_name))
        out = node.output[0]
        if len(node.input) > 2 and node.input[2]:
            mid = f"{out}_matmul"
            new_nodes.append(helper.make_node("MatMul", [a, w_name], [mid], name=f"{node.name}_matmul"))
            new_nodes.append(helper.make_node("Add", [mid, node.input[2]], [out], name=f"{node.name}_add"))
        else:
            new_nodes.append(helper.make_node("MatMul", [a, w_name], [out], name=f"{node.name}_matmul"))
    del graph.node[:]
    graph.node.extend(new_nodes)
    used = {i for n in graph.node for i in n.input}
    keep = [t for t in graph.initializer if t.name in used]
    del graph.initializer[:]
    graph.initializer.extend(keep)
    onnx.checker.check_model(model)
    return model


class _Batches(CalibrationDataReader):
    def __init__(self, input_name: str, batches: Iterable[np.ndarray]):
        self._it = iter({input_name: np.ascontiguousarray(b, dtype=np.float32)} for b in batches)

    def get_next(self) -> dict | None:
        return next(self._it, None)


# Conv and MatMul become QLinearConv / QLinearMatMul. Listing Relu folds each ReLU into the
# preceding op's output range and Reshape moves uint8 directly, so the encoder is one integer
# chain (one QuantizeLinear in, one DequantizeLinear out) instead of a dequantise-ReLU-quantise
# round trip after every layer; neither adds a non-standard op.
QOP_STD_OPS = ("Conv", "MatMul", "Relu", "Reshape")


def quantize_qop_std(f32_path: Path, out_path: Path, calibration: Iterable[np.ndarray],
                     op_types: tuple[str, ...] = QOP_STD_OPS) -> Path:
    """Static int8 quantisation in the tract-compatible QOperator form.

    Per-tensor (tract's per-channel int8 is slower than f32), uint8 activations, int8 weights,
    min-max calibration over ``calibration`` batches shaped like the graph input. Raises if the
    result contains com.microsoft (or any non-default-domain) ops.
    """
    model = gemm_to_matmul_add(onnx.load(str(f32_path)))
    staged = out_path.with_suffix(".matmul.onnx")
    onnx.save(model, str(staged))
    input_name = model.graph.input[0].name
    try:
        quantize_static(str(staged), str(out_path), _Batches(input_name, calibration),
                        quant_format=QuantFormat.QOperator, op_types_to_quantize=list(op_types),
                        per_channel=False, activation_type=QuantType.QUInt8,
                        weight_type=QuantType.QInt8, calibrate_method=CalibrationMethod.MinMax)
    finally:
        staged.unlink(missing_ok=True)
    bad = nonstandard_ops(onnx.load(str(out_path)))
    if bad:
        raise ExportError(f"{out_path}: non-standard ops {bad}; tract cannot run them")
    return out_path


def op_histogram(path: Path) -> dict[str, int]:
    """How many nodes of each op type the graph holds."""
    counts: dict[str, int] = {}
    for node in onnx.load(str(path)).graph.node:
        counts[node.op_type] = counts.get(node.op_type, 0) + 1
    return dict(sorted(counts.items()))
