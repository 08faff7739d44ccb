"""``swarmdock soup-nn``: real ONNX models averaged weight by weight, run by onnxruntime."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import helper, numpy_helper

from swarmdock.services.nn.params import TRAINED_MODEL
from swarmdock.tools.soup import soup


def _linear(
    path: Path,
    weight: np.ndarray,
    bias: np.ndarray,
    *,
    op: str = "Gemm",
    meta: dict[str, str] | None = None,
) -> Path:
    """A one-node model y = x W^T + b (or another op for a graph that differs)."""
    x = helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1, weight.shape[1]])
    y = helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1, weight.shape[0]])
    inits = [numpy_helper.from_array(weight, "W"), numpy_helper.from_array(bias, "b")]
    node = (
        helper.make_node("Gemm", ["x", "W", "b"], ["y"], transB=1)
        if op == "Gemm"
        else helper.make_node("Add", ["x", "b"], ["y"])
    )
    graph = helper.make_graph([node], "g", [x], [y], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, {"width": "1.0", **(meta or {})})
    onnx.save(model, str(path))
    return path


def _run(path: Path, x: np.ndarray) -> np.ndarray:
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return np.asarray(sess.run(None, {"x": x})[0])


def test_a_soup_is_the_mean_of_its_models_weights(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    ws = [rng.normal(size=(3, 4)).astype(np.float32) for _ in range(3)]
    bs = [rng.normal(size=3).astype(np.float32) for _ in range(3)]
    paths = [
        _linear(tmp_path / f"m{k}.onnx", w, b) for k, (w, b) in enumerate(zip(ws, bs, strict=True))
    ]
    out = tmp_path / "soup.onnx"
    done = subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", "soup-nn", *map(str, paths), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    x = rng.normal(size=(1, 4)).astype(np.float32)
    mean_w, mean_b = np.mean(ws, axis=0), np.mean(bs, axis=0)
    assert np.allclose(_run(out, x), x @ mean_w.T + mean_b, atol=1e-5)
    # a linear model's soup answers the mean of the models' answers
    assert np.allclose(_run(out, x), np.mean([_run(p, x) for p in paths], axis=0), atol=1e-5)
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert meta["width"] == "1.0" and meta["soup"] == "uniform soup of m0.onnx, m1.onnx, m2.onnx"


def test_metadata_that_differs_between_the_models_keeps_every_value(tmp_path: Path) -> None:
    w, b = np.ones((3, 4), np.float32), np.zeros(3, np.float32)
    paths = [
        _linear(tmp_path / f"m{k}.onnx", w, b, meta={"finetuned_on": f"lake, seed {k}"})
        for k in range(3)
    ]
    _linear(tmp_path / "m3.onnx", w, b, meta={"finetuned_on": "lake, seed 0", "extra": "x"})
    meta = {p.key: p.value for p in soup([*paths, tmp_path / "m3.onnx"]).metadata_props}
    assert meta["finetuned_on"] == "lake, seed 0 | lake, seed 1 | lake, seed 2 | lake, seed 0"
    assert meta["width"] == "1.0"  # the same in all: kept as it is
    assert meta["extra"] == " |  |  | x"  # a key only some models have: the others' are empty


def test_the_shipped_network_souped_with_itself_is_itself() -> None:
    model = soup([TRAINED_MODEL, TRAINED_MODEL])
    shipped = onnx.load(str(TRAINED_MODEL))
    for a, b in zip(model.graph.initializer, shipped.graph.initializer, strict=True):
        assert np.array_equal(numpy_helper.to_array(a), numpy_helper.to_array(b)), a.name


def test_models_that_are_not_one_graph_are_refused(tmp_path: Path) -> None:
    w, b = np.ones((3, 4), np.float32), np.zeros(3, np.float32)
    one = _linear(tmp_path / "one.onnx", w, b)
    other = _linear(tmp_path / "other.onnx", w, b, op="Add")
    wider = _linear(tmp_path / "wider.onnx", np.ones((3, 5), np.float32), b)
    junk = tmp_path / "junk.onnx"
    junk.write_text("not a model")
    for models, says in (
        ([one, other], "another graph"),
        ([one, wider], "shapes"),
        ([one, junk], "not an ONNX model"),
        ([one, tmp_path / "missing.onnx"], "no such file"),
        ([one], "two models or more"),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "swarmdock.tools", "soup-nn", *map(str, models),
             "--out", str(tmp_path / "x.onnx")],
            capture_output=True, text=True,
        )  # fmt: skip
        assert done.returncode == 2 and says in done.stderr, (says, done.stderr)
