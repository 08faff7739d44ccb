"""The neural-network aMussel detector service (onnxruntime, CPU)."""
