"""Train and export the shipped single-class ``amussel`` detector (needs the ``train`` extra).

    pip install -e ".[train]"        # torch==2.13.0, CPU build
    python -m swarmdock.tools.train --out services/nn/models/amussel_det.onnx

The network is a small anchor-free, CenterNet-style detector in plain PyTorch: a 5-stage
conv/BN/ReLU backbone (stride 32), a 3-level top-down feature pyramid merged at stride 8, and a
head that predicts per cell an objectness logit and the box (centre offset, log size). It is
trained on frames from two renderers that share no code, both with domain randomisation: the
camera twin (``swarmdock.sim.render``) and the lake camera (``swarmdock.sim.lake``: physically
based water, random mast, tilt, roll and lens). Every frame is turned world-upright (so one model
serves every mounting: the service turns its crop upright too), cropped below a random share of
its top (0-30 %: no single horizon height is learnt) and resized to the input; photometric
augmentation (exposure, contrast, white balance, gamma, blur, noise, cutout) and mirror images
are drawn per batch.

The export wraps the decoding so the ONNX model has the Ultralytics YOLOv8 output layout,
``[1, 4 + classes, N]`` with (cx, cy, w, h) in input pixels and per-class scores; the detector
service runs it like any YOLOv8/YOLO11 export (NMS on the host).

``--from-onnx MODEL --size N --out OUT`` trains nothing: it exports a trained model's weights
again at another input size (``amussel_det_int8_384.onnx``, shipped beside the default since
stop 46: trained at 288 px, run at 384).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from rich.console import Console
from rich.progress import Progress, TextColumn
from torch import nn

from swarmdock.edge.mounting import upright
from swarmdock.runtime.frames import jpeg_round_trip
from swarmdock.schemas import imaging
from swarmdock.schemas.messages import Mounting
from swarmdock.services.nn.params import TRAINED_MODEL
from swarmdock.tools.dataset import Box, generate, generate_lake

STRIDE = 8


def cbr(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class TinyDet(nn.Module):
    """``width`` scales every stage's channels (1.0: 16-24-48-80-112, pyramid 56)."""

    def __init__(self, width: float = 1.0) -> None:
        super().__init__()
        c1, c2, c3, c4, c5, cp = (
            max(8, int(round(c * width / 8)) * 8) for c in (16, 24, 48, 80, 112, 56)
        )
        self.s1 = cbr(3, c1, 2)
        self.s2 = nn.Sequential(cbr(c1, c2, 2), cbr(c2, c2, 1))
        self.s3 = nn.Sequential(cbr(c2, c3, 2), cbr(c3, c3, 1))
        self.s4 = nn.Sequential(cbr(c3, c4, 2), cbr(c4, c4, 1))
        self.s5 = nn.Sequential(cbr(c4, c5, 2), cbr(c5, c5, 1))
        self.lat3, self.lat4, self.lat5 = (
            nn.Conv2d(c3, cp, 1),
            nn.Conv2d(c4, cp, 1),
            nn.Conv2d(c5, cp, 1),
        )
        self.head = nn.Sequential(cbr(cp, cp, 1), nn.Conv2d(cp, 5, 1))
        nn.init.constant_(self.head[1].bias[0], -4.0)  # start with low objectness everywhere

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c3 = self.s3(self.s2(self.s1(x)))
        c4 = self.s4(c3)
        c5 = self.s5(c4)
        p = self.lat4(c4) + F.interpolate(self.lat5(c5), scale_factor=2.0, mode="nearest")
        p = self.lat3(c3) + F.interpolate(p, scale_factor=2.0, mode="nearest")
        return self.head(p)  # [B, 5, H/8, W/8]


class YoloLayout(nn.Module):
    """Decodes the head into the YOLOv8 export layout [1, 5, N]: cx, cy, w, h, score."""

    def __init__(self, net: TinyDet, size: int) -> None:
        super().__init__()
        self.net = net
        g = size // STRIDE
        ys, xs = torch.meshgrid(torch.arange(g), torch.arange(g), indexing="ij")
        self.register_buffer("gx", xs.reshape(1, -1).float())
        self.register_buffer("gy", ys.reshape(1, -1).float())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.net(x)
        b = out.shape[0]
        out = out.reshape(b, 5, -1)
        score = torch.sigmoid(out[:, 0])
        cx = (self.gx + torch.sigmoid(out[:, 1])) * STRIDE
        cy = (self.gy + torch.sigmoid(out[:, 2])) * STRIDE
        w = torch.exp(out[:, 3].clamp(-4, 5)) * STRIDE
        h = torch.exp(out[:, 4].clamp(-4, 5)) * STRIDE
        return torch.stack([cx, cy, w, h, score], dim=1)


#: the ROI the shipped model runs on (upper share of the upright image dropped); training
#: crops at random between 0 and ROI_TRAIN_MAX so the model does not learn one horizon height
ROI_DROP_TOP = 0.1
ROI_TRAIN_MAX = 0.3


def _upright_sample(
    raw: np.ndarray, bxs: list[Box], mounting: Mounting
) -> tuple[np.ndarray, list[tuple[float, float, float, float]]]:
    """A raw frame and its raw-pixel boxes, turned world-upright."""
    h, w = raw.shape[:2]
    boxes = [(b.x_min, b.y_min, b.x_max, b.y_max) for b in bxs]
    return upright(raw, mounting), [imaging.raw_box_to_upright_px(b, w, h, mounting) for b in boxes]


#: frames per rendering job: each job has its own seed, so the set is the same whatever the
#: number of worker processes
CHUNK = 250


def jitter_hue_saturation(
    img: np.ndarray, rng: np.random.Generator, *, rgb: bool = False
) -> np.ndarray:
    """Hue turned by up to 10 deg (OpenCV's hue is 0..180), saturation scaled by 0.75-1.15:
    inside the red band, as caps vary. ``img`` is BGR, or RGB with ``rgb``."""
    to_hsv, back = (
        (cv2.COLOR_RGB2HSV, cv2.COLOR_HSV2RGB) if rgb else (cv2.COLOR_BGR2HSV, cv2.COLOR_HSV2BGR)
    )
    hsv = cv2.cvtColor(img, to_hsv).astype(np.int16)
    hsv[..., 0] = (hsv[..., 0] + int(rng.integers(-5, 6))) % 180
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(0.75, 1.15), 0, 255)
    return np.asarray(cv2.cvtColor(hsv.astype(np.uint8), back))


def _prepare(
    raw: np.ndarray,
    bxs: list[Box],
    quality: int,
    mounting: Mounting,
    size: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """One training sample: JPEG-coded as on the wire, turned upright, cropped (a random share
    of the top dropped; sometimes a zoomed-in window, so near caps cut by the frame's edge and
    far caps at more pixels are seen), resized to ``size``, hue and saturation jittered inside
    the red band; boxes in input pixels."""
    up, ubx = _upright_sample(jpeg_round_trip(raw, quality), bxs, mounting)
    h, w = up.shape[:2]
    drop = ROI_DROP_TOP if rng.random() < 0.3 else float(rng.uniform(0, ROI_TRAIN_MAX))
    x0, y0, x1, y1 = 0, int(round(h * drop)), w, h
    if rng.random() < 0.35:  # scale: a window of 45-100 % of the ROI's side
        k = float(rng.uniform(0.45, 1.0))
        cw, ch = int((x1 - x0) * k), int((y1 - y0) * k)
        x0 = int(rng.integers(0, x1 - cw + 1))
        y0 = y0 + int(rng.integers(0, y1 - y0 - ch + 1))
        x1, y1 = x0 + cw, y0 + ch
    crop = up[y0:y1, x0:x1]
    sx, sy = size / crop.shape[1], size / crop.shape[0]
    img = cv2.resize(crop, (size, size), interpolation=cv2.INTER_LINEAR)
    if rng.random() < 0.5:
        img = jitter_hue_saturation(img, rng)
    arr = []
    for bx0, by0, bx1, by1 in ubx:
        cx0, cy0 = max(bx0, x0), max(by0, y0)
        cx1, cy1 = min(bx1, x1), min(by1, y1)
        if cx1 - cx0 >= 1 and cy1 - cy0 >= 1:  # a cap cut by the window is labelled as seen
            arr.append([(cx0 - x0) * sx, (cy0 - y0) * sy, (cx1 - x0) * sx, (cy1 - y0) * sy])
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB), np.array(arr, np.float32).reshape(-1, 4)


def _render_chunk(
    job: tuple[str, int, int, int, float],
) -> list[tuple[np.ndarray, np.ndarray]]:
    source, count, seed, size, ball_share = job
    rng = np.random.default_rng(seed + 1)
    if source == "twin":
        frames = (
            (raw, bxs, q, Mounting.CW90) for raw, bxs, q in generate(count, seed, progress=False)
        )
    else:
        frames = (
            (raw, bxs, q, Mounting.UPRIGHT)
            for raw, bxs, q in generate_lake(count, seed, progress=False, ball_share=ball_share)
        )
    return [_prepare(raw, bxs, q, mnt, size, rng) for raw, bxs, q, mnt in frames]


def balls_note(share: float) -> str:
    """What a model's ``trained_on`` adds for a lake camera with round balls."""
    return f", {share:g} of its buoys round" if share else ""


def make_data(
    twin_count: int,
    lake_count: int,
    seed: int,
    size: int,
    workers: int = 2,
    ball_share: float = 0.0,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Render frames from both sources in ``workers`` processes (chunks of ``CHUNK`` frames,
    each seeded from ``seed``, its source and its index) and prepare them (``_prepare``);
    ``ball_share``: the lake camera's buoys drawn round (``render_lake``)."""
    jobs = []
    for source, count, base in (("twin", twin_count, seed), ("lake", lake_count, seed + 500_000)):
        for k, start in enumerate(range(0, count, CHUNK)):
            jobs.append((source, min(CHUNK, count - start), base + 7919 * k, size, ball_share))
    imgs = np.zeros((twin_count + lake_count, size, size, 3), np.uint8)
    boxes: list[np.ndarray] = []
    ctx = multiprocessing.get_context("spawn")  # torch's threads and fork do not mix
    with ctx.Pool(workers) as pool, Progress(transient=True) as bar:
        task = bar.add_task("rendering training frames", total=len(imgs))
        for chunk in pool.imap(_render_chunk, jobs):
            for img, bx in chunk:
                imgs[len(boxes)] = img
                boxes.append(bx)
            bar.advance(task, len(chunk))
    return imgs, boxes


def augment(x: torch.Tensor) -> torch.Tensor:
    """Photometric augmentation of a float batch in [0, 1]: exposure, contrast, white balance,
    gamma, blur, noise, cutout (geometry is left to the flip and the random ROI)."""
    b = x.shape[0]
    x = x * (0.6 + 0.8 * torch.rand(b, 1, 1, 1)) * (0.85 + 0.3 * torch.rand(b, 3, 1, 1))
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * (0.7 + 0.6 * torch.rand(b, 1, 1, 1)) + mean
    x = x.clamp(1e-4, 1) ** (0.7 + 0.6 * torch.rand(b, 1, 1, 1))
    blur = torch.rand(b) < 0.2
    if blur.any():
        x[blur] = F.avg_pool2d(x[blur], 3, 1, 1, count_include_pad=False)
    x = x + torch.randn_like(x) * (0.03 * torch.rand(b, 1, 1, 1))
    for k in torch.nonzero(torch.rand(b) < 0.3).ravel().tolist():  # cutout: a grey patch
        s = x.shape[-1]
        cw, ch = int(torch.randint(8, s // 4, (1,))), int(torch.randint(8, s // 4, (1,)))
        cx, cy = int(torch.randint(0, s - cw, (1,))), int(torch.randint(0, s - ch, (1,)))
        x[k, :, cy : cy + ch, cx : cx + cw] = float(torch.rand(1))
    return x.clamp(0, 1)


def targets(boxes: list[np.ndarray], size: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = size // STRIDE
    heat = np.zeros((len(boxes), g, g), np.float32)
    reg = np.zeros((len(boxes), 4, g, g), np.float32)
    mask = np.zeros((len(boxes), g, g), np.float32)
    yy, xx = np.mgrid[0:g, 0:g]
    for k, bx in enumerate(boxes):
        for x0, y0, x1, y1 in bx:
            x0, y0 = max(0.0, x0), max(0.0, y0)
            x1, y1 = min(float(size), x1), min(float(size), y1)
            w, h = x1 - x0, y1 - y0
            if w < 1 or h < 1:
                continue
            cx, cy = (x0 + x1) / 2 / STRIDE, (y0 + y1) / 2 / STRIDE
            j, i = min(g - 1, int(cx)), min(g - 1, int(cy))
            sigma = max(0.5, 0.15 * math.hypot(w, h) / STRIDE)
            heat[k] = np.maximum(heat[k], np.exp(-((xx - j) ** 2 + (yy - i) ** 2) / (2 * sigma**2)))
            heat[k, i, j] = 1.0
            reg[k, :, i, j] = (cx - j, cy - i, math.log(w / STRIDE), math.log(h / STRIDE))
            mask[k, i, j] = 1.0
    return torch.from_numpy(heat), torch.from_numpy(reg), torch.from_numpy(mask)


def loss_fn(
    out: torch.Tensor, heat: torch.Tensor, reg: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    p = torch.sigmoid(out[:, 0]).clamp(1e-4, 1 - 1e-4)
    pos = heat.eq(1).float()
    neg_w = (1 - heat) ** 4
    focal = -(pos * (1 - p) ** 2 * torch.log(p) + (1 - pos) * neg_w * p**2 * torch.log(1 - p))
    n_pos = pos.sum().clamp(min=1.0)
    l_obj = focal.sum() / n_pos
    off = torch.sigmoid(out[:, 1:3])
    l_off = (torch.abs(off - reg[:, 0:2]).sum(1) * mask).sum() / n_pos
    l_size = (torch.abs(out[:, 3:5] - reg[:, 2:4]).sum(1) * mask).sum() / n_pos
    return l_obj + l_off + 0.5 * l_size


def export_onnx(
    module: nn.Module,
    dummy: torch.Tensor,
    out: Path,
    *,
    inputs: list[str],
    outputs: list[str],
    meta: dict[str, str],
    dynamic_axes: dict[str, dict[int, str]] | None = None,
) -> None:
    """``module`` to ONNX (opset 17, the TorchScript exporter) with ``meta`` as its metadata,
    which the service reads."""
    import onnx

    out.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(
        module,
        (dummy,),
        str(out),
        input_names=inputs,
        output_names=outputs,
        dynamic_axes=dynamic_axes,
        opset_version=17,
        dynamo=False,
    )
    model = onnx.load(str(out))
    for k, v in meta.items():
        p = model.metadata_props.add()
        p.key, p.value = k, v
    onnx.save(model, str(out))


def train_mode(net: nn.Module, *, frozen_bn: bool) -> None:
    """``net`` in training mode, its batch norms kept in eval mode (their running statistics
    used and left alone) when ``frozen_bn``."""
    net.train()
    if frozen_bn:
        for mod in net.modules():
            if isinstance(mod, nn.BatchNorm2d):
                mod.eval()


def fit(
    net: TinyDet,
    imgs: np.ndarray,
    boxes: list[np.ndarray],
    *,
    epochs: int,
    lr: float,
    batch: int,
    size: int,
    frozen_bn: bool = False,
    pct_start: float = 0.15,
    t0: float | None = None,
) -> None:
    """Train ``net`` on prepared samples (``_prepare``): AdamW on a one-cycle schedule, mirror
    images and :func:`augment` per batch, a progress bar and a line per epoch. ``frozen_bn``
    keeps the batch-norm statistics (and so a loaded model's fused layers) as they are: what a
    fine-tune on a few hundred frames needs."""
    t0 = time.time() if t0 is None else t0
    heat, reg, mask = targets(boxes, size)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    steps = epochs * math.ceil(len(imgs) / batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=lr, total_steps=steps, pct_start=pct_start
    )
    x_all = torch.from_numpy(imgs).permute(0, 3, 1, 2)  # uint8 NCHW
    with Progress(
        *Progress.get_default_columns(),
        TextColumn("loss {task.fields[loss]:.4f}"),
        console=Console(stderr=True),
    ) as bar:
        task = bar.add_task("training", total=steps, loss=float("nan"))
        for epoch in range(epochs):
            train_mode(net, frozen_bn=frozen_bn)
            perm = torch.randperm(len(imgs))
            total = 0.0
            for s in range(0, len(imgs), batch):
                idx = perm[s : s + batch]
                x = x_all[idx].float() / 255.0
                h, r, mk = heat[idx], reg[idx], mask[idx]
                if torch.rand(1).item() < 0.5:  # an upright mirror image is a valid view
                    x, h, r, mk = x.flip(3), h.flip(2), r.flip(3), mk.flip(2)
                    r = r.clone()
                    r[:, 0] = torch.where(mk > 0, 1.0 - r[:, 0] - 1e-3, r[:, 0])
                x = augment(x)
                loss = loss_fn(net(x.clamp(0, 1)), h, r, mk)
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                total += loss.item() * len(idx)
                bar.update(task, advance=1, loss=loss.item())
            bar.console.print(
                f"epoch {epoch + 1}/{epochs} loss {total / len(imgs):.4f} "
                f"({time.time() - t0:.0f} s)"
            )
    net.eval()


class NotOurModel(ValueError):
    """An ONNX detector that :func:`load_onnx` cannot put back into a :class:`TinyDet`."""


def read_onnx(path: Path) -> tuple[Any, dict[str, str]]:
    """An ONNX model and its metadata, or :class:`NotOurModel` naming the file."""
    import onnx

    try:
        model = onnx.load(str(path))
    except Exception as exc:  # onnx raises its own DecodeError, OSError, ...
        raise NotOurModel(f"{path}: not a readable ONNX model ({exc})") from None
    return model, {p.key: p.value for p in model.metadata_props}


def load_weights(net: nn.Module, model: Any, path: Path) -> nn.Module:
    """Put an exported model's weights back into ``net``, the module it was exported from, and
    return it in eval mode. The export folds each batch norm into the convolution before it, so
    the weights go to the convolutions (and linear layers) and each batch norm becomes the
    identity plus that convolution's bias: train it with its batch norms frozen (``fit``'s
    ``frozen_bn``), or its batch statistics replace the folded ones."""
    from onnx import numpy_helper

    modules = dict(net.named_modules())
    weights = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    kinds = {"Conv": nn.Conv2d, "Gemm": nn.Linear}
    loaded = set()
    for node in model.graph.node:
        if node.op_type not in kinds:
            continue
        # /net/s2/s2.0/s2.0.0/Conv -> s2.0.0 (the layer's path in the exported module's net)
        name = node.name.split("/")[-2] if node.name.count("/") >= 2 else ""
        layer = modules.get(name)
        if not isinstance(layer, kinds[node.op_type]) or len(node.input) < 3:
            raise NotOurModel(f"{path}: layer {node.name!r} is not one of {type(net).__name__}'s")
        w, b = (torch.from_numpy(weights[k].copy()) for k in node.input[1:3])
        if w.shape != layer.weight.shape:
            raise NotOurModel(
                f"{path}: {node.name!r} has shape {tuple(w.shape)}, not {tuple(layer.weight.shape)}"
            )
        with torch.no_grad():
            layer.weight.copy_(w)
            if layer.bias is not None:
                layer.bias.copy_(b)
            else:  # folded: the batch norm after it (cbr: conv, bn, relu) carries the bias
                parent, idx = name.rsplit(".", 1)
                bn = modules[parent][int(idx) + 1]  # type: ignore[index]
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0)
                bn.weight.fill_(math.sqrt(1.0 + bn.eps))
                bn.bias.copy_(b)
        loaded.add(name)
    expected = {n for n, mod in modules.items() if isinstance(mod, (nn.Conv2d, nn.Linear))}
    if loaded != expected:
        raise NotOurModel(f"{path}: layers missing: {sorted(expected - loaded)}")
    return net.eval()


def load_onnx(path: Path) -> tuple[TinyDet, dict[str, str]]:
    """A detector this script exported, back as a :class:`TinyDet` (eval mode; see
    :func:`load_weights`), and its metadata."""
    model, meta = read_onnx(path)
    if "width" not in meta or meta.get("layout") != "yolov8":
        raise NotOurModel(
            f"{path}: not a detector made by swarmdock.tools.train (its metadata has no "
            "'width', or its layout is not yolov8); only those can be fine-tuned"
        )
    net = TinyDet(float(meta["width"]))
    load_weights(net, model, path)
    return net, meta


def export_detector(net: TinyDet, size: int, out: Path, meta: dict[str, str]) -> None:
    """The detector ``net`` to ONNX at a ``size`` px input, as the service reads it (the YOLOv8
    layout, ``images`` -> ``output0``) with ``meta``."""
    export_onnx(
        YoloLayout(net, size).eval(),
        torch.zeros(1, 3, size, size),
        out,
        inputs=["images"],
        outputs=["output0"],
        meta=meta,
    )


def reexport(src: Path, out: Path, size: int) -> dict[str, str]:
    """A detector this script trained, exported again at another input ``size``: the network
    is fully convolutional (its head one cell per stride-8 square), so the same weights run on
    a finer grid of the same ROI, and a far cap covers more cells (stop 46: trained at 288 px,
    shipped beside the default at 384). Training's zoomed crops (45-100 % windows resized to
    the input) showed it caps up to ~2.2x the size a 288 px ROI gives, so 384 (1.33x) stays
    inside what it saw.
    ``src`` and ``out`` may be one file. Returns the metadata written."""
    net, meta = load_onnx(src)
    was = meta.get("trained_at", meta.get("imgsz", "[288, 288]"))
    meta = {**meta, "imgsz": f"[{size}, {size}]", "trained_at": was}
    export_detector(net, size, out, meta)
    return meta


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--out", type=Path, help=f"the ONNX file to write (training: default {TRAINED_MODEL.name})"
    )
    ap.add_argument("--size", type=int, default=288, help="input size (square), multiple of 32")
    ap.add_argument("--twin-count", type=int, default=2500, help="camera-twin training frames")
    ap.add_argument("--lake-count", type=int, default=10000, help="lake-camera training frames")
    ap.add_argument(
        "--seed", type=int, default=1000, help="training-set seed (keep it off eval seeds)"
    )
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--threads", type=int, default=2, help="torch threads for training")
    ap.add_argument("--workers", type=int, default=2, help="processes rendering the frames")
    ap.add_argument("--width", type=float, default=1.34, help="channel multiplier of the network")
    ap.add_argument(
        "--lake-ball-share",
        type=float,
        default=0.0,
        help="share of the lake camera's buoys drawn as round balls (0: the shipped detector's "
        "frames, every ball a squat drum; the verifier pair's second member was mined on 0.25)",
    )
    ap.add_argument(
        "--score-threshold",
        type=float,
        default=0.5,
        help="decision threshold written into the model's metadata (the service's default); "
        "choose it on your own held-out frames with `swarmdock eval-detector --threshold`",
    )
    ap.add_argument(
        "--from-onnx",
        type=Path,
        metavar="MODEL",
        help="train nothing: export MODEL's weights again at --size (see reexport)",
    )
    args = ap.parse_args()
    if args.from_onnx is not None:
        if args.out is None:  # (never the shipped float model by default)
            ap.error("--from-onnx needs --out")
        if args.size % 32:
            ap.error(f"--size {args.size}: a multiple of 32")
        try:
            reexport(args.from_onnx, args.out, args.size)
        except (NotOurModel, OSError, ValueError) as exc:
            print(f"train: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
        print(f"exported {args.out} at {args.size} px from {args.from_onnx}")
        return
    if not 0.0 <= args.lake_ball_share <= 0.5:
        ap.error(f"--lake-ball-share {args.lake_ball_share}: 0 to 0.5 (half the buoys are cans)")
    args.out = args.out or TRAINED_MODEL
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    t0 = time.time()
    imgs, boxes = make_data(
        args.twin_count,
        args.lake_count,
        args.seed,
        args.size,
        args.workers,
        ball_share=args.lake_ball_share,
    )
    print(f"rendered {len(imgs)} training frames in {time.time() - t0:.0f} s", flush=True)
    net = TinyDet(args.width)
    fit(net, imgs, boxes, epochs=args.epochs, lr=args.lr, batch=args.batch, size=args.size, t0=t0)
    meta = {
        "layout": "yolov8",
        "names": "{0: 'amussel'}",
        "channels": "rgb",
        "scale": "0.00392156862745098",
        "roi_drop_top": str(ROI_DROP_TOP),
        "roi_drop_max": str(ROI_TRAIN_MAX),
        "orientation": "upright",
        "score_threshold": str(args.score_threshold),
        "interpolation": "linear",
        "imgsz": f"[{args.size}, {args.size}]",
        "trained_on": f"swarmdock camera twin {args.twin_count} + lake camera "
        f"{args.lake_count} frames, seed {args.seed}" + balls_note(args.lake_ball_share),
        "epochs": str(args.epochs),
        "width": str(args.width),
    }
    export_detector(net, args.size, args.out, meta)
    print(
        f"exported {args.out} ({args.out.stat().st_size / 1e6:.2f} MB) in {time.time() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
