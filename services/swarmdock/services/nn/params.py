"""Facts of the nn core that tools need without the service: where the shipped model lives."""

from __future__ import annotations

from pathlib import Path

SHIPPED_MODEL = Path(__file__).resolve().parent / "models" / "amussel_det.onnx"
