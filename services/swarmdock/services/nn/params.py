"""Facts of the nn core that tools need without the service: where the shipped models live."""

from __future__ import annotations

from pathlib import Path

SHIPPED_MODEL = Path(__file__).resolve().parent / "models" / "amussel_det.onnx"
#: the second look at the detector's candidates (detector.BoxVerifier; its card: MODEL_CARD.md)
SHIPPED_VERIFIER = Path(__file__).resolve().parent / "models" / "amussel_verify.onnx"
