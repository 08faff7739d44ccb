"""``swarmdock finetune-nn``: the shipped network trained further on a camera's own labelled
frames (real torch, the real shipped model, real onnxruntime on rendered harbour frames)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import pytest
import torch

from swarmdock.schemas.messages import Mounting
from swarmdock.services.nn.config import NnSettings
from swarmdock.services.nn.detector import OnnxDetector
from swarmdock.services.nn.params import SHIPPED_MODEL_384, SHIPPED_VERIFIER, TRAINED_MODEL
from swarmdock.tools import dataset
from swarmdock.tools.calibrate import _print
from swarmdock.tools.train import YoloLayout, load_onnx

from .conftest import heavy, swarmdock_cli


def finetune_nn(*args: str) -> subprocess.CompletedProcess[str]:
    return swarmdock_cli("finetune-nn", *args, timeout_s=300)


@pytest.fixture(scope="module")
def harbour_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Ten frames of the harbour camera (which no detector trains on)."""
    root = tmp_path_factory.mktemp("harbour")
    assert dataset.entry(["--source", "harbour", "--out", str(root), "--count", "10", "--seed",
                          "464646", "--quiet"]) == 0  # fmt: skip
    return root


def test_the_trained_model_loads_back_from_its_onnx_file_as_the_network_it_was() -> None:
    """The export folds each batch norm into its convolution; loaded back, the network gives
    the ONNX file's outputs on a real frame's input."""
    net, meta = load_onnx(TRAINED_MODEL)
    assert meta["layout"] == "yolov8" and float(meta["width"]) > 0
    frame = next(f for f, boxes, _q in dataset.generate(20, 5150, progress=False)
                 if any(not b.difficult for b in boxes))  # fmt: skip
    x = OnnxDetector(TRAINED_MODEL, verifier=None).model_input(frame, Mounting.CW90)
    want = ort.InferenceSession(str(TRAINED_MODEL)).run(None, {"images": x})[0]
    with torch.no_grad():
        got = YoloLayout(net, x.shape[-1]).eval()(torch.from_numpy(x)).numpy()
    assert got.shape == want.shape
    assert np.abs(got - want).max() < 1e-3
    assert np.ptp(want[0, 4]) > 0.1  # a cap scores high somewhere: not a comparison of zeros


def test_the_shipped_weights_export_again_at_another_input_size(tmp_path: Path) -> None:
    """``train --from-onnx``: the same weights at another size; at the file's own size the
    outputs are the file's, at a smaller one the detector still finds a real cap, and the size
    it was trained at is kept in the metadata; the 384 px model shipped beside the default is
    the default's weights on that grid."""
    import onnx

    from swarmdock.tools.finetune import input_size
    from swarmdock.tools.train import reexport

    meta0 = {p.key: p.value for p in onnx.load(str(TRAINED_MODEL)).metadata_props}
    size0 = input_size(meta0)
    same, small = tmp_path / "same.onnx", tmp_path / "small.onnx"
    written = reexport(TRAINED_MODEL, same, size0)
    assert written["trained_at"] == meta0.get("trained_at", meta0["imgsz"])
    frame, boxes = next((f, b) for f, b, _q in dataset.generate(20, 5152, progress=False)
                        if any(not x.difficult for x in b))  # fmt: skip
    x = OnnxDetector(TRAINED_MODEL, verifier=None).model_input(frame, Mounting.CW90)
    want = ort.InferenceSession(str(TRAINED_MODEL)).run(None, {"images": x})[0]
    got = ort.InferenceSession(str(same)).run(None, {"images": x})[0]
    assert np.abs(got - want).max() < 1e-3

    r = subprocess.run(
        [sys.executable, "-m", "swarmdock.tools.train", "--from-onnx", str(TRAINED_MODEL),
         "--size", "256", "--out", str(small)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    det = OnnxDetector(small, verifier=None)
    assert (det.input_h, det.input_w) == (256, 256)
    assert {p.key: p.value for p in onnx.load(str(small)).metadata_props}["imgsz"] == "[256, 256]"
    found = det.detect(frame, Mounting.CW90)
    cap = next(b for b in boxes if not b.difficult)
    assert found is not None
    cx = (found.box_raw_px[0] + found.box_raw_px[2]) / 2
    assert cap.x_min - 3 <= cx <= cap.x_max + 3, (found, cap)
    det384 = OnnxDetector(SHIPPED_MODEL_384, verifier=None)
    assert (det384.input_h, det384.input_w) == (384, 384)
    meta384 = {p.key: p.value for p in onnx.load(str(SHIPPED_MODEL_384)).metadata_props}
    assert meta384["trained_at"] == meta0.get("trained_at", meta0["imgsz"])
    assert det384.detect(frame, Mounting.CW90) is not None
    # a size the grid cannot take, a file that is not a detector, and no --out (which would
    # have been the shipped float model): exit 2, said
    for args, said in (
        (["--size", "100", "--out", str(small)], "multiple of 32"),
        (["--from-onnx", str(SHIPPED_VERIFIER), "--out", str(small)], "not a detector"),
        ([], "--from-onnx needs --out"),
    ):
        argv = ["--from-onnx", str(TRAINED_MODEL), "--size", "320", *args]
        r = subprocess.run([sys.executable, "-m", "swarmdock.tools.train", *argv],
                           capture_output=True, text=True, timeout=120)  # fmt: skip
        assert r.returncode == 2 and said in r.stderr, r.stderr


def test_the_verifier_loads_back_from_its_onnx_file_as_the_networks_it_was() -> None:
    """The shipped verifier is a pair: its two members load back as networks whose lower score
    of real patches (a rendered frame's cap and its surroundings) is the ONNX file's."""
    from swarmdock.services.nn.detector import verifier_patch
    from swarmdock.tools.train import NotOurModel
    from swarmdock.tools.train_verifier import (
        CONTEXT,
        PATCH_PX,
        Scores,
        load_verifier,
        load_verifiers,
    )

    nets, threshold = load_verifiers(SHIPPED_VERIFIER)
    assert threshold is not None and 0 < threshold < 1  # the pair's own, to pair them again
    assert len(nets) == 2 and all(int(meta["patch_px"]) == PATCH_PX for _n, meta in nets)
    assert nets[0][1]["trained_on"] != nets[1][1]["trained_on"]
    with pytest.raises(NotOurModel, match="a verifier pair"):
        load_verifier(SHIPPED_VERIFIER)
    frame, boxes = next((f, b) for f, b, _q in dataset.generate(20, 5151, progress=False)
                        if any(not x.difficult for x in b))  # fmt: skip
    cap = next(b for b in boxes if not b.difficult)
    w = cap.x_max - cap.x_min
    patches = np.stack([
        verifier_patch(frame, (cap.x_min + dx, cap.y_min, cap.x_max + dx, cap.y_max),
                       Mounting.CW90, size_px=PATCH_PX, context=CONTEXT)
        for dx in (0.0, 3 * w, -3 * w, 6 * w)
    ]).astype(np.float32).transpose(0, 3, 1, 2) / 255.0  # fmt: skip
    want = ort.InferenceSession(str(SHIPPED_VERIFIER)).run(None, {"patches": patches})[0]
    with torch.no_grad():
        each = [Scores(net).eval()(torch.from_numpy(patches)).numpy() for net, _m in nets]
    assert np.abs(np.minimum(*each) - want).max() < 1e-4
    assert np.abs(each[0] - each[1]).max() > 1e-3  # two networks, not one twice
    assert np.ptp(want) > 0.1  # the cap and the water around it score apart


@heavy  # torch training, rendering and onnxruntime on both cores
def test_fine_tuning_writes_the_model_and_its_section_only_when_better_on_held_out_frames(
    harbour_set: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: Any
) -> None:
    def run(*extra: str) -> tuple[subprocess.CompletedProcess[str], dict[str, Any]]:
        r = finetune_nn(
            "--dataset", str(harbour_set), "--epochs", "1", "--repeat", "1", "--rehearsal", "1",
            "--threads", "1", "--workers", "1", "--holdout", "0.5", "--model-out",
            str(model_out), "--out", str(section), "--int8-frames", "2", "--verifier-epochs", "1",
            "--json", *extra,
        )  # fmt: skip
        assert r.returncode in (0, 1), r.stderr
        return r, json.loads(r.stdout)

    model_out, section = tmp_path / "mine.onnx", tmp_path / "nn.toml"
    float_model, verifier = tmp_path / "mine_float.onnx", tmp_path / "mine_verify.onnx"
    r, result = run()
    assert bool(result["written"]) == result["better_on_held_out"] == (r.returncode == 0)
    assert "10 frames" not in result["finetuned_on"] and "(5 frames)" in result["finetuned_on"]
    (row,) = result["sets"]
    for part in ("calibration", "held_out"):
        for who in ("default", "calibrated"):
            figures = row[f"{part}_{who}"]
            assert figures["frames"] == 5 and 0.0 <= figures["map50"] <= 1.0
    assert "7 samples" in r.stderr  # 5 frames x 1 + 1 + 1 rehearsal
    monkeypatch.setenv("COLUMNS", "200")
    _print("finetune-nn", "services.nn", result)  # the table without --json: mAP beside
    held = row["held_out_calibrated"]
    assert (
        f"{held['success_rate']:.1%} / {held['false_positive_rate']:.1%} / {held['map50']:.3f}"
        in capsys.readouterr().out
    )
    if r.returncode == 1:
        assert not model_out.exists() and not section.exists()
        assert "nothing better" in r.stderr
        r, result = run("--force")  # written anyway; the exit code still says it is not better
        assert r.returncode == 1 and "written anyway" in r.stderr
    assert result["written"] == [str(model_out), str(float_model), str(verifier)]
    for path in (model_out, float_model):  # both run in the service's detector
        assert OnnxDetector(path, verifier=verifier).own_threshold > 0
        assert "x1, 1 epochs" in meta_of(path)["finetuned_on"]
    assert meta_of(verifier)["detector"] == "finetuned.onnx"  # mined behind the float one
    assert "the verifier fine-tuned on" in r.stderr
    assert "int8" in meta_of(model_out)["quantization"]
    assert "quantization" not in meta_of(float_model)
    nn = tomllib.loads(section.read_text())["services"]["nn"]
    assert Path(nn["model_path"]) == model_out.resolve()
    settings = NnSettings(**nn)  # what the service reads
    assert Path(settings.model_path) == model_out.resolve()
    assert Path(str(settings.verifier_path)) == verifier.resolve()


@heavy  # torch training and onnxruntime
def test_a_verifier_with_nothing_to_tell_apart_is_kept_as_it_is(
    harbour_set: Path, tmp_path: Path
) -> None:
    """Frames labelled empty (every cap's box deleted) and no rehearsal: the verifier's patches
    hold no caps, so it is kept, said so, and the section names the one the model runs with."""
    import shutil
    import xml.etree.ElementTree as ET

    empty = tmp_path / "empty"
    shutil.copytree(harbour_set, empty)
    for xml in (empty / "Annotations").glob("*.xml"):
        tree = ET.parse(xml)
        for obj in tree.getroot().findall("object"):
            tree.getroot().remove(obj)
        tree.write(xml)
    model_out, section = tmp_path / "m.onnx", tmp_path / "nn.toml"
    r = finetune_nn(
        "--dataset", str(empty), "--epochs", "1", "--repeat", "1", "--rehearsal", "0",
        "--verifier-epochs", "1", "--float", "--threads", "1", "--force", "--model-out",
        str(model_out), "--out", str(section), "--json",
    )  # fmt: skip
    assert r.returncode in (0, 1), r.stderr
    assert "the verifier is kept as it is" in r.stderr
    result = json.loads(r.stdout)
    assert result["written"] == [str(model_out)]  # float: no int8 beside it; no verifier
    assert "verifier_path" not in tomllib.loads(section.read_text())["services"]["nn"]


@heavy  # torch training and onnxruntime
def test_epochs_0_keeps_the_detector_and_fine_tunes_its_verifier_alone(
    harbour_set: Path, tmp_path: Path
) -> None:
    """``--epochs 0``: the detector written is the --base, weight for weight; the verifier is
    mined behind it (its metadata names it) and trained further."""
    import onnx
    from onnx import numpy_helper

    model_out, section = tmp_path / "m.onnx", tmp_path / "nn.toml"
    r = finetune_nn(
        "--dataset", str(harbour_set), "--epochs", "0", "--rehearsal", "0", "--holdout", "0.5",
        "--verifier-epochs", "1", "--float", "--threads", "1", "--force", "--model-out",
        str(model_out), "--out", str(section), "--json",
    )  # fmt: skip
    assert r.returncode in (0, 1), r.stderr
    assert "samples" not in r.stderr and "the verifier fine-tuned on" in r.stderr
    verifier = tmp_path / "m_verify.onnx"
    assert json.loads(r.stdout)["written"] == [str(model_out), str(verifier)]
    kept, base = onnx.load(str(model_out)), onnx.load(str(TRAINED_MODEL))
    for a, b in zip(kept.graph.initializer, base.graph.initializer, strict=True):
        assert np.array_equal(numpy_helper.to_array(a), numpy_helper.to_array(b)), a.name
    assert meta_of(verifier)["detector"] == TRAINED_MODEL.name
    assert "the verifier alone behind amussel_det.onnx" in meta_of(verifier)["a.finetuned_on"]
    shipped = onnx.load(str(SHIPPED_VERIFIER)).graph.initializer
    tuned = onnx.load(str(verifier)).graph.initializer
    assert any(
        not np.array_equal(numpy_helper.to_array(a), numpy_helper.to_array(b))
        for a, b in zip(tuned, shipped, strict=True)
    )


def meta_of(path: Path) -> dict[str, str]:
    import onnx

    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--base", str(SHIPPED_VERIFIER)], "not a detector made by swarmdock.tools.train"),
        (["--verifier", str(TRAINED_MODEL)], "not a verifier made by"),
        (["--epochs", "-1"], "--epochs must be 0 or more"),
        (["--epochs", "0", "--verifier-epochs", "0"], "nothing to fine-tune"),
        (["--verifier-epochs", "-1"], "--verifier-epochs must be 0 or more"),
        (["--rehearsal", "-1"], "--rehearsal must be 0 or more"),
        (["--lr", "nan"], "--lr must be a positive number"),
    ],
)
def test_a_bad_base_model_or_argument_is_refused_in_one_line_with_exit_2(
    harbour_set: Path, tmp_path: Path, args: list[str], said: str
) -> None:
    r = finetune_nn("--dataset", str(harbour_set), "--model-out", str(tmp_path / "m.onnx"), *args)
    assert r.returncode == 2 and said in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "m.onnx").exists()
