"""Train and export the shipped verifier, the network detector's second look (``train`` extra).

    pip install -e ".[train]"        # torch==2.13.0, CPU build
    python -m swarmdock.tools.train_verifier --out services/nn/models/amussel_verify.onnx

The detector (``swarmdock.tools.train``) sees the frame shrunk to its 288 px input, where a
10 px cap is ~4 px and a red board or buoy looks much like it. The verifier looks again at
each of its candidate boxes on a patch of the frame at the camera's own resolution
(``swarmdock.services.nn.detector.verifier_patch``: 2.5x the box's side, 40 px square).

Its training set is mined, not drawn: frames from both of the detector's renderers (the
camera twin and the lake camera, on seeds the detector never trained on) go through the
shipped detector as the service runs it (JPEG-coded as on the wire, its horizon ROI, a low
threshold), and each candidate is labelled by the truth: a cap when its centre is on a cap's
box (grown as ``eval-detector`` scores a correct detection), not a cap when it is not within
a cap's size of any cap; candidates in between are left out. Each cap's own box, jittered, adds two more positives
(caps the detector missed, and boxes not quite centred). So the negatives are what the
detector really fires on: buoys, debris, glare, the aPad's prongs.

A small conv net (six conv / batch-norm / ReLU layers, three of stride 2, global average
pooling, one logit) learns them with weighted binary cross-entropy, the detector's photometric
augmentation, hue jitter inside the red band and mirror images. The export takes ``patches``
``[N, 3, 40, 40]`` (RGB in [0, 1]) to ``score`` ``[N]``; its metadata carries the patch geometry,
the candidate rule and the decision threshold on the combined score (the geometric mean of
both stages), which ``swarmdock nn`` and ``eval-detector`` read.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from rich.console import Console
from rich.progress import Progress, TextColumn
from torch import nn

from swarmdock.runtime.frames import jpeg_round_trip
from swarmdock.schemas.messages import Mounting
from swarmdock.services.nn.detector import OnnxDetector, verifier_patch
from swarmdock.services.nn.params import SHIPPED_VERIFIER, TRAINED_MODEL
from swarmdock.tools.dataset import generate, generate_lake
from swarmdock.tools.evaluate import centre_hits
from swarmdock.tools.train import (
    CHUNK,
    NotOurModel,
    augment,
    balls_note,
    cbr,
    export_onnx,
    jitter_hue_saturation,
    load_weights,
    read_onnx,
    train_mode,
)
from swarmdock.tools.verifier_pair import PairError, is_pair, members, meta_of

PATCH_PX = 40
CONTEXT = 2.5
#: what the first stage hands on: boxes of at least this score, at most this many a frame
#: (the best four: on the held-out sets the frame rates are those of eight, at half the
#: worst-case time)
CANDIDATE_THRESHOLD = 0.1
MAX_CANDIDATES = 4
#: mining's own first-stage cut and count, beyond the service's so the verifier sees more
MINE_THRESHOLD = 0.05
MINE_CANDIDATES = 8


class Verifier(nn.Module):
    def __init__(self, width: float = 1.0) -> None:
        super().__init__()
        c1, c2, c3 = (int(round(c * width)) for c in (24, 48, 96))
        self.features = nn.Sequential(
            cbr(3, c1, 1), cbr(c1, c1, 2), cbr(c1, c2, 1), cbr(c2, c2, 2), cbr(c2, c3, 1),
            cbr(c3, c3, 2),
        )  # fmt: skip
        self.fc = nn.Linear(c3, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.features(x).mean(dim=(2, 3)))[:, 0]  # logits [N]


class Scores(nn.Module):
    def __init__(self, net: Verifier) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(x))


def mine_frame(
    net: OnnxDetector,
    frame: np.ndarray,
    caps: list[Any],
    mounting: Mounting,
    rng: np.random.Generator,
    patches: list[np.ndarray],
    labels: list[int],
) -> None:
    """One frame's labelled patches (module doc): the detector's candidates, a cap when on a
    cap's box, not one when not within a cap's size of any; and each cap's own box, jittered,
    twice."""

    def add(box: tuple[float, float, float, float], y: int) -> None:
        patches.append(verifier_patch(frame, box, mounting, size_px=PATCH_PX, context=CONTEXT))
        labels.append(y)

    for d in net.detect_all(frame, mounting)[:MINE_CANDIDATES]:
        if any(centre_hits(d.box_raw_px, c) for c in caps):
            add(d.box_raw_px, 1)
        elif not any(centre_hits(d.box_raw_px, c, margin=1.0) for c in caps):
            add(d.box_raw_px, 0)
    for c in caps:  # the cap's own box, shifted and scaled a little
        for _ in range(2):
            side = max(c.x_max - c.x_min, c.y_max - c.y_min)
            cx = (c.x_min + c.x_max) / 2 + rng.uniform(-0.2, 0.2) * side
            cy = (c.y_min + c.y_max) / 2 + rng.uniform(-0.2, 0.2) * side
            k = rng.uniform(0.8, 1.25) / 2
            bw, bh = (c.x_max - c.x_min) * k, (c.y_max - c.y_min) * k
            add((cx - bw, cy - bh, cx + bw, cy + bh), 1)


def _mine_chunk(job: tuple[str, int, int, str, float]) -> tuple[np.ndarray, np.ndarray]:
    source, count, seed, detector, ball_share = job
    net = OnnxDetector(detector, threads=1, score_threshold=MINE_THRESHOLD)
    rng = np.random.default_rng(seed + 3)
    if source == "twin":
        frames = ((r, b, q, Mounting.CW90) for r, b, q in generate(count, seed, progress=False))
    else:
        frames = (
            (r, b, q, Mounting.UPRIGHT)
            for r, b, q in generate_lake(count, seed, progress=False, ball_share=ball_share)
        )
    patches: list[np.ndarray] = []
    labels: list[int] = []
    for raw, caps, quality, mounting in frames:
        mine_frame(net, jpeg_round_trip(raw, quality), caps, mounting, rng, patches, labels)
    return (
        np.array(patches, np.uint8).reshape(-1, PATCH_PX, PATCH_PX, 3),
        np.array(labels, np.float32),
    )


def mine(
    twin_count: int,
    lake_count: int,
    seed: int,
    workers: int = 2,
    *,
    detector: Path = TRAINED_MODEL,
    ball_share: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Candidates of ``detector`` (the shipped float one) on freshly rendered frames, labelled
    (module doc); ``ball_share``: the lake camera's buoys drawn round (``render_lake``)."""
    det, b = str(detector), ball_share
    jobs = [("lake", min(CHUNK, lake_count - s), seed + 7919 * k, det, b)
            for k, s in enumerate(range(0, lake_count, CHUNK))]  # fmt: skip
    jobs += [("twin", min(CHUNK, twin_count - s), seed + 1_000_000 + 7919 * k, det, b)
             for k, s in enumerate(range(0, twin_count, CHUNK))]  # fmt: skip
    patches, labels = [], []
    ctx = multiprocessing.get_context("spawn")  # torch's threads and fork do not mix
    with ctx.Pool(workers) as pool, Progress(transient=True) as bar:
        task = bar.add_task("rendering and mining frames", total=twin_count + lake_count)
        for (p, y), (_, count, *_) in zip(pool.imap(_mine_chunk, jobs), jobs, strict=True):
            patches.append(p)
            labels.append(y)
            bar.advance(task, count)
    return np.concatenate(patches), np.concatenate(labels)


def _hue_jitter(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Half the RGB patches' hue turned by up to 10 deg, saturation scaled by 0.75-1.15."""
    out = x.copy()
    for k in np.nonzero(rng.random(len(x)) < 0.5)[0]:
        out[k] = jitter_hue_saturation(x[k], rng, rgb=True)
    return out


def fit_verifier(
    net: Verifier,
    patches: np.ndarray,
    labels: np.ndarray,
    *,
    epochs: int,
    lr: float,
    batch: int,
    rng: np.random.Generator,
    frozen_bn: bool = False,
    t0: float | None = None,
) -> float:
    """Train ``net`` on labelled patches (weighted binary cross-entropy, hue jitter, mirror
    images, the detector's augmentation); the last epoch's mean loss. ``frozen_bn`` as
    ``train.fit``'s."""
    t0 = time.time() if t0 is None else t0
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    per_epoch = max(1, len(labels) // batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=lr, total_steps=epochs * per_epoch, pct_start=0.15
    )
    share = float(labels.mean())
    pos_weight = torch.tensor((1 - share) / share)  # caps and not-caps weigh the same
    total = 0.0
    with Progress(
        *Progress.get_default_columns(),
        TextColumn("loss {task.fields[loss]:.4f}"),
        console=Console(stderr=True),
    ) as bar:
        task = bar.add_task("training the verifier", total=epochs * per_epoch, loss=float("nan"))
        for epoch in range(epochs):
            train_mode(net, frozen_bn=frozen_bn)
            perm = rng.permutation(len(labels))
            total = 0.0
            for s in range(per_epoch):
                idx = perm[s * batch : (s + 1) * batch]
                x = torch.from_numpy(_hue_jitter(patches[idx], rng)).permute(0, 3, 1, 2)
                x = x.float() / 255.0
                if rng.random() < 0.5:  # an upright mirror image is a valid view
                    x = x.flip(3)
                logits = net(augment(x))
                loss = F.binary_cross_entropy_with_logits(
                    logits, torch.from_numpy(labels[idx]), pos_weight=pos_weight
                )
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                total += loss.item()
                bar.update(task, advance=1, loss=loss.item())
            bar.console.print(
                f"verifier epoch {epoch + 1}/{epochs} loss {total / per_epoch:.4f} "
                f"({time.time() - t0:.0f} s)"
            )
    net.eval()
    return total / per_epoch


def load_verifier(path: Path) -> tuple[Verifier, dict[str, str]]:
    """A verifier this script exported, back as a :class:`Verifier` (eval mode), and its
    metadata (``train.load_weights``)."""
    model, meta = read_onnx(path)
    if is_pair(meta):
        raise NotOurModel(f"{path}: a verifier pair, not one verifier (load_verifiers)")
    return _verifier_of(model, meta, path)


def load_verifiers(path: Path) -> tuple[list[tuple[Verifier, dict[str, str]]], float | None]:
    """The verifier in ``path`` as networks to train: itself, or a pair's two members
    (``verifier_pair``), each with its own metadata; and the pair's decision threshold (None for
    one verifier), at which the members are paired again."""
    model, meta = read_onnx(path)
    if not is_pair(meta):
        return [_verifier_of(model, meta, path)], None
    try:
        singles = members(model)
    except PairError as exc:
        raise NotOurModel(f"{path}: {exc}") from None
    nets = [_verifier_of(m, meta_of(m), path) for m in singles]
    return nets, float(meta["score_threshold"])


def _verifier_of(model: Any, meta: dict[str, str], path: Path) -> tuple[Verifier, dict[str, str]]:
    if "patch_px" not in meta or "width" not in meta:
        raise NotOurModel(
            f"{path}: not a verifier made by swarmdock.tools.train_verifier (its metadata has "
            "no 'patch_px' or 'width')"
        )
    if int(meta["patch_px"]) != PATCH_PX or float(meta.get("context", CONTEXT)) != CONTEXT:
        raise NotOurModel(f"{path}: its patches are not {PATCH_PX} px at {CONTEXT}x context")
    net = Verifier(float(meta["width"]))
    load_weights(net, model, path)
    return net, meta


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=SHIPPED_VERIFIER)
    ap.add_argument("--twin-count", type=int, default=1500, help="camera-twin frames to mine")
    ap.add_argument("--lake-count", type=int, default=5000, help="lake-camera frames to mine")
    ap.add_argument(
        "--seed",
        type=int,
        default=3_000_000,
        help="mining seed (off the detector's training seeds and every evaluation seed)",
    )
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--width", type=float, default=1.0, help="channel multiplier")
    ap.add_argument(
        "--detector",
        type=Path,
        default=TRAINED_MODEL,
        help="the float detector whose candidates are mined (default: the shipped one)",
    )
    ap.add_argument(
        "--lake-ball-share",
        type=float,
        default=0.0,
        help="share of the lake camera's buoys drawn as round balls (0, the default, as the "
        "shipped detector's frames; the pair's second member was mined on 0.25)",
    )
    ap.add_argument("--threads", type=int, default=2, help="torch threads for training")
    ap.add_argument("--workers", type=int, default=2, help="processes rendering and mining")
    ap.add_argument(
        "--score-threshold",
        type=float,
        default=0.6,
        help="decision threshold on the combined score written into the metadata (the "
        "service's default); choose it on held-out frames with `swarmdock eval-detector`",
    )
    args = ap.parse_args()
    if not 0.0 <= args.lake_ball_share <= 0.5:
        ap.error(f"--lake-ball-share {args.lake_ball_share}: 0 to 0.5 (half the buoys are cans)")
    if not args.detector.is_file():
        ap.error(f"--detector {args.detector}: no such file")
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    patches, labels = mine(
        args.twin_count,
        args.lake_count,
        args.seed,
        args.workers,
        detector=args.detector,
        ball_share=args.lake_ball_share,
    )
    print(
        f"mined {len(labels)} patches ({int(labels.sum())} caps) from "
        f"{args.twin_count + args.lake_count} frames in {time.time() - t0:.0f} s",
        flush=True,
    )
    net = Verifier(args.width)
    total = fit_verifier(
        net, patches, labels, epochs=args.epochs, lr=args.lr, batch=args.batch, rng=rng, t0=t0
    )  # (it leaves the net in eval mode)
    meta = {
        "patch_px": str(PATCH_PX),
        "context": str(CONTEXT),
        "candidate_threshold": str(CANDIDATE_THRESHOLD),
        "max_candidates": str(MAX_CANDIDATES),
        "score_threshold": str(args.score_threshold),
        "combine": "geometric_mean",
        "detector": args.detector.name,
        "trained_on": f"candidates of {args.detector.name} on camera twin {args.twin_count} + "
        f"lake camera {args.lake_count} frames, seed {args.seed}"
        + balls_note(args.lake_ball_share),
        "epochs": str(args.epochs),
        "width": str(args.width),
    }
    export_onnx(
        Scores(net).eval(),
        torch.zeros(1, 3, PATCH_PX, PATCH_PX),
        args.out,
        inputs=["patches"],
        outputs=["score"],
        meta=meta,
        dynamic_axes={"patches": {0: "n"}, "score": {0: "n"}},
    )
    print(
        f"exported {args.out} ({args.out.stat().st_size / 1e6:.2f} MB, "
        f"{sum(p.numel() for p in net.parameters())} parameters) in {time.time() - t0:.0f} s"
    )
    if not math.isfinite(total):
        raise SystemExit("training diverged (loss is not finite)")


if __name__ == "__main__":
    main()
