"""Two verifiers as one ONNX file (``swarmdock.tools.verifier_pair``), with real onnxruntime on
real patches of rendered frames."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from swarmdock.schemas.messages import Mounting
from swarmdock.services.nn.detector import BoxVerifier, OnnxDetector, verifier_patch
from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER, SHIPPED_VERIFIER_SINGLE
from swarmdock.tools import dataset
from swarmdock.tools.verifier_pair import PairError, is_pair, members, pair


def _patches() -> np.ndarray:
    """Patches around the caps of rendered twin and lake frames and beside them (water,
    distractors): what a verifier is shown."""
    out = []
    frames = [(f, b, Mounting.CW90) for f, b, _q in dataset.generate(6, 7070, progress=False)]
    frames += [(f, b, Mounting.UPRIGHT)
               for f, b, _q in dataset.generate_lake(6, 7171, progress=False)]  # fmt: skip
    for frame, boxes, mounting in frames:
        for b in boxes:
            w = max(b.x_max - b.x_min, 4.0)
            for dx in (0.0, 3 * w):
                box = (b.x_min + dx, b.y_min, b.x_max + dx, b.y_max)
                out.append(verifier_patch(frame, box, mounting, size_px=40, context=2.5))
    assert len(out) >= 8
    return np.stack(out).astype(np.float32).transpose(0, 3, 1, 2) / 255.0


def _scores(model: onnx.ModelProto | Path, x: np.ndarray) -> np.ndarray:
    src = str(model) if isinstance(model, Path) else model.SerializeToString()
    return ort.InferenceSession(src, providers=["CPUExecutionProvider"]).run(None, {"patches": x})[
        0
    ]


def test_the_shipped_pair_scores_the_lower_of_its_members_and_pairs_again_the_same() -> None:
    x = _patches()
    shipped = onnx.load(str(SHIPPED_VERIFIER))
    meta = {p.key: p.value for p in shipped.metadata_props}
    assert is_pair(meta)
    a, b = members(shipped)
    got, sa, sb = _scores(SHIPPED_VERIFIER, x), _scores(a, x), _scores(b, x)
    assert np.array_equal(got, np.minimum(sa, sb))
    assert (sa < sb).any() and (sb < sa).any()  # each member is the stricter on some boxes
    again = pair(a, b, threshold=float(meta["score_threshold"]))
    assert np.array_equal(_scores(again, x), got)
    # each member carries its own metadata back, and the service reads the pair's
    assert {p.key: p.value for p in a.metadata_props}["trained_on"] == meta["a.trained_on"]
    assert BoxVerifier(SHIPPED_VERIFIER).score_threshold == float(meta["score_threshold"])
    # the first member as it was before stop 54 fine-tuned the pair is shipped alone too (for
    # the 384 px model), at its own threshold: the same training, without the fine-tune
    single = {p.key: p.value for p in onnx.load(str(SHIPPED_VERIFIER_SINGLE)).metadata_props}
    assert single["trained_on"] == meta["a.trained_on"] and "finetuned_on" not in single
    assert "behind the stop-54 soup" in meta["a.finetuned_on"]
    assert not np.array_equal(_scores(SHIPPED_VERIFIER_SINGLE, x), sa)
    assert BoxVerifier(SHIPPED_VERIFIER_SINGLE).score_threshold == 0.6


def test_a_pair_refuses_members_that_cut_their_patches_differently_or_a_pair(
    tmp_path: Path,
) -> None:
    a, b = members(onnx.load(str(SHIPPED_VERIFIER)))
    for p in b.metadata_props:
        if p.key == "context":
            p.value = "3.0"
    with pytest.raises(PairError, match=r"context '2\.5' / '3\.0'"):
        pair(a, b, threshold=0.5)
    with pytest.raises(PairError, match="a pair already"):
        pair(onnx.load(str(SHIPPED_VERIFIER)), a, threshold=0.5)
    with pytest.raises(PairError, match="not a verifier pair"):
        members(a)


def test_the_command_writes_a_pair_the_detector_runs(tmp_path: Path) -> None:
    """``python -m swarmdock.tools.verifier_pair`` on the shipped pair's members: the file it
    writes is a verifier the detector loads, at the threshold given; a file that is no ONNX
    model is refused with exit 2, naming it."""
    a, b = members(onnx.load(str(SHIPPED_VERIFIER)))
    pa, pb, out = tmp_path / "a.onnx", tmp_path / "b.onnx", tmp_path / "pair.onnx"
    onnx.save(a, str(pa))
    onnx.save(b, str(pb))
    cmd = [sys.executable, "-m", "swarmdock.tools.verifier_pair", str(pa), str(pb)]
    r = subprocess.run([*cmd, "--out", str(out), "--threshold", "0.5"],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "threshold 0.5" in r.stdout
    det = OnnxDetector(SHIPPED_MODEL, verifier=out)
    assert det.verifier is not None and det.verifier.score_threshold == 0.5
    x = _patches()
    assert np.array_equal(_scores(out, x), _scores(SHIPPED_VERIFIER, x))
    junk = tmp_path / "junk.onnx"
    junk.write_text("not a model")
    r = subprocess.run([*cmd[:-1], str(junk), "--out", str(out), "--threshold", "0.5"],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 2 and "junk.onnx: not a readable ONNX model" in r.stderr
