"""The camera twin: renders the aPad camera's RGB and IR frames from a :class:`SimWorldState`.

A pinhole camera with Kinect-like intrinsics (525 px focal length, 640x480 raw), mounted sideways
(the raw frame rotated 90 deg clockwise is upright), on a mast above the hull's centre, tilted
down and turned by the pan mechanism to look over one dock. The upright image shows sky and far
shore in its upper part, water with waves, sun glitter and glare, the aMussels' red reflective
caps (shaded, with a specular highlight and a reflection, partly hidden by wave crests when far),
debris and lily pads, and the aPad's own dock prongs and servo housing at the bottom.

Everything is drawn into an upright canvas with vectorised numpy / OpenCV calls and rotated to
the raw orientation at the end; the per-world parts (gradients, textures, the dock template) are
precomputed, so a frame costs a few milliseconds on one core.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from swarmdock.schemas import imaging
from swarmdock.schemas.messages import Mounting, SimWorldState
from swarmdock.schemas.vehicle import dock_bearing_rad

U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics and mounting. Focal lengths are in upright pixels."""

    raw_width_px: int = 640
    raw_height_px: int = 480
    mounting: Mounting = Mounting.CW90
    focal_px: float = 525.0
    mast_height_m: float = 0.55
    tilt_rad: float = math.radians(15.0)

    @property
    def up_size(self) -> tuple[int, int]:
        return imaging.upright_size(self.raw_width_px, self.raw_height_px, self.mounting)

    def project(
        self,
        rel_fwd_m: float,
        rel_right_m: float,
        rel_down_m: float,
        *,
        pitch_rad: float,
        roll_rad: float,
    ) -> tuple[float, float, float] | None:
        """Camera-relative point (forward, right, down from the lens) -> upright (x, y, depth)."""
        w, h = self.up_size
        c, s = math.cos(pitch_rad), math.sin(pitch_rad)
        z = rel_fwd_m * c + rel_down_m * s
        if z < 0.05:
            return None
        yc = -rel_fwd_m * s + rel_down_m * c
        x, y = self.focal_px * rel_right_m / z, self.focal_px * yc / z
        cr, sr = math.cos(roll_rad), math.sin(roll_rad)
        return w / 2 + x * cr - y * sr, h / 2 + x * sr + y * cr, z


@dataclass(frozen=True)
class Appearance:
    """Every appearance parameter the dataset generator randomises."""

    sun_elevation_rad: float = 0.7
    sun_azimuth_rad: float = 2.0
    sky_top_bgr: tuple[int, int, int] = (220, 170, 120)
    sky_bottom_bgr: tuple[int, int, int] = (235, 215, 200)
    water_far_bgr: tuple[int, int, int] = (150, 130, 100)
    water_near_bgr: tuple[int, int, int] = (90, 80, 40)
    shore_bgr: tuple[int, int, int] = (60, 90, 70)
    gain_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)
    wave_texture_strength: float = 28.0
    glare_strength: float = 60.0
    glitter_count: int = 120
    cap_bgr: tuple[int, int, int] = (30, 30, 215)
    reflection_strength: float = 0.45
    noise_std: float = 4.0
    jpeg_quality: int = 85

    @classmethod
    def for_sun(cls, sun_elevation_rad: float) -> Appearance:
        """The look of a given time of day: dawn is dim and warm, noon bright with glare."""
        day = float(np.clip(sun_elevation_rad / 1.2, 0.0, 1.0))
        gain = 0.45 + 0.6 * day
        return cls(
            sun_elevation_rad=sun_elevation_rad,
            gain_bgr=(gain * (0.8 + 0.2 * day), gain * (0.9 + 0.1 * day), gain),
            glare_strength=20 + 110 * day**2,
            glitter_count=int(40 + 200 * day),
        )

    @classmethod
    def random(cls, rng: np.random.Generator) -> Appearance:
        def col(lo: tuple[int, int, int], hi: tuple[int, int, int]) -> tuple[int, int, int]:
            return tuple(int(rng.integers(a, b + 1)) for a, b in zip(lo, hi, strict=True))  # type: ignore[return-value]

        sun = float(rng.uniform(0.05, 1.35))
        base = cls.for_sun(sun)
        cap_r = int(rng.integers(150, 256))
        cap_gb = int(rng.integers(0, 70))
        return replace(
            base,
            sun_azimuth_rad=float(rng.uniform(-math.pi, math.pi)),
            sky_top_bgr=col((150, 110, 70), (255, 220, 200)),
            sky_bottom_bgr=col((170, 160, 150), (255, 250, 245)),
            water_far_bgr=col((90, 90, 60), (190, 170, 150)),
            water_near_bgr=col((40, 50, 20), (130, 120, 90)),
            shore_bgr=_dull(col((30, 50, 30), (110, 130, 120))),
            gain_bgr=tuple(g * float(rng.uniform(0.85, 1.15)) for g in base.gain_bgr),  # type: ignore[arg-type]
            wave_texture_strength=float(rng.uniform(10, 45)),
            glare_strength=base.glare_strength * float(rng.uniform(0.5, 1.5)),
            glitter_count=int(base.glitter_count * rng.uniform(0.3, 2.0)),
            cap_bgr=(cap_gb + int(rng.integers(0, 25)), cap_gb, cap_r),
            reflection_strength=float(rng.uniform(0.2, 0.6)),
            noise_std=float(rng.uniform(1.5, 10.0)),
            jpeg_quality=int(rng.integers(55, 96)),
        )


def _dull(bgr: tuple[int, int, int]) -> tuple[int, int, int]:
    """Shores and trees: never redder than they are green."""
    b, g, r = bgr
    return b, g, min(r, g + 10)


@dataclass(frozen=True)
class GroundTruth:
    """One visible aMussel cap in a rendered frame."""

    amussel_id: str
    box_raw_px: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max in the raw frame
    box_norm: tuple[float, float, float, float]  # normalised, world-upright
    centre_norm: tuple[float, float]
    distance_m: float
    visible_fraction: float

    @property
    def width_px(self) -> float:
        return self.box_raw_px[2] - self.box_raw_px[0]

    @property
    def height_px(self) -> float:
        return self.box_raw_px[3] - self.box_raw_px[1]


@dataclass
class Rendered:
    raw: U8  # the raw (sideways) frame, BGR or mono
    truths: list[GroundTruth] = field(default_factory=list)


#: fixed seed of the aPad's own hardware: its dock housing looks the same in every world
DOCK_TEMPLATE_SEED = 20201014


def dock_template(width_px: int = 150, height_px: int = 56) -> U8:
    """The servo housing and prong bases of a dock, as the camera sees them when aligned.

    Fine alignment matches SIFT features of this template against the frame's bottom strip.
    """
    rng = np.random.default_rng(DOCK_TEMPLATE_SEED)
    img = np.full((height_px, width_px, 3), 70, np.uint8)
    img[:] = (rng.integers(55, 80), rng.integers(60, 85), rng.integers(60, 85))
    for _ in range(24):  # bolts, ribs and labels: corners for SIFT to find
        x, y = int(rng.integers(4, width_px - 12)), int(rng.integers(4, height_px - 10))
        w, h = int(rng.integers(3, 14)), int(rng.integers(3, 10))
        shade = int(rng.integers(0, 255))
        cv2.rectangle(img, (x, y), (x + w, y + h), (shade, shade, shade), -1)
    for _ in range(14):
        x, y = int(rng.integers(5, width_px - 5)), int(rng.integers(5, height_px - 5))
        cv2.circle(img, (x, y), int(rng.integers(2, 5)), (200, 200, 205), -1)
        cv2.circle(img, (x, y), 1, (20, 20, 20), -1)
    cv2.putText(
        img, "aPad D", (8, height_px - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1
    )
    cv2.rectangle(img, (0, 0), (width_px - 1, height_px - 1), (25, 25, 25), 2)
    return img


class Renderer:
    """Renders frames for one world (seed) and appearance. Not thread-safe."""

    def __init__(
        self,
        camera: CameraModel | None = None,
        *,
        seed: int = 0,
        appearance: Appearance | None = None,
    ) -> None:
        self.camera = camera or CameraModel()
        self.rng = np.random.default_rng(seed)
        self.appearance = appearance or Appearance()
        w, h = self.camera.up_size
        self._w, self._h = w, h
        self._rows = np.arange(h, dtype=np.float32)[:, None]
        self._cols = np.arange(w, dtype=np.float32)[None, :]
        tex = self.rng.random((256, 256)).astype(np.float32)
        blurred = cv2.GaussianBlur(cv2.resize(tex, (1024, 1024)), (0, 0), 3)
        self._texture = np.asarray(cv2.normalize(blurred, None, 0, 1, cv2.NORM_MINMAX), np.float32)
        prof = self.rng.random(64)
        self._shore_profile = cv2.resize(prof[None, :].astype(np.float32), (3600, 1))[0]
        self._shore_profile = np.convolve(
            np.tile(self._shore_profile, 2), np.ones(40) / 40, "same"
        )[:3600]
        self._noise = [self.rng.normal(0, 1, (h, w, 1)).astype(np.float32) for _ in range(4)]
        self._frame = 0
        self._canvas = np.empty((h, w, 3), np.float32)  # render's work image, never returned
        self.template = dock_template()
        self.set_appearance(self.appearance)

    def set_appearance(self, a: Appearance) -> None:
        self.appearance = a
        h, w = self._h, self._w
        t = np.linspace(0, 1, h, dtype=np.float32)[:, None]
        sky = (1 - t) * np.array(a.sky_top_bgr, np.float32) + t * np.array(
            a.sky_bottom_bgr, np.float32
        )
        water = (1 - t) * np.array(a.water_far_bgr, np.float32) + t * np.array(
            a.water_near_bgr, np.float32
        )
        gain = np.array(a.gain_bgr, np.float32)
        self._sky = np.broadcast_to((sky * gain)[:, None, :], (h, w, 3)).astype(np.float32)
        #: the water's colour per row (the same in every column): the frame's water rows are
        #: summed from it, no full image of it is kept
        self._water_rows = np.ascontiguousarray(water * gain, np.float32)
        self._gain = gain
        #: the sensor's noise on the three channels already (adding a plane merged to three
        #: channels for each band cost 0.5 ms a frame)
        self._noise_u8 = [_three(np.clip(n[:, :, 0] * a.noise_std, -40, 40)) for n in self._noise]

    # ------------------------------------------------------------------------------------------
    def render(self, world: SimWorldState, *, channel: str = "rgb") -> Rendered:
        cam = self.camera
        h, w = self._h, self._w
        pan = world.pan_angle_rad
        yaw_c = world.apad.yaw_rad + pan
        pitch = (
            cam.tilt_rad
            + world.apad.pitch_rad * math.cos(pan)
            + world.apad.roll_rad * math.sin(pan)
        )
        roll = world.apad.roll_rad * math.cos(pan) - world.apad.pitch_rad * math.sin(pan)
        t_s = world.sim_time_ns * 1e-9
        f = cam.focal_px
        horizon = h / 2 - f * math.tan(pitch) + (self._cols - w / 2) * math.tan(roll)  # (1, w)
        sky_mask = self._rows < horizon  # (h, w)

        # rows above r0 are sky in every column, rows from r1 on water in every column: only
        # the rows between need the per-pixel mask (a masked copy of the whole frame cost ~3 ms)
        r0 = _row_clamp(np.floor(horizon.min()), h)
        r1 = _row_clamp(np.ceil(horizon.max()) + 1, h)
        img = self._canvas  # reused: a fresh 3.7 MB buffer a frame costs its page faults
        img[:r0] = self._sky[:r0]
        self._draw_water(img, world, horizon, sky_mask, yaw_c, t_s, r0, r1)
        self._draw_shore(img, horizon, yaw_c)
        truths: list[GroundTruth] = []
        items = self._scene_items(world, yaw_c, pitch, roll, t_s)
        for _, kind, payload in sorted(items, key=lambda it: -it[0]):
            if kind == "amussel":
                gt = self._draw_amussel(img, *payload)  # type: ignore[arg-type]
                if gt is not None:
                    truths.append(gt)
            else:
                self._draw_flat(img, *payload)  # type: ignore[arg-type]
        self._draw_dock(img, world)
        up = self._to_u8(img, self._frame % 4)
        self._frame += 1
        if channel == "ir":
            up = self._to_ir(up, truths)
        raw = self._to_raw(up)
        return Rendered(raw, truths)

    # the frame's per-pixel float work in bands of rows that stay in the cache (whole-frame
    # passes over 3.7 MB float images were memory-bound: ~10 ms a frame against ~7). Each pixel
    # gets the same float operations in the same order as whole-frame numpy did, so the frames
    # are bit for bit the ones the datasets and the kept Monte Carlo runs were made with.
    def _draw_water(
        self,
        img: NDArray[np.float32],
        world: SimWorldState,
        horizon: NDArray[np.float32],
        sky_mask: NDArray[np.bool_],
        yaw_c: float,
        t_s: float,
        r0: int,
        r1: int,
    ) -> None:
        """Rows from ``r0``: sky or water (per pixel up to ``r1``), the waves (a drifting
        texture, stronger near the camera, only on the water: the rows above ``r0`` would get
        only +-0) and the sun's glare and glitter."""
        a, h, w = self.appearance, self._h, self._w
        ox = int((yaw_c / (2 * math.pi)) * 1024 * 4 + t_s * 9) % 512
        oy = int(t_s * 23 + world.wave_height_m * 40 * math.sin(t_s)) % 384
        depth_scale = h - horizon.min() + 1
        wave_gain = 1 + 4 * world.wave_height_m
        glare = self._glare(horizon, yaw_c)
        for c0 in range(r0, h, _BAND_ROWS):
            c1 = min(h, c0 + _BAND_ROWS)
            rows = self._rows[c0:c1]
            tex = self._texture[oy + c0 : oy + c1, ox : ox + w]
            depth_w = np.clip((rows - horizon) / depth_scale, 0, 1)
            amp = a.wave_texture_strength * (0.4 + 0.6 * depth_w) * wave_gain
            waves = (tex - 0.5) * amp
            if c0 < r1:  # rows from r1 on are water in every column: their mask is all 1
                waves = waves * ~sky_mask[c0:c1]
            mid = min(max(r1, c0), c1)  # rows c0..mid need the mask, mid..c1 are water
            if mid > c0:
                band = img[c0:mid]
                band[:] = np.where(
                    sky_mask[c0:mid, :, None], self._sky[c0:mid], self._water_rows[c0:mid, None, :]
                )
                cv2.add(band, _three(waves[: mid - c0]), dst=band)
            if c1 > mid:  # water + waves, a channel at a time from the row's colour
                wr, wv = self._water_rows[mid:c1], waves[mid - c0 :]
                cv2.merge([wv + wr[:, k : k + 1] for k in range(3)], dst=img[mid:c1])
            if glare is not None:
                cx, cy, sx, sy = glare
                g = np.exp(-(((self._cols - cx) / sx) ** 2) - ((rows - cy) / sy) ** 2)
                g *= rows > horizon
                glow = np.asarray(g * a.glare_strength, np.float32)  # float32 already: no copy
                cv2.add(img[c0:c1], _three(glow), dst=img[c0:c1])
        if glare is not None and a.glitter_count > 0:
            n, (cx, cy, sx, sy) = a.glitter_count, glare
            rng = np.random.default_rng(int(t_s * 30) + 7)
            xs = np.clip(rng.normal(cx, sx * 1.2, n), 0, w - 1).astype(int)
            ys = np.clip(rng.normal(cy, sy * 1.2, n), 0, h - 1).astype(int)
            keep = ys > horizon[0, xs]
            img[ys[keep], xs[keep]] = 255.0

    def _glare(
        self, horizon: NDArray[np.float32], yaw_c: float
    ) -> tuple[float, float, float, float] | None:
        """The sun's glare on the water: its centre and spread (px), None when out of view."""
        a = self.appearance
        rel = math.atan2(math.sin(a.sun_azimuth_rad - yaw_c), math.cos(a.sun_azimuth_rad - yaw_c))
        if abs(rel) > 1.2:
            return None
        f, w, h = self.camera.focal_px, self._w, self._h
        cx = w / 2 + f * math.tan(rel)
        h0 = float(horizon.mean())
        cy = h0 + (h - h0) * (0.15 + 0.5 * min(1.0, a.sun_elevation_rad))
        return cx, cy, 60 + 80 * a.sun_elevation_rad, 40 + 60 * a.sun_elevation_rad

    def _to_u8(self, img: NDArray[np.float32], noise_index: int) -> U8:
        """The float frame with the sensor's noise, clipped and cast (truncated) to 8 bits."""
        up = np.empty(img.shape, np.uint8)
        noise = self._noise_u8[noise_index] if self.appearance.noise_std > 0 else None
        for c0 in range(0, self._h, _BAND_ROWS):
            c1 = min(self._h, c0 + _BAND_ROWS)
            band = img[c0:c1]
            if noise is not None:
                cv2.add(band, noise[c0:c1], dst=band)
            np.clip(band, 0, 255, out=band)
            up[c0:c1] = band  # numpy's float -> uint8 cast truncates, as astype does
        return up

    def _to_raw(self, up: U8) -> U8:
        if self.camera.mounting == Mounting.CW90:
            return np.asarray(cv2.rotate(up, cv2.ROTATE_90_COUNTERCLOCKWISE), np.uint8)
        if self.camera.mounting == Mounting.CCW90:
            return np.asarray(cv2.rotate(up, cv2.ROTATE_90_CLOCKWISE), np.uint8)
        return up

    def _to_ir(self, up: U8, truths: list[GroundTruth]) -> U8:
        """IR: the scene dim and grey, the reflective tape on the cap very bright."""
        grey = (cv2.cvtColor(up, cv2.COLOR_BGR2GRAY) * 0.35).astype(np.uint8)
        for gt in truths:
            x0, y0, x1, y1 = gt.box_norm
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            px, py = (cx + 1) / 2 * self._w, (1 - cy) / 2 * self._h
            rx, ry = max(1.0, (x1 - x0) / 4 * self._w), max(1.0, (y1 - y0) / 4 * self._h)
            cv2.ellipse(grey, (int(px), int(py)), (int(rx), int(ry)), 0, 0, 360, 245, -1)
        return grey

    # ------------------------------------------------------------------------------------------
    def _draw_shore(
        self, img: NDArray[np.float32], horizon: NDArray[np.floating[Any]], yaw_c: float
    ) -> None:
        f, w = self.camera.focal_px, self._w
        az = yaw_c + np.arctan((np.arange(w) - w / 2) / f)
        idx = ((az % (2 * math.pi)) / (2 * math.pi) * 3600).astype(int) % 3600
        height_px = 3 + 22 * self._shore_profile[idx]
        top = horizon - height_px[None, :]
        # only the rows the shore can reach (a boolean assignment over the whole frame ~2 ms)
        r0 = _row_clamp(np.floor(top.min()), self._h)
        r1 = _row_clamp(np.ceil(horizon.max()) + 1, self._h)
        band = (self._rows[r0:r1] >= top) & (self._rows[r0:r1] < horizon)
        img[r0:r1][band] = np.array(self.appearance.shore_bgr, np.float32) * self._gain

    def _scene_items(
        self, world: SimWorldState, yaw_c: float, pitch: float, roll: float, t_s: float
    ) -> list[tuple[float, str, tuple[object, ...]]]:
        cy_, sy_ = math.cos(yaw_c), math.sin(yaw_c)
        out: list[tuple[float, str, tuple[object, ...]]] = []

        def rel(n: float, e: float) -> tuple[float, float]:
            dn, de = n - world.apad.north_m, e - world.apad.east_m
            return dn * cy_ + de * sy_, -dn * sy_ + de * cy_

        for mus in world.amussels:
            if mus.mode.value == "docked" and mus.docked_dock != world.pan_dock_index:
                continue
            fwd, right = rel(mus.pose.north_m, mus.pose.east_m)
            if fwd < 0.2:
                continue
            out.append((fwd, "amussel", (mus, fwd, right, pitch, roll, t_s, world.wave_height_m)))
        for d in world.distractors:
            fwd, right = rel(d.north_m, d.east_m)
            if fwd < 0.3:
                continue
            out.append((fwd, "flat", (d.kind, d.hue_deg, d.radius_m, fwd, right, pitch, roll)))
        return out

    def _draw_flat(
        self,
        img: NDArray[np.float32],
        kind: str,
        hue_deg: float,
        radius_m: float,
        fwd: float,
        right: float,
        pitch: float,
        roll: float,
    ) -> None:
        p = self.camera.project(
            fwd, right, self.camera.mast_height_m, pitch_rad=pitch, roll_rad=roll
        )
        if p is None:
            return
        x, y, z = p
        rx = self.camera.focal_px * radius_m / z
        phi = math.atan2(self.camera.mast_height_m, max(fwd, 1e-3))
        ry = max(0.6, rx * math.sin(phi))
        if rx < 0.6 or not (-rx < x < self._w + rx and -ry < y < self._h + ry):
            return
        if kind == "lily_pad":
            color = np.array((40, 120 + hue_deg % 60, 60), np.float32) * self._gain
        else:  # debris: red to orange plastic, usually smaller and flatter than a cap
            hsv = np.array([[[int(hue_deg / 2) % 180, 210, 200]]], np.uint8)
            color = np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), np.float32)[0, 0] * self._gain
        cv2.ellipse(
            img, (int(x), int(y)), (max(1, int(rx)), max(1, int(ry))), 0, 0, 360, color.tolist(), -1
        )
        if kind == "lily_pad":
            cv2.ellipse(
                img,
                (int(x), int(y)),
                (max(1, int(rx)), max(1, int(ry))),
                0,
                -20,
                20,
                (self._water_rows[int(min(y, self._h - 1))]).tolist(),
                -1,
            )

    def _draw_amussel(
        self,
        img: NDArray[np.float32],
        mus: object,
        fwd: float,
        right: float,
        pitch: float,
        roll: float,
        t_s: float,
        wave_h: float,
    ) -> GroundTruth | None:
        from swarmdock.schemas.messages import SimAMussel

        assert isinstance(mus, SimAMussel)
        cam, a = self.camera, self.appearance
        cap_h, cap_r, cap_t = 0.10, 0.06, 0.05
        surface = -mus.pose.down_m  # height of the aMussel's water line above still water
        docked = mus.mode.value == "docked"
        if docked:
            surface = 0.0
        top = cap_h + surface if not docked else cap_h
        if mus.pose.down_m > cap_h - 0.01 and not docked and mus.mode.value != "surface":
            return None
        lens = cam.mast_height_m
        p_top = cam.project(fwd, right, lens - top, pitch_rad=pitch, roll_rad=roll)
        p_bot = cam.project(fwd, right, lens - (top - cap_t), pitch_rad=pitch, roll_rad=roll)
        p_wl = cam.project(fwd, right, lens - surface, pitch_rad=pitch, roll_rad=roll)
        if p_top is None or p_bot is None or p_wl is None:
            return None
        x, _, z = p_top
        rx = cam.focal_px * cap_r / z
        phi = math.atan2(lens - top, fwd)
        ry_disk = rx * math.sin(phi)
        cy = (p_top[1] + p_bot[1]) / 2
        ry = max(0.5, abs(p_bot[1] - p_top[1]) / 2 + ry_disk)
        if x + rx < 0 or x - rx > self._w or cy + ry < 0 or cy - ry > self._h:
            return None
        # wave crests in front hide the lower part of a far cap
        crest_m = 0.0
        if fwd > 2.5 and wave_h > 0:
            # crc32, not hash(): hash() of a str is salted per process (PYTHONHASHSEED)
            seed = (zlib.crc32(mus.amussel_id.encode()) % 997) * 0.37
            crest_m = max(0.0, 0.6 * wave_h * math.sin(2.1 * t_s + seed))
        cut_y = self._h + 10.0
        if crest_m > 0:
            p_c = cam.project(
                fwd - 0.3, right, lens - (surface + crest_m), pitch_rad=pitch, roll_rad=roll
            )
            if p_c is not None:
                cut_y = p_c[1]
        # reflection: a dim, smeared, less saturated copy below the water line
        refl = a.reflection_strength
        if refl > 0 and not docked:
            water_col = self._water_rows[int(np.clip(p_wl[1], 0, self._h - 1))]
            col = (1 - refl) * water_col + refl * 0.55 * np.array(
                a.cap_bgr, np.float32
            ) * self._gain
            cv2.ellipse(
                img,
                (int(x), int(p_wl[1] + ry * 1.2)),
                (max(1, int(rx * 0.9)), max(1, int(ry * 1.4))),
                0,
                0,
                360,
                col.tolist(),
                -1,
            )
        # neck / body between the water line and the cap
        body_col = np.array((60, 60, 55), np.float32) * self._gain
        if p_wl[1] > p_bot[1]:
            cv2.rectangle(
                img,
                (int(x - rx * 0.7), int(p_bot[1])),
                (int(x + rx * 0.7), int(p_wl[1])),
                body_col.tolist(),
                -1,
            )
        x0, x1 = int(max(0, x - rx - 2)), int(min(self._w, x + rx + 3))
        y0, y1 = int(max(0, cy - ry - 2)), int(min(self._h, cy + ry + 3))
        keep = img[y0:y1, x0:x1].copy() if cut_y < self._h else None
        cap = np.array(a.cap_bgr, np.float32) * self._gain
        centre = (int(round(x)), int(round(cy)))
        axes = (max(1, int(round(rx))), max(1, int(round(ry))))
        cv2.ellipse(img, centre, axes, 0, 0, 360, (cap * 0.65).tolist(), -1)  # shaded rim
        if axes[0] > 2:
            inner = (max(1, int(axes[0] * 0.75)), max(1, int(axes[1] * 0.7)))
            cv2.ellipse(
                img,
                (centre[0], centre[1] - max(0, axes[1] // 6)),
                inner,
                0,
                0,
                360,
                (np.minimum(cap * 1.05, 255)).tolist(),
                -1,
            )
            hl = (max(1, axes[0] // 4), max(1, axes[1] // 5))
            sun_dx = int(axes[0] * 0.35 * math.cos(a.sun_azimuth_rad))
            cv2.ellipse(
                img,
                (centre[0] + sun_dx, centre[1] - axes[1] // 3),
                hl,
                0,
                0,
                360,
                (200, 210, 255),
                -1,
            )
        visible = 1.0
        y_top, y_bot = cy - ry, cy + ry
        # the label where the rim's ellipse is drawn: OpenCV centres it on the pixel
        # ``centre`` (continuous coordinates: that pixel spans [k, k + 1)) and fills ``axes``
        # pixels either side (to stop 56 the label was the unrounded ellipse, ~0.5 px up and
        # left of the drawing and off by up to half a pixel more in each frame); the waterline
        # cut restores whole rows from ``cut`` down
        drawn_top, drawn_bot = centre[1] - axes[1], centre[1] + axes[1] + 1
        if keep is not None and cut_y < y_bot:
            cut = int(np.clip(cut_y, y0, y1))
            img[cut:y1, x0:x1] = keep[cut - y0 :, :]
            visible = float(np.clip((cut_y - y_top) / max(1e-6, 2 * ry), 0, 1))
            drawn_bot = max(drawn_top, min(drawn_bot, cut))
        if visible <= 0.05:
            return None
        bx0 = max(0.0, float(centre[0] - axes[0]))
        bx1 = min(float(self._w), float(centre[0] + axes[0] + 1))
        by0, by1 = max(0.0, float(drawn_top)), min(float(self._h), float(drawn_bot))
        if bx1 - bx0 < 1 or by1 - by0 < 1:
            return None
        return self._truth(mus.amussel_id, (bx0, by0, bx1, by1), fwd, visible)

    def _truth(
        self,
        amussel_id: str,
        box_up: tuple[float, float, float, float],
        dist: float,
        visible: float,
    ) -> GroundTruth:
        cam = self.camera
        W, H = cam.raw_width_px, cam.raw_height_px
        p0 = imaging.upright_px_to_raw(box_up[0], box_up[1], W, H, cam.mounting)
        p1 = imaging.upright_px_to_raw(box_up[2], box_up[3], W, H, cam.mounting)
        raw = (min(p0[0], p1[0]), min(p0[1], p1[1]), max(p0[0], p1[0]), max(p0[1], p1[1]))
        norm = imaging.raw_box_to_norm(raw, W, H, cam.mounting)
        return GroundTruth(
            amussel_id, raw, norm, ((norm[0] + norm[2]) / 2, (norm[1] + norm[3]) / 2), dist, visible
        )

    def dock_offset_px(self, world: SimWorldState) -> float:
        """Where the dock appears relative to the image centre (upright px, + = right)."""
        err = world.pan_angle_rad - dock_bearing_rad(world.pan_dock_index)
        err = math.atan2(math.sin(err), math.cos(err))
        return -self.camera.focal_px * math.tan(err)

    def _draw_dock(self, img: NDArray[np.float32], world: SimWorldState) -> None:
        tpl = self.template
        th, tw = tpl.shape[:2]
        cx = self._w / 2 + self.dock_offset_px(world)
        x0 = int(round(cx - tw / 2))
        y0 = self._h - th
        gain = self._gain
        # prongs: two dark funnels rising from the bottom on both sides of the slot
        for side in (-1, 1):
            bx = cx + side * 95
            pts = np.array(
                [
                    [bx - 18 * side, self._h],
                    [bx + 22 * side, self._h],
                    [bx + 8 * side, self._h - 95],
                    [bx - 2 * side, self._h - 95],
                ],
                np.int32,
            )
            cv2.fillConvexPoly(img, pts, (np.array((45, 48, 50), np.float32) * gain).tolist())
        xa, xb = max(0, x0), min(self._w, x0 + tw)
        if xb > xa:
            img[y0:, xa:xb] = tpl[:, xa - x0 : xb - x0].astype(np.float32) * gain


#: rows in each band of the per-pixel passes (a band of the three-channel float image is 480 kB)
_BAND_ROWS = 64


def _three(plane: NDArray[np.float32]) -> NDArray[np.float32]:
    """One float plane on the three channels, contiguous (the sums above are then plain
    element-wise ones, ~5x faster than numpy's broadcast of a channel)."""
    return np.asarray(cv2.merge([plane, plane, plane]), np.float32)


def _row_clamp(row: float, height: int) -> int:
    """A row index inside 0..height (a horizon far off the frame, even infinite, clamps)."""
    return int(np.clip(row, 0, height))
