"""The frame codec: encoding and decoding of frame payloads (the image bytes that travel with a
FrameHeader), used by the camera, every detector, the dashboard and the tools alike."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from swarmdock.schemas.errors import DecodeError
from swarmdock.schemas.messages import BoxNorm, DetectionSource, FrameHeader, ImageEncoding

if TYPE_CHECKING:
    from swarmdock.runtime.service import Runtime


class _Found(Protocol):
    @property
    def ex_norm(self) -> float: ...
    @property
    def ey_norm(self) -> float: ...
    @property
    def score(self) -> float: ...
    @property
    def box_norm(self) -> tuple[float, float, float, float]: ...


def encode_jpeg(image: NDArray[np.uint8], quality: int = 85) -> bytes:
    """A BGR (or mono) image as JPEG bytes, the frames' payload encoding."""
    ok, buf = cv2.imencode(".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError(f"JPEG encoding of a {image.shape} image failed")
    return bytes(buf.tobytes())


def jpeg_round_trip(image: NDArray[np.uint8], quality: int) -> NDArray[np.uint8]:
    """``image`` as a JPEG camera's consumer sees it: encoded at ``quality`` and decoded
    (training, calibration and mining see the frames the wire carries)."""
    buf = np.frombuffer(encode_jpeg(image, quality), np.uint8)
    flag = cv2.IMREAD_COLOR if image.ndim == 3 else cv2.IMREAD_GRAYSCALE
    return np.asarray(cv2.imdecode(buf, flag), np.uint8)


_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def jpeg_size(payload: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's frame header, read without decoding (None: not found)."""
    if payload[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 <= len(payload):
        if payload[i] != 0xFF:
            return None
        marker = payload[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        length = int.from_bytes(payload[i + 2 : i + 4], "big")
        if marker in _SOF:
            h = int.from_bytes(payload[i + 5 : i + 7], "big")
            w = int.from_bytes(payload[i + 7 : i + 9], "big")
            return w, h
        i += 2 + length
    return None


class SharedDecodes:
    """The last JPEG this process decoded in each colour mode, for its next consumer of the
    same bytes.

    In a composed process the hue detector, the network and the alignment take the same frame
    and each decoded it: ~3 ms of a core each here, for the same pixels. A JPEG's decode
    depends only on its bytes, so a consumer whose payload equals the last one decoded (the
    bytes compared, not a header) gets that image, read-only (raw frames are read-only
    views too, so no consumer writes into its frame). One lock: a second consumer of a frame
    that is being decoded waits for that decode instead of doing it again."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        #: per imdecode flag (colour frames, grey IR frames): the last payload and its image
        self._last: dict[int, tuple[bytes, NDArray[np.uint8]]] = {}
        self.decodes = 0
        self.shared = 0

    def decode(self, payload: bytes, flags: int) -> NDArray[np.uint8] | None:
        with self._lock:
            hit = self._last.get(flags)
            if hit is not None and hit[0] == payload:
                self.shared += 1
                return hit[1]
            decoded = cv2.imdecode(np.frombuffer(payload, np.uint8), flags)
            self.decodes += 1
            if decoded is None:
                return None
            img = np.asarray(decoded, np.uint8)
            img.flags.writeable = False
            self._last[flags] = (bytes(payload), img)
            return img


#: the process's shared decodes (every :func:`decode_image` goes through it)
DECODED = SharedDecodes()


def decode_image(header: FrameHeader, payload: bytes) -> NDArray[np.uint8]:
    """The frame as an OpenCV image (read-only), or :class:`DecodeError` saying what is wrong.
    A JPEG whose own size differs from its header's is refused before it is decoded (no
    decompression bomb behind a small header)."""
    if header.encoding == ImageEncoding.JPEG:
        size = jpeg_size(payload)
        if size is None:
            raise DecodeError(
                "FrameHeader", f"{len(payload)} bytes are not a JPEG with a frame header"
            )
        if size != (header.width_px, header.height_px):
            raise DecodeError(
                "FrameHeader",
                f"JPEG is {size[0]}x{size[1]}, header says {header.width_px}x{header.height_px}",
            )
        img = DECODED.decode(
            payload, cv2.IMREAD_GRAYSCALE if header.channel == "ir" else cv2.IMREAD_COLOR
        )
        if img is None:
            raise DecodeError("FrameHeader", f"{len(payload)} bytes are not a decodable JPEG")
    else:
        channels = 3 if header.encoding == ImageEncoding.BGR8 else 1
        want = header.width_px * header.height_px * channels
        if len(payload) != want:
            raise DecodeError(
                "FrameHeader",
                f"{header.encoding.value} frame of "
                f"{header.width_px}x{header.height_px} needs {want} bytes, got {len(payload)}",
            )
        shape = (
            (header.height_px, header.width_px, 3)
            if channels == 3
            else (header.height_px, header.width_px)
        )
        img = np.frombuffer(payload, np.uint8).reshape(shape)
    if img.shape[0] != header.height_px or img.shape[1] != header.width_px:
        raise DecodeError(
            "FrameHeader",
            f"image is {img.shape[1]}x{img.shape[0]}, header says "
            f"{header.width_px}x{header.height_px}",
        )
    return np.asarray(img, np.uint8)


def frame_stream(rt: Runtime, key: str) -> Iterator[tuple[FrameHeader, NDArray[np.uint8]]]:
    """Yield (header, image) for the newest frame on ``key`` each time one arrives, until the
    service stops. Latest-only: frames that arrive while the caller is busy are dropped, so a
    slow consumer never lags. Undecodable frames are counted, logged and skipped."""
    inbox = rt.bus.subscribe(FrameHeader, key, latest_only=True, frames=True)
    while not rt.stop.is_set():
        rt.bus.wait(0.2)
        got = inbox.latest()
        if got is None:
            continue
        try:
            image = decode_image(got.message, got.payload)
        except DecodeError as exc:
            rt.bus.counters.reject(key, str(exc))
            rt.log.warning("rejected frame", extra={"fields": {"key": key, "reason": str(exc)}})
            continue
        yield got.message, image


def detection_fields(
    source: DetectionSource, header: FrameHeader, found: _Found | None, processing_s: float
) -> dict[str, Any]:
    """The Detection fields for one frame's result (``found`` has ex/ey/box_norm/score)."""
    fields: dict[str, Any] = dict(
        source=source,
        frame_seq=header.seq,
        detected=found is not None,
        pan_moving=header.pan_moving,
        processing_s=processing_s,
    )
    if found is not None:
        b = found.box_norm
        fields.update(
            ex_norm=found.ex_norm,
            ey_norm=found.ey_norm,
            score=found.score,
            box=BoxNorm(x_min=b[0], y_min=b[1], x_max=b[2], y_max=b[3]),
        )
    return fields
