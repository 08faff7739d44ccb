"""Facts of the nn core that tools need without the service: where the shipped models live."""

from __future__ import annotations

from pathlib import Path

#: what ``swarmdock.tools.train`` writes, in float (and what the verifier was trained behind)
TRAINED_MODEL = Path(__file__).resolve().parent / "models" / "amussel_det.onnx"
#: what the service runs by default: the trained model quantised to int8 by
#: ``swarmdock.tools.quantize`` (twice as fast, the same in-domain figures: MODEL_CARD.md)
SHIPPED_MODEL = Path(__file__).resolve().parent / "models" / "amussel_det_int8.onnx"
#: the second look at the detector's candidates (detector.BoxVerifier; its card: MODEL_CARD.md):
#: since stop 50 a pair of verifiers (a box needs both, ``swarmdock.tools.verifier_pair``)
SHIPPED_VERIFIER = Path(__file__).resolve().parent / "models" / "amussel_verify.onnx"
#: the pair's first member alone as it was before stop 54 fine-tuned the pair (the stop-29
#: verifier): the one to run behind the 384 px model, where the in-domain rule scores it above
#: the pair (MODEL_CARD.md "The verifier pair")
SHIPPED_VERIFIER_SINGLE = Path(__file__).resolve().parent / "models" / "amussel_verify_single.onnx"
#: the same int8 weights at a 384 px input instead of 288 (stop 46, MODEL_CARD.md "The same
#: weights at 384 px"): better boxes on every set but one, 1.5x the time a frame; opt-in
#: (``model_path``, with ``verifier_path`` = :data:`SHIPPED_VERIFIER_SINGLE`) where the CPU
#: allows: as the default it took the on-board vehicle past its 0.6 cores at 30 frames/s
SHIPPED_MODEL_384 = Path(__file__).resolve().parent / "models" / "amussel_det_int8_384.onnx"
