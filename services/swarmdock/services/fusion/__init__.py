"""The fusion service: the tracking filter fusing the hue and network detections."""
