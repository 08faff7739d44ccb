"""A third camera model, for evaluation only: harbour and coastal frames no detector trains on.

The network trains on the camera twin (``render.py``) and the lake camera (``lake.py``), so
neither tells how it does on a camera it never saw. This module shares no code with either and
draws its scenes another way, so its figures are cross-domain for every shipped detector
(``swarmdock train`` refuses it as a source):

* **camera**: a pinhole on a mast (height, tilt, roll, field of view random), then a real lens
  and sensor: barrel distortion, lateral chromatic aberration, a Bayer mosaic demosaiced by
  OpenCV, shot and read noise, an in-camera sharpening halo, vignetting, white balance and
  exposure drift, lens dirt; JPEG is the caller's;
* **water**: a sum of 6-10 directional sine swells and chop evaluated at each pixel's point on
  the water plane, analytic normals (the short waves fade with the pixel's footprint), the sky
  model reflected on them with Schlick's Fresnel, sun glitter as a thresholded Blinn-Phong
  lobe, and a body colour that varies from sea green to harbour brown;
* **sky**: a three-stop gradient (clear, overcast, sunset, storm), a sun glow, soft cloud
  ellipses; a coast of quays, warehouses with red and orange roofs, cranes, moored hulls and
  hills, mirrored (dimmed, broken by the waves) in the water below it;
* **objects**: the aMussel as a lit cylinder (dark body, red to orange-red cap of random height,
  a white reflective band on some, a specular glint, its wobbling reflection), and distractors
  a harbour has: red and orange mooring buoys (spheres and cans), life rings, kayaks, traffic
  cones, fenders, red flags on poles, rope and weed, oil sheen;
* **the aPad's own structure**: a grey hull edge or prong tips at the bottom of some frames.

Boxes are upright pixels around the cap (its part above the water), with the distance.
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

Img = NDArray[Any]  # float32 BGR images, 0..1
U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class HarbourBox:
    """An aMussel cap in an upright frame: pixels, distance from the lens."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float
    distance_m: float


@dataclass(frozen=True)
class HarbourCamera:
    """A pinhole at ``mast_m`` over the water, tilted down and rolled; at ``(x_m, y_m)`` and
    turned ``yaw_rad`` to the right of +y (a video moves it through a fixed scene)."""

    width_px: int
    height_px: int
    focal_px: float
    mast_m: float
    tilt_rad: float  # looking down, positive
    roll_rad: float
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0

    def axes(self) -> tuple[Img, Img, Img]:
        """Right, up and forward unit vectors of the camera in the world (z up)."""
        ct, st = math.cos(self.tilt_rad), math.sin(self.tilt_rad)
        fwd = np.array([0.0, ct, -st])
        up0 = np.array([0.0, st, ct])
        right0 = np.array([1.0, 0.0, 0.0])
        cr, sr = math.cos(self.roll_rad), math.sin(self.roll_rad)
        right = cr * right0 + sr * up0
        up = -sr * right0 + cr * up0
        cy, sy = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        turn = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]])
        return turn @ right, turn @ up, turn @ fwd

    def world(self, distance_m: float, bearing_rad: float) -> tuple[float, float]:
        """The water point ``distance_m`` away at ``bearing_rad`` right of the camera's heading."""
        a = self.yaw_rad + bearing_rad
        return self.x_m + distance_m * math.sin(a), self.y_m + distance_m * math.cos(a)

    def to_px(self, xyz: Img) -> tuple[Img, Img, Img]:
        """World points [..., 3] -> (u px, v px, depth m); depth <= 0 is behind the camera."""
        right, up, fwd = self.axes()
        rel = np.asarray(xyz, np.float64) - np.array([self.x_m, self.y_m, self.mast_m])
        zc = rel @ fwd
        safe = np.where(np.abs(zc) < 1e-6, 1e-6, zc)
        u = self.width_px / 2 + self.focal_px * (rel @ right) / safe
        v = self.height_px / 2 - self.focal_px * (rel @ up) / safe
        return u, v, zc

    def rays(self, ss: float = 1.0) -> Img:
        """Unit world directions of every pixel centre, [h, w, 3], at ``ss`` x the resolution."""
        right, up, fwd = self.axes()
        w, h = int(self.width_px * ss), int(self.height_px * ss)
        xs = (np.arange(w) + 0.5) / ss - self.width_px / 2
        ys = self.height_px / 2 - (np.arange(h) + 0.5) / ss
        d = (
            fwd[None, None, :] * self.focal_px
            + xs[None, :, None] * right[None, None, :]
            + ys[:, None, None] * up[None, None, :]
        )
        out: Img = (d / np.linalg.norm(d, axis=2, keepdims=True)).astype(np.float32)
        return out


@dataclass
class _Weather:
    top: Img
    mid: Img
    low: Img
    sun_dir: Img
    sun_bgr: Img
    glow: float
    cloud_bgr: Img
    clouds: list[tuple[float, float, float, float, float]]  # azimuth, elevation, w, h, alpha
    body: Img
    fog_m: float
    swells: list[tuple[float, float, float, float]]  # amplitude m, wavelength m, dir, phase
    gloss: float  # Blinn-Phong exponent of the glitter
    coast_m: float  # 0: open sea


def random_camera(rng: np.random.Generator, *, landscape: bool | None = None) -> HarbourCamera:
    land = bool(rng.random() < 0.6) if landscape is None else landscape
    w, h = (640, 480) if land else (480, 640)
    hfov = math.radians(float(rng.uniform(45, 100)))
    return HarbourCamera(
        width_px=w,
        height_px=h,
        focal_px=w / 2 / math.tan(hfov / 2),
        mast_m=float(rng.uniform(0.2, 1.6)),
        tilt_rad=math.radians(float(rng.uniform(-5, 40))),
        roll_rad=math.radians(float(rng.uniform(-8, 8))),
    )


def _rgb(r: float, g: float, b: float) -> Img:
    return np.array([b, g, r], np.float32)


def _jitter(rng: np.random.Generator, c: Img, amount: float) -> Img:
    out: Img = np.clip(c * rng.uniform(1 - amount, 1 + amount, 3), 0, 1).astype(np.float32)
    return out


def _weather(rng: np.random.Generator) -> _Weather:
    kind = str(rng.choice(["clear", "clear", "overcast", "sunset", "storm", "morning"]))
    stops = {
        "clear": (_rgb(0.25, 0.45, 0.85), _rgb(0.55, 0.7, 0.92), _rgb(0.85, 0.9, 0.95)),
        "overcast": (_rgb(0.55, 0.57, 0.6), _rgb(0.7, 0.72, 0.74), _rgb(0.8, 0.8, 0.8)),
        "sunset": (_rgb(0.3, 0.3, 0.55), _rgb(0.85, 0.5, 0.4), _rgb(1.0, 0.7, 0.35)),
        "storm": (_rgb(0.2, 0.22, 0.27), _rgb(0.35, 0.37, 0.42), _rgb(0.5, 0.52, 0.55)),
        "morning": (_rgb(0.45, 0.55, 0.8), _rgb(0.8, 0.75, 0.8), _rgb(0.95, 0.85, 0.75)),
    }[kind]
    top, mid, low = (_jitter(rng, c, 0.15) for c in stops)
    elev = math.radians(float(rng.uniform(1, 8) if kind == "sunset" else rng.uniform(8, 65)))
    az = float(rng.uniform(-math.pi, math.pi))
    sun = np.array(
        [math.sin(az) * math.cos(elev), math.cos(az) * math.cos(elev), math.sin(elev)], np.float32
    )
    sun_bgr = _rgb(1.0, 0.75, 0.45) if kind == "sunset" else _rgb(1.0, 0.97, 0.9)
    n_clouds = int(rng.integers(0, 14)) if kind in ("clear", "morning", "sunset") else 0
    clouds = [
        (
            float(rng.uniform(-math.pi, math.pi)),
            float(rng.uniform(0.02, 0.5)),
            float(rng.uniform(0.05, 0.5)),
            float(rng.uniform(0.01, 0.08)),
            float(rng.uniform(0.3, 0.9)),
        )
        for _ in range(n_clouds)
    ]
    body = {
        "sea": _rgb(0.05, 0.2, 0.22),
        "harbour": _rgb(0.16, 0.17, 0.1),
        "deep": _rgb(0.02, 0.07, 0.14),
        "silty": _rgb(0.3, 0.27, 0.18),
    }[str(rng.choice(["sea", "harbour", "deep", "silty"]))]
    wind = float(rng.uniform(-math.pi, math.pi))
    rough = float(np.exp(rng.uniform(math.log(0.3), math.log(3.0))))
    swells = []
    for _ in range(int(rng.integers(6, 11))):
        lam = float(np.exp(rng.uniform(math.log(0.08), math.log(12.0))))
        amp = rough * lam * float(rng.uniform(0.005, 0.02))
        swells.append(
            (amp, lam, wind + float(rng.normal(0, 0.6)), float(rng.uniform(0, 2 * math.pi)))
        )
    return _Weather(
        top=top,
        mid=mid,
        low=low,
        sun_dir=sun,
        sun_bgr=sun_bgr,
        glow=float(rng.uniform(0.1, 0.6)) if kind != "storm" else 0.0,
        cloud_bgr=_jitter(rng, (mid + low) / 2 + 0.1, 0.1),
        clouds=clouds,
        body=_jitter(rng, body, 0.3),
        fog_m=float(np.exp(rng.uniform(math.log(80), math.log(4000))))
        if kind != "storm"
        else float(rng.uniform(60, 400)),
        swells=swells,
        gloss=float(np.exp(rng.uniform(math.log(60), math.log(900)))),
        coast_m=float(rng.uniform(60, 900)) if rng.random() < 0.75 else 0.0,
    )


def _sky_radiance(wx: _Weather, d: Img) -> Img:
    """Sky radiance along unit directions [..., 3] (elevation >= 0 assumed)."""
    e = np.clip(d[..., 2:3], 0.0, 1.0)
    a = np.clip(e / 0.15, 0.0, 1.0)  # horizon -> mid over the first ~9 degrees
    b = np.clip((e - 0.15) / 0.6, 0.0, 1.0)
    col = (1 - a) * wx.low + a * wx.mid
    col = (1 - b) * col + b * wx.top
    cos_sun = np.clip(d @ wx.sun_dir, -1, 1)[..., None]
    col = col + wx.sun_bgr * (wx.glow * np.clip(cos_sun, 0, 1) ** 24 + 4.0 * (cos_sun > 0.9996))
    out: Img = col.astype(np.float32)
    return out


def _sky_image(wx: _Weather, cam: HarbourCamera, rays: Img) -> Img:
    img = _sky_radiance(wx, np.where(rays[..., 2:3] < 0, rays * [1, 1, -1], rays))
    if wx.clouds:
        h, w = img.shape[:2]
        layer = np.zeros((h, w), np.float32)
        for az, el, cw, ch, alpha in wx.clouds:
            c = np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])
            u, v, z = cam.to_px(c * 1e4)
            if z <= 0:
                continue
            sx = w / cam.width_px
            ax = (int(cw * cam.focal_px * sx), max(1, int(ch * cam.focal_px * sx)))
            cv2.ellipse(layer, (int(u * sx), int(v * sx)), ax, 0, 0, 360, alpha, -1)
        layer = np.asarray(cv2.GaussianBlur(layer, (0, 0), max(1.0, w / 80)), np.float32)
        mask = (rays[..., 2] > 0).astype(np.float32)
        img = img * (1 - layer[..., None] * mask[..., None]) + (
            wx.cloud_bgr * (layer * mask)[..., None]
        )
    out: Img = img.astype(np.float32)
    return out


def _coast(img: Img, cam: HarbourCamera, wx: _Weather, rng: np.random.Generator, ss: float) -> Img:
    """Hills, quays, sheds with red / orange roofs, cranes and moored hulls at ``coast_m``,
    fading into the fog; returns the coast's mask (for its reflection)."""
    h, w = img.shape[:2]
    mask = np.zeros((h, w), np.float32)
    if wx.coast_m <= 0:
        return mask
    dist = wx.coast_m
    fog = math.exp(-dist / wx.fog_m)
    haze = wx.low

    def shade(c: Img) -> Img:
        out: Img = (c * fog + haze * (1 - fog)).astype(np.float32)
        return out

    def quad(x0: float, x1: float, z0: float, z1: float, colour: Img) -> None:
        pts = np.array([[x0, dist, z0], [x1, dist, z0], [x1, dist, z1], [x0, dist, z1]])
        u, v, z = cam.to_px(pts)
        if np.any(z <= 0):
            return
        poly = np.stack([u * ss, v * ss], 1).astype(np.int32)
        cv2.fillPoly(img, [poly], shade(colour).tolist(), cv2.LINE_AA)
        cv2.fillPoly(mask, [poly], 1.0, cv2.LINE_AA)

    span = dist * 3.0
    # hills: a random walk of heights behind the quay
    xs = np.linspace(-span, span, 60)
    hill = np.cumsum(rng.normal(0, 1, xs.size))
    hill = (hill - hill.min()) / (np.ptp(hill) + 1e-6) * dist * float(rng.uniform(0.02, 0.12))
    green = _jitter(rng, _rgb(0.15, 0.25, 0.12), 0.4)
    for i in range(xs.size - 1):
        quad(xs[i], xs[i + 1], 0.0, float(hill[i]) + 2.0, green)
    quad(-span, span, 0.0, 1.5, _jitter(rng, _rgb(0.45, 0.43, 0.4), 0.2))  # the quay wall
    roofs = [_rgb(0.7, 0.15, 0.1), _rgb(0.85, 0.4, 0.12), _rgb(0.5, 0.5, 0.55), _rgb(0.3, 0.3, 0.3)]
    for _ in range(int(rng.integers(2, 14))):
        x = float(rng.uniform(-span, span))
        bw, bh = float(rng.uniform(8, 40)), float(rng.uniform(4, 20))
        quad(x, x + bw, 1.5, 1.5 + bh, _jitter(rng, _rgb(0.75, 0.72, 0.65), 0.25))
        roof = roofs[int(rng.integers(0, len(roofs)))]
        quad(x - 0.5, x + bw + 0.5, 1.5 + bh, 1.5 + bh + float(rng.uniform(1, 4)), roof)
    for _ in range(int(rng.integers(0, 3))):  # cranes: a mast and a jib
        x, top = float(rng.uniform(-span, span)), float(rng.uniform(20, 45))
        col = _jitter(rng, _rgb(0.8, 0.55, 0.1), 0.3)
        quad(x, x + 1.5, 1.5, top, col)
        quad(x - 15, x + 25, top, top + 1.5, col)
    for _ in range(int(rng.integers(0, 6))):  # moored hulls at the quay
        x, lw = float(rng.uniform(-span, span)), float(rng.uniform(6, 30))
        quad(x, x + lw, 0.0, float(rng.uniform(1.5, 4)), _jitter(rng, _rgb(0.9, 0.9, 0.9), 0.6))
    return mask


def _water(
    img: Img,
    cam: HarbourCamera,
    wx: _Weather,
    rays: Img,
    coast: Img,
    ss: float,
    offset_m: tuple[float, float],
) -> Img:
    """Draw the water below the horizon; returns per-pixel distance (inf above the horizon)."""
    down = rays[..., 2] < -1e-4
    t = np.where(down, cam.mast_m / np.maximum(-rays[..., 2], 1e-4), 1e7)
    gx = rays[..., 0] * t + offset_m[0] + cam.x_m
    gy = rays[..., 1] * t + offset_m[1] + cam.y_m
    footprint = t / (cam.focal_px * ss)  # metres a pixel spans there
    dzx = np.zeros_like(t)
    dzy = np.zeros_like(t)
    for amp, lam, direction, phase in wx.swells:
        k = 2 * math.pi / lam
        kx, ky = k * math.cos(direction), k * math.sin(direction)
        fade = np.exp(-((footprint * 10.0 / lam) ** 2))  # unresolved waves average out
        arg = np.where(down, kx * gx + ky * gy + phase, 0.0)
        c = amp * k * np.cos(arg) * fade
        dzx += c * math.cos(direction)
        dzy += c * math.sin(direction)
    n = np.stack([-dzx, -dzy, np.ones_like(t)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    cos_i = np.clip(-(rays * n).sum(-1), 0.0, 1.0)
    refl = rays + 2 * cos_i[..., None] * n
    refl[..., 2] = np.abs(refl[..., 2])
    sky = _sky_radiance(wx, refl / np.linalg.norm(refl, axis=-1, keepdims=True))
    fresnel = 0.02 + 0.98 * (1 - cos_i) ** 5
    half = wx.sun_dir[None, None, :] - rays
    half /= np.linalg.norm(half, axis=-1, keepdims=True)
    spec = np.clip((half * n).sum(-1), 0, 1) ** wx.gloss
    glitter = np.where(spec > 0.8, 2.0, spec) * (wx.sun_dir[2] > 0)
    col = fresnel[..., None] * sky + (1 - fresnel[..., None]) * wx.body
    # the coast mirrored: each water pixel below the coast shows it, dimmed, broken by slope
    h, w = img.shape[:2]
    mirror = np.zeros_like(img)
    if coast.any():
        rows = np.nonzero(coast.any(axis=1))[0]
        base = int(rows.max()) + 1
        shift = (dzy * 40 * ss).astype(np.int32)
        yy = np.clip(2 * base - np.arange(h)[:, None] + shift, 0, h - 1)
        xx = np.broadcast_to(np.arange(w)[None, :], (h, w))
        cm = coast[yy, xx][..., None]
        src = img[yy, xx]
        mirror = src * cm * 0.6
        col = col * (1 - cm * 0.6 * (1 - fresnel[..., None] * 0.5)) + mirror
    col = col + wx.sun_bgr * glitter[..., None]
    fog = np.exp(-t / wx.fog_m)[..., None]
    col = col * fog + wx.low * (1 - fog)
    img[down] = col[down]
    return t


def _ellipse(img: Img, c: tuple[float, float], ax: tuple[float, float], bgr: Img) -> None:
    cv2.ellipse(
        img,
        (int(round(c[0] * 4)), int(round(c[1] * 4))),
        (max(1, int(round(ax[0] * 4))), max(1, int(round(ax[1] * 4)))),
        0,
        0,
        360,
        bgr.tolist(),
        -1,
        cv2.LINE_AA,
        2,
    )


def _quad(img: Img, pts: Img, bgr: Img) -> None:
    cv2.fillPoly(img, [np.round(pts * 4).astype(np.int32)], bgr.tolist(), cv2.LINE_AA, 2)


class _Painter:
    """Objects on the water, drawn far to near at ``ss`` x the camera's resolution."""

    def __init__(self, img: Img, cam: HarbourCamera, wx: _Weather, ss: float) -> None:
        self.img, self.cam, self.wx, self.ss = img, cam, wx, ss

    def px(self, xyz: Sequence[float]) -> tuple[float, float, float]:
        u, v, z = self.cam.to_px(np.array([xyz]))
        return float(u[0]) * self.ss, float(v[0]) * self.ss, float(z[0])

    def scale(self, depth_m: float) -> float:
        return self.cam.focal_px * self.ss / max(depth_m, 1e-3)

    def lit(self, base: Img, depth_m: float, k: float = 1.0) -> Img:
        sun = max(0.25, float(self.wx.sun_dir[2]) + 0.3)
        fog = math.exp(-depth_m / self.wx.fog_m)
        out: Img = np.clip(base * k * sun * 1.3, 0, 1.2) * fog + self.wx.low * (1 - fog)
        return out

    def cylinder(
        self,
        x: float,
        y: float,
        z0: float,
        z1: float,
        radius: float,
        colour: Img,
        *,
        top: bool = True,
    ) -> tuple[float, float, float, float] | None:
        """An upright cylinder, shaded across its width; its upright pixel box (camera px)."""
        u0, v0, d = self.px((x, y, z0))
        u1, v1, _ = self.px((x, y, z1))
        if d <= 0.05:
            return None
        r = radius * self.scale(d)
        cols = 7
        for i in range(cols):
            f = (i + 0.5) / cols
            shade = 0.55 + 0.6 * math.sin(math.pi * f) * (0.6 + 0.4 * f)
            xa, xb = u0 - r + 2 * r * i / cols, u0 - r + 2 * r * (i + 1) / cols
            _quad(
                self.img,
                np.array([[xa, v0], [xb + 0.5, v0], [xb + 0.5, v1], [xa, v1]]),
                self.lit(colour, d, shade),
            )
        ry = max(0.5, r * abs(math.sin(self.cam.tilt_rad + math.atan2(self.cam.mast_m, d))))
        if top:
            _ellipse(self.img, (u1, v1), (r, ry), self.lit(colour, d, 1.25))
        return (
            (u0 - r) / self.ss,
            (v1 - ry) / self.ss,
            (u0 + r) / self.ss,
            max(v0, v1) / self.ss + ry / self.ss,
        )

    def reflection(self, box: tuple[float, float, float, float], colour: Img, d: float) -> None:
        x0, y0, x1, y1 = (c * self.ss for c in box)
        hgt = (y1 - y0) * 0.6
        colour = (colour * 0.6 + self.wx.body * 0.8).astype(np.float32)
        for i in range(3):  # broken into wobbling slices
            dx = math.sin(i * 2.1 + x0) * (x1 - x0) * 0.15
            _quad(
                self.img,
                np.array(
                    [
                        [x0 + dx, y1 + hgt * i / 3],
                        [x1 + dx, y1 + hgt * i / 3],
                        [x1 + dx, y1 + hgt * (i + 0.5) / 3],
                        [x0 + dx, y1 + hgt * (i + 0.5) / 3],
                    ]
                ),
                self.lit(colour, d, 0.5),
            )


def _as_drawn(box: HarbourBox, ss: float) -> HarbourBox:
    """A cap's box (:meth:`_Painter.cylinder`'s geometry) where its pixels are, in continuous
    coordinates (a pixel spans [k, k + 1)): OpenCV draws a vertex at its pixel's centre, half a
    painter's pixel right of and below the point (to stop 56 the labels sat that 0.25 px up and
    left of the cap)."""
    half = 0.5 / ss
    return HarbourBox(
        box.x_min + half, box.y_min + half, box.x_max + half, box.y_max + half, box.distance_m
    )


def _amussel(
    p: _Painter, rng: np.random.Generator, x: float, y: float, d: float
) -> HarbourBox | None:
    body = _jitter(rng, _rgb(0.12, 0.12, 0.13), 0.5)
    hue = float(rng.uniform(-0.06, 0.1))  # red to orange-red
    cap = np.clip(_rgb(0.75 + 0.2 * rng.random(), 0.08 + max(0.0, hue) * 2.5, 0.06), 0, 1)
    cap = _jitter(rng, cap.astype(np.float32), 0.2)
    above = float(rng.uniform(0.0, 0.18))  # the body's part above the water
    cap_h = float(rng.uniform(0.03, 0.08))
    radius = float(rng.uniform(0.05, 0.075))
    if above > 0.01:
        p.cylinder(x, y, 0.0, above, radius * 0.85, body)
    box = p.cylinder(x, y, above, above + cap_h, radius, cap)
    if box is None:
        return None
    if rng.random() < 0.4:  # a white reflective band around the cap
        z = above + cap_h * float(rng.uniform(0.3, 0.6))
        p.cylinder(x, y, z, z + cap_h * 0.15, radius * 1.01, _rgb(0.9, 0.9, 0.88), top=False)
    u, v, dd = p.px((x - radius * 0.4, y, above + cap_h))
    if rng.random() < 0.7 and dd > 0:  # a wet glint
        g = max(0.5, radius * p.scale(dd) * 0.1)
        _ellipse(p.img, (u, v), (g * 1.5, g), np.full(3, 1.0, np.float32))
    p.reflection(box, cap, d)
    return HarbourBox(box[0], box[1], box[2], box[3], d)


def _distractor(
    p: _Painter, rng: np.random.Generator, kind: str, x: float, y: float, d: float
) -> None:
    red = _jitter(rng, _rgb(0.85, float(rng.uniform(0.05, 0.45)), 0.05), 0.2)
    if kind == "buoy":  # a mooring sphere or can
        r = float(rng.uniform(0.2, 0.6))
        if rng.random() < 0.5:
            u, v, dd = p.px((x, y, r * 0.6))
            if dd > 0:
                s = r * p.scale(dd)
                _ellipse(p.img, (u, v), (s, s), p.lit(red, dd))
                _ellipse(p.img, (u - s * 0.3, v - s * 0.3), (s * 0.3, s * 0.3), p.lit(red, dd, 1.4))
        else:
            p.cylinder(x, y, 0.0, r * 2, r * 0.6, red)
    elif kind == "ring":  # a life ring lying on the water
        u, v, dd = p.px((x, y, 0.02))
        if dd > 0:
            s = 0.35 * p.scale(dd)
            flat = max(0.15, math.sin(math.atan2(p.cam.mast_m, d) + p.cam.tilt_rad))
            _ellipse(p.img, (u, v), (s, s * flat), p.lit(_rgb(0.95, 0.35, 0.05), dd))
            _ellipse(p.img, (u, v), (s * 0.55, s * 0.55 * flat), p.lit(p.wx.body, dd))
    elif kind == "kayak":
        u, v, dd = p.px((x, y, 0.1))
        if dd > 0:
            s = p.scale(dd)
            _ellipse(p.img, (u, v), (1.6 * s, 0.18 * s), p.lit(red, dd))
            _ellipse(p.img, (u, v - 0.1 * s), (0.3 * s, 0.08 * s), p.lit(_rgb(0.1, 0.1, 0.1), dd))
    elif kind == "cone":  # a floating traffic cone
        u0, v0, dd = p.px((x, y, 0.0))
        u1, v1, _ = p.px((x, y, 0.35))
        if dd > 0:
            s = 0.12 * p.scale(dd)
            col = p.lit(_rgb(1.0, 0.4, 0.05), dd)
            _quad(p.img, np.array([[u0 - s, v0], [u0 + s, v0], [u1, v1]]), col)
    elif kind == "flag":  # a red flag on a pole on a marker
        u0, v0, dd = p.px((x, y, 0.0))
        u1, v1, _ = p.px((x, y, 1.6))
        if dd > 0:
            s = p.scale(dd)
            _quad(
                p.img,
                np.array([[u0, v0], [u0 + 0.03 * s, v0], [u1 + 0.03 * s, v1], [u1, v1]]),
                p.lit(_rgb(0.3, 0.3, 0.3), dd),
            )
            _quad(
                p.img,
                np.array([[u1, v1], [u1 + 0.4 * s, v1 + 0.1 * s], [u1, v1 + 0.25 * s]]),
                p.lit(red, dd),
            )
    elif kind == "fender":
        p.cylinder(x, y, 0.0, float(rng.uniform(0.1, 0.3)), 0.1, _jitter(rng, red, 0.3))
    elif kind == "weed":  # floating weed, rope, an oil sheen: flat, brownish or rainbow
        u, v, dd = p.px((x, y, 0.0))
        if dd > 0:
            s = float(rng.uniform(0.1, 0.6)) * p.scale(dd)
            flat = max(0.1, math.sin(math.atan2(p.cam.mast_m, d) + p.cam.tilt_rad))
            col = _jitter(rng, _rgb(0.35, 0.25, 0.1), 0.5)
            _ellipse(p.img, (u, v), (s, s * flat), p.lit(col, dd))


def _own_structure(img: Img, rng: np.random.Generator, ss: float) -> None:
    """The aPad's hull edge or two prong tips rising from the bottom of the frame."""
    h, w = img.shape[:2]
    grey = _jitter(rng, _rgb(0.55, 0.56, 0.58), 0.3)
    if rng.random() < 0.5:
        y = h * float(rng.uniform(0.9, 0.97))
        _quad(
            img,
            np.array([[0, y], [w, y + float(rng.normal(0, h * 0.02))], [w, h], [0, h]]),
            grey,
        )
    else:
        for cx in (w * float(rng.uniform(0.1, 0.35)), w * float(rng.uniform(0.65, 0.9))):
            top = h * float(rng.uniform(0.8, 0.93))
            bw = w * 0.03
            _quad(img, np.array([[cx - bw, h], [cx + bw, h], [cx, top]]), grey)


def _distort_box(box: HarbourBox, w: int, h: int, k1: float) -> HarbourBox | None:
    """Where the lens's distortion (``_sensor``) moves a box: its edge points, the inverse of
    the remap found by fixed-point iteration; where an edge point has none, the output pixels
    filled from the box (None where there are none: outside the frame)."""
    xs = np.linspace(box.x_min, box.x_max, 5)
    ys = np.linspace(box.y_min, box.y_max, 5)
    edge = np.array(
        [(x, box.y_min) for x in xs]
        + [(x, box.y_max) for x in xs]
        + [(box.x_min, y) for y in ys]
        + [(box.x_max, y) for y in ys]
    )
    ns = (edge - [w / 2, h / 2]) / (w / 2)
    no = ns.copy()
    for _ in range(30):
        no = ns / np.maximum(0.3, 1 + k1 * (no**2).sum(1, keepdims=True))
    if np.abs(no * (1 + k1 * (no**2).sum(1, keepdims=True)) - ns).max() > 1e-4:
        return _distort_box_by_pixels(box, w, h, k1)
    px = no * (w / 2) + [w / 2, h / 2]
    return HarbourBox(
        float(px[:, 0].min()),
        float(px[:, 1].min()),
        float(px[:, 0].max()),
        float(px[:, 1].max()),
        box.distance_m,
    )


@functools.lru_cache(maxsize=4)
def _lens_grid(w: int, h: int) -> tuple[Img, Img, Img]:
    """Each output pixel's place from the frame's centre (in half-widths) and its radius
    squared: where ``_sensor``'s distortion samples it from. The same for every frame of a
    size, so built once (read-only: callers share it)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    nx, ny = (xx - w / 2) / (w / 2), (yy - h / 2) / (w / 2)
    grid = (nx, ny, nx * nx + ny * ny)
    for a in grid:
        a.flags.writeable = False
    return grid


def _distort_box_by_pixels(box: HarbourBox, w: int, h: int, k1: float) -> HarbourBox | None:
    """The box of the output pixels that ``_sensor``'s remap fills from inside ``box``.

    For a box whose edge has no inverse (a cap near the frame's edge or corner close up, part
    of it beyond the frame or the strong barrel's fold): its pixels in view are still labelled.
    Before stop 48 such a cap went unlabelled while it was plainly in view."""
    nx, ny, r2 = _lens_grid(w, h)
    f = 1 + k1 * r2
    sx, sy = nx * f * (w / 2) + w / 2, ny * f * (w / 2) + h / 2
    inside = (sx >= box.x_min) & (sx <= box.x_max) & (sy >= box.y_min) & (sy <= box.y_max)
    inside &= 1 + 3 * k1 * r2 > 0  # not past the fold, where the corners mirror what is inside
    ys, xs = np.nonzero(inside)
    if xs.size == 0:
        return None
    return HarbourBox(
        float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1), box.distance_m
    )


def _sensor(
    img: Img, rng: np.random.Generator, noise_rng: np.random.Generator | None, k1: float
) -> U8:
    """Lens and sensor of a cheap camera: distortion (``k1``), colour fringes, Bayer demosaic,
    noise, sharpening, vignetting, exposure and white balance."""
    h, w = img.shape[:2]
    nx, ny, r2 = _lens_grid(w, h)
    out = np.empty_like(img)
    ca = float(rng.uniform(0.0, 0.004))  # lateral chromatic aberration
    for ch, extra in ((0, ca), (1, 0.0), (2, -ca)):
        f = 1 + k1 * r2 + extra
        out[..., ch] = cv2.remap(
            img[..., ch],
            nx * f * (w / 2) + w / 2,
            ny * f * (w / 2) + h / 2,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT,
        )
    wb = rng.uniform(0.85, 1.15, 3).astype(np.float32)
    expo = float(np.exp(rng.normal(0, 0.3)))
    out = out * wb * expo * (1 - float(rng.uniform(0.1, 0.5)) * r2[..., None])
    nr = noise_rng or rng
    gain = float(np.exp(rng.uniform(math.log(0.001), math.log(0.012))))
    out = np.clip(out, 0, 1)
    out = out + nr.normal(0, 1, out.shape).astype(np.float32) * np.sqrt(out * gain + 1e-5)
    gamma = float(rng.uniform(0.8, 1.1))
    u8 = (np.clip(out, 0, 1) ** (gamma / 2.2) * 255).astype(np.uint8)
    # a Bayer sensor: keep one colour per pixel (BGGR) and let OpenCV demosaic it
    bayer = np.empty((h, w), np.uint8)
    bayer[0::2, 0::2] = u8[0::2, 0::2, 0]
    bayer[0::2, 1::2] = u8[0::2, 1::2, 1]
    bayer[1::2, 0::2] = u8[1::2, 0::2, 1]
    bayer[1::2, 1::2] = u8[1::2, 1::2, 2]
    rgb = cv2.cvtColor(bayer, cv2.COLOR_BayerRG2BGR)
    amount = float(rng.uniform(0.0, 0.8))  # the camera's own sharpening: halos on edges
    blur = cv2.GaussianBlur(rgb, (0, 0), 1.2)
    sharp = cv2.addWeighted(rgb, 1 + amount, blur, -amount, 0)
    if rng.random() < 0.3:  # dirt on the lens: soft dark blotches
        dirt = np.zeros((h, w), np.float32)
        for _ in range(int(rng.integers(1, 6))):
            c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.circle(dirt, c, int(rng.integers(8, 60)), float(rng.uniform(0.1, 0.35)), -1)
        dirt = np.asarray(cv2.GaussianBlur(dirt, (0, 0), 15), np.float32)
        sharp = (sharp * (1 - dirt[..., None])).astype(np.uint8)
    result: U8 = np.asarray(sharp, np.uint8)
    return result


def _patch(img: Img, b: HarbourBox, ss: float) -> Img:
    h, w = img.shape[:2]
    x0, y0 = max(0, int(b.x_min * ss)), max(0, int(b.y_min * ss))
    x1, y1 = min(w, int(math.ceil(b.x_max * ss))), min(h, int(math.ceil(b.y_max * ss)))
    out: Img = img[y0:y1, x0:x1] if x1 > x0 and y1 > y0 else np.zeros((0, 0, 3), np.float32)
    return out


def render_harbour(
    rng: np.random.Generator,
    *,
    landscape: bool | None = None,
    n_caps: int | None = None,
    camera: HarbourCamera | None = None,
    caps: Sequence[tuple[float, float]] = (),
    frame_rng: np.random.Generator | None = None,
    wave_offset_m: tuple[float, float] = (0.0, 0.0),
) -> tuple[U8, list[HarbourBox]]:
    """One random frame (upright BGR uint8) and its caps' boxes.

    For a video, call it once per frame with a generator seeded the same each time (the same
    scene, laid out around the origin), a ``camera`` moving through it, the aMussels' (distance
    m, bearing rad) from that camera in ``caps``, ``wave_offset_m`` moving the waves and
    ``frame_rng`` for what changes every frame (the sensor noise)."""
    cam = camera or random_camera(rng, landscape=landscape)
    wx = _weather(rng)
    ss = 1.0
    rays = cam.rays(ss)
    img = _sky_image(wx, cam, rays)
    coast = _coast(img, cam, wx, rng, ss)
    _water(img, cam, wx, rays, coast, ss, wave_offset_m)
    scene = np.random.default_rng(int(rng.integers(2**32)))

    def own() -> np.random.Generator:  # each object its own looks, whatever the drawing order
        return np.random.default_rng(int(scene.integers(2**32)))

    items = [(d, "cap", cam.world(d, b), own()) for d, b in caps]

    def placed(d: float, bearing: float) -> tuple[float, float]:  # fixed in the scene
        return d * math.sin(bearing), d * math.cos(bearing)

    if n_caps is None:
        n_caps = int(rng.choice([0, 1, 1, 2], p=[0.3, 0.4, 0.15, 0.15]))
    for _ in range(n_caps):
        d = float(np.exp(rng.uniform(math.log(0.5), math.log(15.0))))
        items.append((d, "cap", placed(d, float(rng.uniform(-0.6, 0.6))), own()))
    kinds = ("buoy", "ring", "kayak", "cone", "flag", "fender", "weed")
    for _ in range(int(rng.integers(0, 7))):
        kind = kinds[int(rng.integers(0, len(kinds)))]
        d = float(np.exp(rng.uniform(math.log(2.0), math.log(60.0))))
        items.append((d, kind, placed(d, float(rng.uniform(-0.8, 0.8))), own()))
    # distances from where the camera is now (a video moves it), far to near
    items = [
        (
            math.hypot(xy[0] - cam.x_m, xy[1] - cam.y_m) if kind != "cap" or i >= len(caps) else d,
            kind,
            xy,
            look,
        )
        for i, (d, kind, xy, look) in enumerate(items)
    ]
    items.sort(key=lambda it: -it[0])
    big = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
    painter = _Painter(big, cam, wx, 2.0)
    boxes: list[HarbourBox] = []
    drawn: list[tuple[HarbourBox, Img]] = []  # each cap and its pixels when drawn
    for d, kind, (x, y), look in items:
        if kind == "cap":
            box = _amussel(painter, look, x, y, d)
            if box is not None:
                drawn.append((box, _patch(big, box, 2.0).copy()))
        else:
            _distractor(painter, look, kind, x, y, d)
    if scene.random() < 0.35:
        _own_structure(big, scene, 2.0)
    # a cap that something nearer covered for the most part is not labelled
    boxes = [
        b
        for b, before in drawn
        if before.size and np.mean(np.abs(_patch(big, b, 2.0) - before).max(-1) > 0.02) < 0.5
    ]
    img = cv2.resize(big, (cam.width_px, cam.height_px), interpolation=cv2.INTER_AREA)
    k1 = float(rng.uniform(-0.25, 0.02))  # mostly barrel
    out = _sensor(img, rng, frame_rng, k1)
    moved = [_distort_box(_as_drawn(b, painter.ss), cam.width_px, cam.height_px, k1) for b in boxes]
    keep = [
        b
        for b in moved
        if b is not None
        and b.x_max > 0
        and b.y_max > 0
        and b.x_min < cam.width_px
        and b.y_min < cam.height_px
    ]
    clipped = [
        HarbourBox(
            max(0.0, b.x_min),
            max(0.0, b.y_min),
            min(float(cam.width_px), b.x_max),
            min(float(cam.height_px), b.y_max),
            b.distance_m,
        )
        for b in keep
    ]
    return out, [b for b in clipped if b.x_max - b.x_min >= 1 and b.y_max - b.y_min >= 1]
