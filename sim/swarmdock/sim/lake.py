"""A second camera model for perception: physically based lake frames, every parameter random.

The camera twin (``render.py``) draws the simulator's world for the docking loop; this module
shares no code with it and exists to train and test detectors on imagery far from the twin's.
Each frame is a new random scene and camera:

* **camera**: world-upright landscape or portrait sensor, focal length, mast height, tilt, roll
  (a mount and the waves vary them), so the horizon lands anywhere or out of the frame;
* **water**: per-pixel ray-plane intersection; wave normals from tileable height fields at three
  scales (wind ripples to swell), attenuated with the pixel's footprint so far water is smooth;
  Schlick-Fresnel reflection of the sky (and shore) on those normals, a body colour (clear, green,
  brown), sun glitter as a specular lobe widened by the unresolved slopes, foam on rough water;
* **sky**: gradients for dawn, noon, dusk and overcast, clouds, haze, the sun's disc and halo;
  a shore with a tree line and structures at 30-600 m, fading into the haze;
* **objects**: the aMussel (dark neck, red to orange-red cap with wear, wet highlight, low to
  standing tall out of the water, partial submersion, its reflection), red / orange / yellow
  buoys, boats, red and brown debris, lily pads (green and reddish), floats; the aPad's own
  prongs at the bottom;
* **lens and sensor**: droplets, vignetting, flare, motion and focus blur, exposure, white
  balance and gamma drift, noise (JPEG is the caller's).

Boxes are upright pixels around the cap (the part above the water), with its distance.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[Any]  # float32 images and vectors (OpenCV's results are loosely typed)
U8 = NDArray[np.uint8]
_TEX = 256  # side of the tileable noise textures


@dataclass(frozen=True)
class LakeBox:
    """An aMussel cap in an upright frame: pixels, distance from the lens."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float
    distance_m: float


@dataclass(frozen=True)
class LakeCamera:
    width_px: int
    height_px: int
    focal_px: float
    mast_m: float
    tilt_rad: float  # looking down, positive
    roll_rad: float
    #: turned this far to the right of the world's +y (a video turns the camera in its scene;
    #: stills look along +y)
    yaw_rad: float = 0.0

    def basis(self) -> tuple[F32, F32, F32]:
        """World (x right, y forward, z up) vectors of the image's right, down and forward."""
        t, r = self.tilt_rad, self.roll_rad
        fwd = np.array([0.0, math.cos(t), -math.sin(t)], np.float32)
        down = np.array([0.0, -math.sin(t), -math.cos(t)], np.float32)
        right = np.array([1.0, 0.0, 0.0], np.float32)
        out = (
            (math.cos(r) * right + math.sin(r) * down).astype(np.float32),
            (-math.sin(r) * right + math.cos(r) * down).astype(np.float32),
            fwd,
        )
        if self.yaw_rad == 0.0:
            return out
        cy, sy = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        turn = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]], np.float32)
        right_t, down_t, fwd_t = (turn @ v for v in out)
        return right_t, down_t, fwd_t

    def project(self, pts: F32) -> tuple[F32, F32, F32]:
        """World points [N, 3] (lens at the origin) -> image x, y and depth."""
        right, down, fwd = self.basis()
        z = pts @ fwd
        zs = np.maximum(z, 1e-3)
        x = self.width_px / 2 + self.focal_px * (pts @ right) / zs
        y = self.height_px / 2 + self.focal_px * (pts @ down) / zs
        return x.astype(np.float32), y.astype(np.float32), z.astype(np.float32)

    def horizon_y_px(self) -> float:
        """Row of the horizon at the image centre (may lie outside the frame)."""
        return self.height_px / 2 - self.focal_px * math.tan(self.tilt_rad)


def _textures(rng: np.random.Generator) -> list[F32]:
    """Tileable height fields (unit std) with power falling with frequency, three bands."""
    out = []
    f = np.fft.fftfreq(_TEX)
    k = np.hypot(f[None, :], f[:, None])
    for lo, hi in ((0.004, 0.03), (0.02, 0.12), (0.08, 0.45)):
        spec = np.fft.fft2(rng.standard_normal((_TEX, _TEX)))
        band = ((k > lo) & (k < hi)) * np.exp(-k / hi)
        h = np.real(np.fft.ifft2(spec * band)).astype(np.float32)
        out.append(h / (h.std() + 1e-6))
    return out


_TEX_CACHE: dict[int, list[F32]] = {}


def _sample(tex: F32, u: F32, v: F32) -> F32:
    """Wrap-around bilinear lookup of a tileable texture at texel coordinates."""
    return np.asarray(
        cv2.remap(
            tex,
            u.astype(np.float32, copy=False),  # BORDER_WRAP tiles it: no modulo needed
            v.astype(np.float32, copy=False),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_WRAP,
        ),
        np.float32,
    )


def _col(rng: np.random.Generator, lo: tuple[float, ...], hi: tuple[float, ...]) -> F32:
    return rng.uniform(lo, hi).astype(np.float32)  # BGR in 0..1


def _hsv_bgr(h_deg: float, s: float, v: float) -> F32:
    px = np.array([[[h_deg / 2.0, s * 255.0, v * 255.0]]], np.float32).clip(0, [[[179, 255, 255]]])
    bgr = np.asarray(cv2.cvtColor(px.astype(np.uint8), cv2.COLOR_HSV2BGR), np.float32)
    out: F32 = bgr[0, 0] / 255.0
    return out


@dataclass
class _Look:
    sun_dir: F32
    sun_bgr: F32
    zenith: F32
    horizon: F32
    clouds: float
    cloud_bgr: F32
    water_body: F32
    visibility_m: float
    slope: float  # rms wave slope
    shore_m: float  # 0 = no shore in view
    shore_deg: F32  # tree-line height per azimuth bin (degrees)
    shore_bgr: F32


def _look(rng: np.random.Generator) -> _Look:
    mood = rng.choice(["noon", "clear", "dusk", "dawn", "overcast", "haze"])
    elev = {
        "noon": (35, 70),
        "clear": (12, 45),
        "dusk": (1, 10),
        "dawn": (1, 12),
        "overcast": (15, 60),
        "haze": (5, 40),
    }[str(mood)]
    e = math.radians(rng.uniform(*elev))
    a = rng.uniform(-math.pi, math.pi)  # sun azimuth from the camera's heading
    sun = np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)], np.float32)
    if mood in ("dusk", "dawn"):
        zen, hor = (
            _col(rng, (0.35, 0.2, 0.15), (0.7, 0.45, 0.4)),
            _col(rng, (0.3, 0.5, 0.75), (0.65, 0.8, 1.0)),
        )
        sun_bgr = _col(rng, (0.3, 0.6, 0.9), (0.6, 0.85, 1.0))
    elif mood == "overcast":
        g = rng.uniform(0.55, 0.9)
        zen = np.full(3, g, np.float32) * _col(rng, (0.95, 0.95, 0.9), (1.05, 1.0, 1.0))
        hor = np.clip(zen * rng.uniform(1.0, 1.2), 0, 1).astype(np.float32)
        sun_bgr = np.full(3, 0.9, np.float32)
    else:
        zen = _col(rng, (0.55, 0.3, 0.1), (0.95, 0.7, 0.5))
        hor = _col(rng, (0.75, 0.7, 0.6), (1.0, 0.97, 0.95))
        sun_bgr = _col(rng, (0.85, 0.95, 1.0), (1.0, 1.0, 1.0))
    clouds = {"overcast": 1.0, "haze": 0.3}.get(str(mood), float(rng.uniform(0.0, 0.8)))
    body = rng.choice(["blue", "green", "brown", "dark"])
    water = {
        "blue": ((0.25, 0.15, 0.02), (0.45, 0.3, 0.12)),
        "green": ((0.1, 0.18, 0.06), (0.25, 0.32, 0.18)),
        "brown": ((0.06, 0.12, 0.14), (0.16, 0.24, 0.3)),
        "dark": ((0.03, 0.04, 0.03), (0.1, 0.1, 0.08)),
    }[str(body)]
    shore_m = float(np.exp(rng.uniform(math.log(30), math.log(600)))) if rng.random() < 0.7 else 0.0
    bins = 256
    prof = np.cumsum(rng.normal(0, 1, bins)).astype(np.float32)
    prof = np.asarray(cv2.GaussianBlur(prof.reshape(1, -1), (0, 0), 3), np.float32).ravel()
    prof = (prof - prof.min()) / (np.ptp(prof) + 1e-6)
    tree_m = rng.uniform(4, 25)
    heights = tree_m * (0.4 + 0.6 * prof)
    for _ in range(int(rng.integers(0, 4))):  # buildings, sheds, towers
        c, w = int(rng.integers(0, bins)), int(rng.integers(1, 8))
        heights[c : c + w] = rng.uniform(3, 30)
    gap = rng.random() < 0.3  # open water on part of the horizon
    if gap:
        c = int(rng.integers(0, bins))
        heights[c : c + int(rng.integers(20, 120))] = 0
    shore_deg = np.degrees(np.arctan2(heights, max(shore_m, 1.0))).astype(np.float32)
    return _Look(
        sun_dir=sun,
        sun_bgr=sun_bgr,
        zenith=zen,
        horizon=hor,
        clouds=clouds,
        cloud_bgr=np.clip(hor * rng.uniform(0.8, 1.1), 0, 1).astype(np.float32),
        water_body=_col(rng, water[0], water[1]),
        visibility_m=float(np.exp(rng.uniform(math.log(150), math.log(5000))))
        if mood != "haze"
        else float(rng.uniform(60, 300)),
        slope=float(np.exp(rng.uniform(math.log(0.02), math.log(0.22)))),
        shore_m=shore_m,
        shore_deg=shore_deg,
        shore_bgr=_col(rng, (0.05, 0.1, 0.06), (0.22, 0.3, 0.25)),
    )


def _sky(look: _Look, d: F32, tex: list[F32], shore: bool = True) -> F32:
    """Radiance (BGR 0..1+) arriving along unit directions ``d`` [..., 3] from above."""
    elev = np.arcsin(np.clip(d[..., 2], -1, 1))
    az = np.arctan2(d[..., 0], d[..., 1])
    w = np.clip(elev / (math.pi / 2), 0, 1)[..., None] ** 0.45
    col = look.horizon * (1 - w) + look.zenith * w
    if look.clouds > 0:
        cu = az * (_TEX / math.pi) * 2
        cv = 40.0 / (np.maximum(elev, 0.0) + 0.08)
        c = _sample(tex[0], cu, cv) * 0.7 + _sample(tex[1], cu * 2, cv * 2) * 0.3
        cover = np.clip((c + 1.2 - 2.4 * (1 - look.clouds)) * 0.8, 0, 1)[..., None]
        col = (
            col * (1 - cover)
            + look.cloud_bgr * cover * (0.85 + 0.15 * np.clip(c, -1, 1))[..., None]
        )
    cosang = np.clip(d @ look.sun_dir, -1, 1)
    ang = np.arccos(cosang)
    sun_gain = 0.3 if look.clouds > 0.9 else 1.0
    col = col + look.sun_bgr * sun_gain * (
        2.5 * (ang < 0.012)[..., None] + 0.35 * np.exp(-ang / 0.15)[..., None]
    )
    if shore and look.shore_m > 0:
        bins = look.shore_deg.shape[0]
        idx = ((az / (2 * math.pi) + 0.5) * bins * 3).astype(np.int32) % bins
        top = np.radians(look.shore_deg[idx])
        hit = (elev < top) & (elev > -0.2)
        tree = look.shore_bgr * (0.7 + 0.3 * _sample(tex[2], az * 900, elev * 900)[..., None])
        fog = math.exp(-look.shore_m / look.visibility_m)
        tree = tree * fog + look.horizon * (1 - fog)
        col = np.where(hit[..., None], tree, col)
    return np.asarray(col, np.float32)


def _water(
    cam: LakeCamera,
    look: _Look,
    tex: list[F32],
    rng: np.random.Generator,
    scale: int,
    offset_m: tuple[float, float] = (0.0, 0.0),
) -> F32:
    """The background (sky, shore, water) at 1/``scale`` resolution, BGR float."""
    w, h = cam.width_px // scale, cam.height_px // scale
    f = cam.focal_px / scale
    u, v = np.meshgrid(
        np.arange(w, dtype=np.float32) + 0.5 - w / 2, np.arange(h, dtype=np.float32) + 0.5 - h / 2
    )
    right, down, fwd = cam.basis()
    d = u[..., None] / f * right + v[..., None] / f * down + fwd
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    img = _sky(look, d, tex)
    below = d[..., 2] < -1e-4
    if not below.any():
        return img
    dz = np.where(below, d[..., 2], -1e-4)
    t = cam.mast_m / -dz
    px, py = d[..., 0] * t, d[..., 1] * t
    dist = t
    px, py = px + offset_m[0], py + offset_m[1]  # the waves' travel (a video's frames)
    grazing = np.maximum(-dz, 0.01)
    footprint = dist / f / grazing  # metres of water per pixel along the view
    wind = rng.uniform(0, math.pi)
    cw, sw = math.cos(wind), math.sin(wind)
    wx, wy = px * cw - py * sw, px * sw + py * cw
    sx = np.zeros_like(px)
    sy = np.zeros_like(px)
    resolved = np.zeros_like(px)
    # wavelengths of the three bands in metres per texture tile: swell, chop, ripple
    for tile_m, k in zip((40.0, 6.0, 1.2), range(3), strict=True):
        tu, tv = wx * (_TEX / tile_m), wy * (_TEX / tile_m) * 0.6
        hgt = tex[k]
        gx = _sample(np.gradient(hgt, axis=1), tu, tv)
        gy = _sample(np.gradient(hgt, axis=0), tu, tv)
        texel_m = tile_m / _TEX
        keep = np.exp(-((footprint / (texel_m * 20)) ** 2))  # fade what the pixel cannot resolve
        amp = look.slope * (1.0, 0.8, 0.6)[k] / 1.2
        sx += amp * keep * gx
        sy += amp * keep * gy
        resolved += (amp * keep) ** 2
    unresolved = np.maximum(look.slope**2 * 1.5 - resolved, 1e-5)
    n = np.stack([-sx, -sy, np.ones_like(sx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    dn = np.sum(d * n, axis=-1, keepdims=True)
    r = d - 2 * dn * n
    r[..., 2] = np.abs(r[..., 2]) + 1e-3
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    refl = _sky(look, r, tex)
    cos_i = np.clip(-dn, 0, 1)
    fres = 0.02 + 0.98 * (1 - cos_i) ** 5
    sun_up = max(look.sun_dir[2], 0.05)
    body = (
        look.water_body
        * (0.5 + 0.8 * sun_up)
        * (0.8 + 0.4 * _sample(tex[1], px * 9, py * 9))[..., None]
    )
    water = fres * refl + (1 - fres) * body
    # sun glitter: the reflected ray within the slope spread of the sun's direction
    cosr = np.clip(r @ look.sun_dir, -1, 1)
    ang2 = (1 - cosr) * 2
    lobe = np.exp(-ang2 / (4 * unresolved + 4e-4)) / (1 + 40 * unresolved)
    sparkle = (_sample(tex[2], px * 60, py * 60) > 1.6).astype(np.float32)
    glint = lobe * (0.6 + 3 * sparkle * np.clip(footprint * 10, 0, 1) ** 0.5) * fres[..., 0] * 30
    water = water + look.sun_bgr * np.clip(glint, 0, 6)[..., None] * (look.clouds < 0.9)
    if look.slope > 0.12:  # whitecaps
        foam = np.clip((_sample(tex[1], px * 11, py * 11) - 2.2) * 2, 0, 1)[..., None]
        water = water * (1 - foam) + 0.9 * foam
    fog = np.exp(-dist / look.visibility_m)[..., None]
    water = water * fog + look.horizon * (1 - fog)
    img = np.where(below[..., None], water, img)
    return img.astype(np.float32)


def _circle_pts(cx: float, cy: float, z: float, r: float, n: int = 20) -> F32:
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), np.full(n, z)], axis=1).astype(
        np.float32
    )


def _poly(cam: LakeCamera, pts: F32, ss: int) -> NDArray[np.int32] | None:
    x, y, z = cam.project(pts)
    if np.any(z < 0.05):
        return None
    return np.stack([x * ss, y * ss], axis=1).round().astype(np.int32)


def _fill(img: F32, poly: NDArray[np.int32] | None, bgr: F32, alpha: float = 1.0) -> None:
    if poly is None:
        return
    hull = cv2.convexHull(poly)
    if alpha >= 1.0:
        cv2.fillConvexPoly(img, hull, bgr.tolist(), lineType=cv2.LINE_AA)
        return
    x, y, w, h = cv2.boundingRect(hull)
    x0, y0 = max(0, x), max(0, y)
    x1, y1 = min(img.shape[1], x + w), min(img.shape[0], y + h)
    if x1 <= x0 or y1 <= y0:
        return
    roi = img[y0:y1, x0:x1]
    layer = roi.copy()
    cv2.fillConvexPoly(layer, hull - np.array([x0, y0], np.int32), bgr.tolist(), cv2.LINE_AA)
    cv2.addWeighted(layer, alpha, roi, 1 - alpha, 0, dst=roi)


def _cylinder(
    img: F32,
    cam: LakeCamera,
    x: float,
    y: float,
    z0: float,
    z1: float,
    radius: float,
    side: F32,
    top: F32,
    ss: int,
    lit: float,
) -> NDArray[np.int32] | None:
    """A vertical cylinder from z0 to z1 (lens at height 0: z is relative), shaded sides."""
    bot = _circle_pts(x, y, z0, radius)
    tp = _circle_pts(x, y, z1, radius)
    p_all = _poly(cam, np.concatenate([bot, tp]), ss)
    if p_all is None:
        return None
    _fill(img, p_all, side)
    # the lit half of the side, a little brighter
    half = np.concatenate([bot[:10], tp[:10]]) if lit > 0 else np.concatenate([bot[10:], tp[10:]])
    _fill(img, _poly(cam, half, ss), np.clip(side * 1.25, 0, 1.5).astype(np.float32), 0.6)
    pt = _poly(cam, tp, ss)
    _fill(img, pt, top)
    return p_all


def _sphere(
    img: F32,
    cam: LakeCamera,
    x: float,
    y: float,
    zc: float,
    radius: float,
    colour: F32,
    ss: int,
    lit: float,
) -> None:
    """A ball floating with its centre at ``zc`` (lens at height 0): a round silhouette (cut
    at the waterline), darker towards the limb and the side away from the sun, with a
    highlight (``ball_share``: the shipped detector's camera drew every ball as a squat drum,
    the cap's own shape; the verifier's second member saw a quarter of the buoys round)."""
    px, py, depth = cam.project(np.array([[x, y, zc]], np.float32))
    if float(depth[0]) < 0.05:
        return
    r_px = cam.focal_px * radius / float(depth[0]) * ss
    cx, cy = float(px[0]) * ss, float(py[0]) * ss
    # the waterline's row at the ball: the projection of its rim on the water, straight below
    _, wy, _ = cam.project(np.array([[x, y, zc - 0.6 * radius]], np.float32))
    water_row = int(round(float(wy[0]) * ss + 0.3 * r_px))
    if r_px < 0.5 or cx + r_px < 0 or cx - r_px > img.shape[1] or cy - r_px > img.shape[0]:
        return
    x0, x1 = max(0, int(cx - r_px) - 1), min(img.shape[1], int(cx + r_px) + 2)
    y0, y1 = max(0, int(cy - r_px) - 1), min(img.shape[0], int(cy + r_px) + 2, water_row)
    if x1 <= x0 or y1 <= y0:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
    dx, dy = (xx + 0.5 - cx) / r_px, (yy + 0.5 - cy) / r_px
    rr = dx * dx + dy * dy
    cover = np.clip((1.0 - np.sqrt(rr)) * r_px + 0.5, 0.0, 1.0)  # antialiased edge
    nz = np.sqrt(np.clip(1.0 - rr, 0.0, 1.0))  # the surface normal towards the camera
    side = 1.0 if lit > 0 else -1.0
    shade = 0.55 + 0.45 * np.clip(0.6 * nz + 0.5 * side * dx - 0.45 * dy, 0.0, 1.0)
    spec = np.clip(1.0 - 6.0 * ((dx - 0.35 * side) ** 2 + (dy + 0.4) ** 2), 0.0, 1.0) ** 2
    ball = colour[None, None, :] * shade[..., None] + 0.5 * spec[..., None]
    roi = img[y0:y1, x0:x1]
    roi[:] = roi * (1.0 - cover[..., None]) + ball * cover[..., None]


def _add_objects(
    img: F32,
    cam: LakeCamera,
    look: _Look,
    rng: np.random.Generator,
    ss: int,
    n_caps: int,
    caps: Sequence[tuple[float, float]] = (),
    ball_share: float = 0.0,
    slabs: int = 0,
) -> list[LakeBox]:
    """Distractors and aMussels, far to near; returns the caps' boxes (upright px).

    ``slabs``: up to this many floating boards and pucks besides (0-``slabs``, a scene's draw):
    red-brown to orange flat cylinders of 12-35 cm radius (a cap's is 4.5-7.5) and 1.2-5 cm
    high, the look-alike the shipped network's card names (0: none and no draw for them, so
    every frame is the one it was before they existed).

    ``ball_share``: the share of buoys drawn as round balls; the rest of the first half are
    squat drums, the second half cans with poles (0: every one of that half a drum, as the
    shipped detector's training frames; the random draws are the same whatever the share).

    ``caps``: aMussels at given (distance m, bearing rad) besides the ``n_caps`` random ones; when
    given (a video), every object draws its looks from its own generator, so a scene stays the
    same from frame to frame whatever order the objects are drawn in."""
    items: list[tuple[float, str, float, float, np.random.Generator | None]] = []
    steady = bool(caps)

    def own() -> np.random.Generator | None:
        return np.random.default_rng(int(rng.integers(2**32))) if steady else None

    for d, bearing in caps:
        items.append((d, "cap", d, bearing, own()))
    # where the camera sees water: forward distances that project into the frame
    for _ in range(n_caps):
        d = float(np.exp(rng.uniform(math.log(0.4), math.log(15.0))))
        items.append((d, "cap", d, float(rng.uniform(-0.5, 0.5)), own()))
    for kind, count, lo, hi in (
        ("buoy", rng.integers(0, 3), 4.0, 80.0),
        ("debris", rng.integers(0, 4), 0.6, 14.0),
        ("lily", rng.integers(0, 12) * (rng.random() < 0.5), 0.6, 12.0),
        ("float", rng.integers(0, 3), 2.0, 30.0),
        ("boat", rng.integers(0, 2), 40.0, 300.0),
    ):
        for _ in range(int(count)):
            d = float(np.exp(rng.uniform(math.log(lo), math.log(hi))))
            items.append((d, kind, d, float(rng.uniform(-0.7, 0.7)), own()))
    for _ in range(int(rng.integers(0, slabs + 1)) if slabs else 0):
        d = float(np.exp(rng.uniform(math.log(0.8), math.log(14.0))))
        items.append((d, "slab", d, float(rng.uniform(-0.6, 0.6)), own()))
    items.sort(key=lambda it: -it[0])
    boxes = []
    lens_z = -cam.mast_m  # the water's height relative to the lens
    sun_side = float(look.sun_dir[0])
    light = 0.45 + 0.55 * max(float(look.sun_dir[2]), 0.1) ** 0.5
    if look.clouds > 0.9:
        light *= 0.8
    scene_rng = rng
    for dist, kind, fwd, bearing, item_rng in items:
        rng = item_rng or scene_rng
        x, y = fwd * math.sin(bearing), fwd * math.cos(bearing)
        if kind == "cap":
            neck_h = float(rng.choice([0.0, rng.uniform(0.0, 0.12)]))
            sub = float(rng.uniform(0, 0.4)) if neck_h == 0 else 0.0
            cap_r = float(rng.uniform(0.045, 0.075))
            # how high the cap stands out of the water (its segment above the neck, and the
            # buoyancy it surfaced with): half the caps low (0.2-0.8 diameters), half standing
            # tall (0.6-1.3 diameters), where their lit side is most of what the camera sees
            tall = rng.random() < 0.5
            cap_h = float(2 * cap_r * rng.uniform(0.6, 1.3) if tall else rng.uniform(0.025, 0.07))
            z_neck = lens_z + neck_h
            if neck_h > 0:
                neck = _col(rng, (0.02, 0.02, 0.02), (0.25, 0.25, 0.25)) * light
                _cylinder(
                    img,
                    cam,
                    x,
                    y,
                    lens_z,
                    z_neck,
                    cap_r * rng.uniform(0.8, 1.1),
                    neck,
                    neck * 1.1,
                    ss,
                    sun_side,
                )
            # crimson to orange-red plastic or tape
            hue = float(rng.choice([rng.uniform(-18, 4), rng.uniform(4, 16)]))
            base = _hsv_bgr(hue % 360, float(rng.uniform(0.6, 1.0)), float(rng.uniform(0.55, 1.0)))
            side = (base * light * rng.uniform(0.55, 0.85)).astype(np.float32)
            top = (base * light * rng.uniform(0.85, 1.15)).astype(np.float32)
            if rng.random() < 0.35:  # a wet, glossy top mirrors the sky: paler, greyer
                sky = look.zenith * 0.5 + look.horizon * 0.5
                top = (top * (1 - (g := rng.uniform(0.2, 0.7))) + sky * g).astype(np.float32)
            z_bot = z_neck - sub * cap_h
            # the reflection first: the cap mirrored in the water, dim and blurred by waves
            mirror = _poly(
                cam,
                np.concatenate(
                    [
                        _circle_pts(x, y, 2 * lens_z - z_bot, cap_r),
                        _circle_pts(x, y, 2 * lens_z - z_bot - cap_h * 1.4, cap_r),
                    ]
                ),
                ss,
            )
            _fill(img, mirror, side, float(rng.uniform(0.1, 0.45)) * (neck_h < 0.05))
            poly = _cylinder(
                img, cam, x, y, max(z_bot, lens_z), z_bot + cap_h, cap_r, side, top, ss, sun_side
            )
            if poly is None:
                continue
            # wear: dull blotches on the cap; a wet highlight on its top
            bx, by, bw, bh = cv2.boundingRect(poly)
            if bw > 6 * ss and rng.random() < 0.6:
                for _ in range(int(rng.integers(1, 4))):
                    c = (int(bx + rng.uniform(0, bw)), int(by + rng.uniform(0, bh)))
                    cv2.circle(
                        img,
                        c,
                        max(1, int(bw * rng.uniform(0.05, 0.2))),
                        (side * rng.uniform(0.5, 0.9) + 0.1 * rng.random()).tolist(),
                        -1,
                    )
            if bw > 4 * ss and rng.random() < 0.7:
                c = (int(bx + bw * rng.uniform(0.3, 0.7)), int(by + bh * rng.uniform(0.1, 0.4)))
                cv2.circle(
                    img,
                    c,
                    max(1, int(bw * rng.uniform(0.04, 0.12))),
                    (np.ones(3) * rng.uniform(0.8, 1.3)).tolist(),
                    -1,
                    cv2.LINE_AA,
                )
            # the label where the cap is drawn: OpenCV puts an integer vertex at its pixel's
            # centre, half a pixel (of the supersampled image) right of and below the point
            # in continuous coordinates, where the pixel spans [k, k + 1) (to stop 56 the
            # labels sat that 0.25 px up and left of the cap)
            x0, y0 = (poly[:, 0].min() + 0.5) / ss, (poly[:, 1].min() + 0.5) / ss
            x1, y1 = (poly[:, 0].max() + 0.5) / ss, (poly[:, 1].max() + 0.5) / ss
            if x1 > 0 and y1 > 0 and x0 < cam.width_px and y0 < cam.height_px:
                boxes.append(
                    LakeBox(
                        max(0.0, x0),
                        max(0.0, y0),
                        min(float(cam.width_px), x1),
                        min(float(cam.height_px), y1),
                        dist,
                    )
                )
        elif kind == "buoy":
            r = float(rng.uniform(0.12, 0.4))
            hue = float(rng.choice([0, 8, 15, 25, 45, 55])) + float(rng.uniform(-5, 5))
            colour = _hsv_bgr(hue % 360, float(rng.uniform(0.6, 1.0)), 0.9) * light
            u = rng.random()
            if u < ball_share:  # ball: a mooring buoy or float, round from every side
                _sphere(img, cam, x, y, lens_z + 0.6 * r, r, colour, ss, sun_side)
            elif u < 0.5:  # a squat drum
                _cylinder(
                    img, cam, x, y, lens_z, lens_z + 1.6 * r, r, colour, colour * 1.2, ss, sun_side
                )
            else:  # can with a pole
                _cylinder(
                    img,
                    cam,
                    x,
                    y,
                    lens_z,
                    lens_z + 2.2 * r,
                    r * 0.8,
                    colour,
                    colour * 1.1,
                    ss,
                    sun_side,
                )
                _cylinder(
                    img,
                    cam,
                    x,
                    y,
                    lens_z + 2.2 * r,
                    lens_z + 4 * r,
                    r * 0.08,
                    colour * 0.5,
                    colour * 0.5,
                    ss,
                    sun_side,
                )
        elif kind == "slab":  # a floating board or puck: wide, thin, red-brown to orange
            r = float(rng.uniform(0.12, 0.35))
            top = _hsv_bgr(
                float(rng.uniform(-12, 32)) % 360,
                float(rng.uniform(0.45, 0.95)),
                float(rng.uniform(0.3, 0.85)),
            )
            height = float(rng.uniform(0.012, 0.05))
            _cylinder(
                img,
                cam,
                x,
                y,
                lens_z,
                lens_z + height,
                r,
                top * 0.7 * light,
                top * light,
                ss,
                sun_side,
            )
        elif kind == "boat":
            ln, hgt = float(rng.uniform(3, 10)), float(rng.uniform(0.5, 2))
            hull = (
                _col(rng, (0.5, 0.5, 0.5), (1, 1, 1))
                if rng.random() < 0.6
                else _hsv_bgr(float(rng.uniform(0, 20)), 0.8, 0.7)
            )
            pts = np.array(
                [
                    [x - ln / 2, y, lens_z],
                    [x + ln / 2, y, lens_z],
                    [x + ln / 2, y, lens_z + hgt],
                    [x - ln / 2, y, lens_z + hgt],
                ],
                np.float32,
            )
            _fill(img, _poly(cam, pts, ss), (hull * light).astype(np.float32))
        else:  # flat things on the water
            if kind == "debris":
                r = float(rng.uniform(0.04, 0.25))
                colour = (
                    _hsv_bgr(
                        float(rng.choice([rng.uniform(-10, 20), rng.uniform(20, 40)])) % 360,
                        float(rng.uniform(0.4, 0.95)),
                        float(rng.uniform(0.3, 0.85)),
                    )
                    * light
                )
            elif kind == "lily":
                r = float(rng.uniform(0.08, 0.3))
                h = float(rng.choice([rng.uniform(70, 130), rng.uniform(-15, 20)], p=[0.8, 0.2]))
                colour = (
                    _hsv_bgr(h % 360, float(rng.uniform(0.3, 0.7)), float(rng.uniform(0.2, 0.55)))
                    * light
                )
            else:
                r = float(rng.uniform(0.04, 0.12))
                colour = _col(rng, (0.6, 0.75, 0.75), (1, 1, 1)) * light
            squash = float(rng.uniform(0.5, 1.0))
            a = np.linspace(0, 2 * math.pi, 24, endpoint=False)
            wob = 1 + 0.15 * rng.standard_normal(24) * (kind == "debris")
            pts = np.stack(
                [
                    x + r * wob * np.cos(a),
                    y + r * squash * wob * np.sin(a),
                    np.full(24, lens_z + 0.005),
                ],
                axis=1,
            ).astype(np.float32)
            _fill(img, _poly(cam, pts, ss), colour.astype(np.float32))
    return boxes


def _prongs(img: F32, rng: np.random.Generator, ss: int) -> None:
    """The aPad's own dock prongs / frame rising from the bottom edge."""
    h, w = img.shape[:2]
    n = int(rng.choice([0, 1, 2, 3], p=[0.45, 0.15, 0.2, 0.2]))
    metal = _col(rng, (0.45, 0.45, 0.45), (0.85, 0.85, 0.9))
    top_y = h * rng.uniform(0.55, 0.85)
    for i in range(n):
        xb = w * (0.5 + (i - (n - 1) / 2) * rng.uniform(0.2, 0.35))
        xt = xb + (w / 2 - xb) * rng.uniform(0.0, 0.3)
        half = w * rng.uniform(0.012, 0.03)
        pts = np.array(
            [[xb - half * 1.3, h], [xb + half * 1.3, h], [xt + half, top_y], [xt - half, top_y]],
            np.int32,
        )
        cv2.fillConvexPoly(img, pts, metal.tolist(), cv2.LINE_AA)
        hl = np.array(
            [
                [xb - half * 0.2, h],
                [xb + half * 0.5, h],
                [xt + half * 0.4, top_y],
                [xt - half * 0.1, top_y],
            ],
            np.int32,
        )
        cv2.fillConvexPoly(img, hl, np.clip(metal * 1.35, 0, 1).tolist(), cv2.LINE_AA)
        cv2.ellipse(
            img,
            (int(xt), int(top_y)),
            (int(half), max(1, int(half * 0.35))),
            0,
            0,
            360,
            (metal * 0.25).tolist(),
            -1,
            cv2.LINE_AA,
        )
        top_y += h * rng.uniform(-0.05, 0.05)


def _lens(
    img: F32,
    rng: np.random.Generator,
    sun_xy: tuple[float, float] | None,
    noise_rng: np.random.Generator | None = None,
) -> F32:
    """Lens and sensor; ``noise_rng`` draws the sensor noise (a video's frames differ only in
    it), ``rng`` everything else."""
    h, w = img.shape[:2]
    if rng.random() < 0.3:  # motion blur from the hull's roll and yaw
        n = int(rng.integers(3, 11))
        k = np.zeros((n, n), np.float32)
        a = rng.uniform(0, math.pi)
        c = (n - 1) / 2
        cv2.line(
            k,
            (int(c - c * math.cos(a)), int(c - c * math.sin(a))),
            (int(c + c * math.cos(a)), int(c + c * math.sin(a))),
            1.0,
            1,
        )
        img = cv2.filter2D(img, -1, k / max(k.sum(), 1.0))
    elif rng.random() < 0.25:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.6, 1.8))
    if rng.random() < 0.25:  # droplets: small lenses showing a blurred, flipped patch
        for _ in range(int(rng.integers(1, 7))):
            r = int(rng.uniform(0.02, 0.09) * min(w, h))
            cx, cy = int(rng.uniform(r, w - r)), int(rng.uniform(r, h - r))
            patch = img[cy - r : cy + r, cx - r : cx + r]
            drop = cv2.GaussianBlur(cv2.flip(patch, -1), (0, 0), r / 4) * 1.1
            mask = np.zeros((2 * r, 2 * r), np.float32)
            cv2.circle(mask, (r, r), r, 1.0, -1, cv2.LINE_AA)
            blurred = np.asarray(cv2.GaussianBlur(mask, (0, 0), r / 6), np.float32)[..., None]
            img[cy - r : cy + r, cx - r : cx + r] = patch * (1 - blurred) + drop * blurred
    if sun_xy is not None and rng.random() < 0.7:  # flare ghosts along the line through the centre
        sx, sy = sun_xy
        for t in rng.uniform(-1.2, 0.8, int(rng.integers(2, 6))):
            gx, gy = w / 2 + (sx - w / 2) * t, h / 2 + (sy - h / 2) * t
            r = int(rng.uniform(0.02, 0.08) * w)
            layer = np.zeros_like(img)
            cv2.circle(
                layer,
                (int(gx), int(gy)),
                r,
                _col(rng, (0.05, 0.05, 0.02), (0.2, 0.2, 0.15)).tolist(),
                -1,
            )
            img = img + cv2.GaussianBlur(layer, (0, 0), r / 3 + 1)
    img = img * (1 - rng.uniform(0.0, 0.45) * _radius2(w, h))[..., None]
    gain = rng.uniform(0.6, 1.5) * _col(rng, (0.85, 0.9, 0.85), (1.15, 1.1, 1.15))
    if rng.random() < 0.75:  # auto exposure: a camera meters the scene to a mid grey, ...
        luma = float(np.mean(np.minimum(img, 1.0) @ np.array([0.114, 0.587, 0.299], np.float32)))
        gain = gain / rng.uniform(0.8, 1.2) * rng.uniform(0.25, 0.45) / max(luma, 0.02)
        gain = np.minimum(gain, 4.0)  # ... within the sensor's gain range
    img = np.clip(img * gain, 0, 1) ** rng.uniform(0.75, 1.3)
    noise = (noise_rng or rng).standard_normal(img.shape, dtype=np.float32)
    img = img + noise * rng.uniform(0.002, 0.03)
    return np.clip(img, 0, 1).astype(np.float32)


@functools.cache
def _radius2(w: int, h: int) -> F32:
    """Squared distance from the image centre, 1 at the corners (for vignetting)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2: F32 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    return r2


def random_camera(rng: np.random.Generator, *, landscape: bool | None = None) -> LakeCamera:
    land = bool(rng.random() < 0.5) if landscape is None else landscape
    w, h = (640, 480) if land else (480, 640)
    hfov = math.radians(rng.uniform(50, 95))
    return LakeCamera(
        width_px=w,
        height_px=h,
        focal_px=w / 2 / math.tan(hfov / 2),
        mast_m=float(rng.uniform(0.25, 1.3)),
        tilt_rad=math.radians(float(rng.uniform(-3, 35))),
        roll_rad=math.radians(float(rng.normal(0, 4))),
    )


def scene_textures(rng: np.random.Generator) -> list[F32]:
    """A frame's wave textures: one of four cached sets, rolled (the first draws of a frame)."""
    seed = int(rng.integers(0, 4))
    if seed not in _TEX_CACHE:
        _TEX_CACHE[seed] = _textures(np.random.default_rng(9000 + seed))
    return [
        np.roll(t, int(rng.integers(0, _TEX)), axis=int(rng.integers(0, 2)))
        for t in _TEX_CACHE[seed]
    ]


def background(
    rng: np.random.Generator,
    cam: LakeCamera,
    tex: list[F32],
    *,
    wave_offset_m: tuple[float, float] = (0.0, 0.0),
) -> tuple[_Look, F32]:
    """The frame's look and its background (sky, shore, water) at half resolution, before any
    object or lens effect."""
    look = _look(rng)
    return look, _water(cam, look, tex, rng, scale=2, offset_m=wave_offset_m)


def render_lake(
    rng: np.random.Generator,
    *,
    landscape: bool | None = None,
    n_caps: int | None = None,
    camera: LakeCamera | None = None,
    caps: Sequence[tuple[float, float]] = (),
    frame_rng: np.random.Generator | None = None,
    wave_offset_m: tuple[float, float] = (0.0, 0.0),
    ball_share: float = 0.0,
    slabs: int = 0,
) -> tuple[U8, list[LakeBox]]:
    """One random frame (upright BGR uint8) and its caps' boxes (``ball_share``: of the
    buoys, drawn round; ``slabs``: floating boards and pucks: ``_add_objects``).

    For a video, call it once per frame with a generator seeded the same each time (the same
    scene), the aMussels' (distance, bearing) in ``caps``, ``wave_offset_m`` moving the waves,
    and ``frame_rng`` for what changes every frame (the sensor noise)."""
    tex = scene_textures(rng)
    cam = camera or random_camera(rng, landscape=landscape)
    look, bg = background(rng, cam, tex, wave_offset_m=wave_offset_m)
    ss = 2  # supersampling of the objects
    img = cv2.resize(bg, (cam.width_px * ss, cam.height_px * ss), interpolation=cv2.INTER_LINEAR)
    if n_caps is None:
        n_caps = int(rng.choice([0, 1, 1, 2, 3], p=[0.3, 0.35, 0.15, 0.12, 0.08]))
    boxes = _add_objects(img, cam, look, rng, ss, n_caps, caps, ball_share, slabs)
    _prongs(img, rng, ss)
    img = cv2.resize(img, (cam.width_px, cam.height_px), interpolation=cv2.INTER_AREA)
    sx, sy, sz = cam.project((look.sun_dir * 1000)[None].astype(np.float32))
    sun_xy = (
        (float(sx[0]), float(sy[0]))
        if sz[0] > 0 and 0 <= sx[0] < cam.width_px and (0 <= sy[0] < cam.height_px)
        else None
    )
    out = _lens(img, rng, sun_xy, noise_rng=frame_rng)
    keep = [b for b in boxes if b.x_max - b.x_min >= 1 and b.y_max - b.y_min >= 1]
    return (out * 255).astype(np.uint8), keep
