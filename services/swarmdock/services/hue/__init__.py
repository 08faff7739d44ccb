"""The hue-thresholding (and legacy IR) aMussel detector service."""
