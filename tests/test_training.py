"""The training scripts run as the model card says, at a toy size (real torch, real rendering,
the exported files read back by the service's own detector)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx

from swarmdock.schemas.messages import Mounting
from swarmdock.services.nn.detector import OnnxDetector
from swarmdock.tools import dataset

from .conftest import heavy


def run(module: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", f"swarmdock.tools.{module}", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def meta_of(path: Path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


@heavy  # both training scripts: torch and rendering
def test_the_detector_and_its_verifier_train_and_export_as_the_service_reads_them(
    tmp_path: Path,
) -> None:
    det, ver = tmp_path / "det.onnx", tmp_path / "ver.onnx"
    r = run("train", "--out", str(det), "--twin-count", "4", "--lake-count", "4", "--epochs",
            "1", "--batch", "4", "--width", "0.5", "--workers", "1", "--threads", "1")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "epoch 1/1 loss" in r.stdout + r.stderr
    meta = meta_of(det)
    assert meta["width"] == "0.5" and meta["score_threshold"] == "0.5"
    assert "twin 4 + lake camera 4 frames" in meta["trained_on"]
    frame = next(f for f, _b, _q in dataset.generate(1, 6161, progress=False))
    net = OnnxDetector(det, verifier=None)
    x = net.model_input(frame, Mounting.CW90)
    assert x.shape == (1, 3, 288, 288) and np.isfinite(x).all()
    net.detect_all(frame, Mounting.CW90)  # runs; a toy model finds what it finds

    r = run("train_verifier", "--out", str(ver), "--twin-count", "6", "--lake-count", "6",
            "--epochs", "1", "--batch", "8", "--workers", "1", "--threads", "1")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "verifier epoch 1/1 loss" in r.stdout + r.stderr
    assert meta_of(ver)["patch_px"] == "40"
    # the shipped detector behind the new verifier, as the service runs them
    OnnxDetector(det, verifier=ver).detect_all(frame, Mounting.CW90)
