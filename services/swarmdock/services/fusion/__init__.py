"""The fusion service: the tracking filter fusing the hue and network detections."""

from swarmdock.services.fusion import _filterpy

_filterpy.install()  # before anything imports filterpy: no scipy.stats (~40 MiB) unless used
