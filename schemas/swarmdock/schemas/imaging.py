"""The image-coordinate convention of the wire contract, as code.

Cameras may be mounted sideways; detectors work on the raw (unrotated) frame because it is
cheaper, and convert coordinates to the world-upright normalised frame afterwards:
origin at the image centre, each axis in [-1, 1], (-1, -1) bottom-left, (1, 1) top-right.

``CW90``: the raw frame rotated 90 deg clockwise is upright (the raw left edge is the world's top).
"""

from __future__ import annotations

from swarmdock.schemas.messages import Mounting


def upright_size(width_px: int, height_px: int, mounting: Mounting) -> tuple[int, int]:
    """(width, height) of the upright image for a raw frame of the given size."""
    return (width_px, height_px) if mounting == Mounting.UPRIGHT else (height_px, width_px)


def raw_to_upright_px(
    u_px: float, v_px: float, width_px: int, height_px: int, mounting: Mounting
) -> tuple[float, float]:
    """Raw pixel (column u, row v; continuous, 0 at the left / top edge) to upright pixels."""
    if mounting == Mounting.UPRIGHT:
        return u_px, v_px
    if mounting == Mounting.CW90:
        return height_px - v_px, u_px
    return v_px, width_px - u_px  # CCW90


def upright_px_to_raw(
    x_px: float, y_px: float, width_px: int, height_px: int, mounting: Mounting
) -> tuple[float, float]:
    if mounting == Mounting.UPRIGHT:
        return x_px, y_px
    if mounting == Mounting.CW90:
        return y_px, height_px - x_px
    return width_px - y_px, x_px


def upright_px_to_norm(
    x_px: float, y_px: float, up_width_px: int, up_height_px: int
) -> tuple[float, float]:
    """Upright pixels to normalised coordinates (y up), clamped to [-1, 1]."""
    ex = 2.0 * x_px / up_width_px - 1.0
    ey = 1.0 - 2.0 * y_px / up_height_px
    return max(-1.0, min(1.0, ex)), max(-1.0, min(1.0, ey))


def norm_to_upright_px(
    ex: float, ey: float, up_width_px: int, up_height_px: int
) -> tuple[float, float]:
    """Normalised coordinates (y up) to upright pixels: the inverse of ``upright_px_to_norm``
    inside the frame (for drawing a detection over the upright image)."""
    return (ex + 1.0) * up_width_px / 2, (1.0 - ey) * up_height_px / 2


def raw_to_norm(
    u_px: float, v_px: float, width_px: int, height_px: int, mounting: Mounting
) -> tuple[float, float]:
    x, y = raw_to_upright_px(u_px, v_px, width_px, height_px, mounting)
    w, h = upright_size(width_px, height_px, mounting)
    return upright_px_to_norm(x, y, w, h)


Box = tuple[float, float, float, float]  # x_min, y_min, x_max, y_max


def raw_box_to_upright_px(box_px: Box, width_px: int, height_px: int, mounting: Mounting) -> Box:
    """A raw-frame box (raw frame ``width_px`` x ``height_px``) in upright pixels."""
    a = raw_to_upright_px(box_px[0], box_px[1], width_px, height_px, mounting)
    b = raw_to_upright_px(box_px[2], box_px[3], width_px, height_px, mounting)
    return min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1])


def upright_box_to_raw_px(box_px: Box, width_px: int, height_px: int, mounting: Mounting) -> Box:
    """An upright box in the pixels of the raw frame (``width_px`` x ``height_px``, raw)."""
    a = upright_px_to_raw(box_px[0], box_px[1], width_px, height_px, mounting)
    b = upright_px_to_raw(box_px[2], box_px[3], width_px, height_px, mounting)
    return min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1])


def raw_box_to_norm(
    box_px: tuple[float, float, float, float], width_px: int, height_px: int, mounting: Mounting
) -> tuple[float, float, float, float]:
    """Raw (x_min, y_min, x_max, y_max) pixels to normalised (x_min, y_min, x_max, y_max)."""
    x0, y0, x1, y1 = box_px
    a = raw_to_norm(x0, y0, width_px, height_px, mounting)
    b = raw_to_norm(x1, y1, width_px, height_px, mounting)
    return min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1])


def roi_raw_px(
    width_px: int, height_px: int, mounting: Mounting, drop_top_fraction: float
) -> tuple[int, int, int, int]:
    """The raw-frame rectangle (x0, y0, x1, y1) left after dropping the upper
    ``drop_top_fraction`` of the *upright* image (the paper's ROI: sky and far shore)."""
    if mounting == Mounting.UPRIGHT:
        return 0, int(round(height_px * drop_top_fraction)), width_px, height_px
    if mounting == Mounting.CW90:  # upright top = raw left
        return int(round(width_px * drop_top_fraction)), 0, width_px, height_px
    return (
        0,
        0,
        width_px - int(round(width_px * drop_top_fraction)),
        height_px,
    )  # upright top = raw right
