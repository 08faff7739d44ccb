"""``swarmdock frames``: a recording's frames as a set to label, pre-labelled by the network.

``calibrate-hue``, ``calibrate-nn`` and ``finetune-nn`` need labelled frames of one's own
camera. This writes every ``--every``-th frame of a video (as recorded: the camera's raw
orientation, JPEG quality 95) as Pascal VOC as LabelImg reads and writes it (JPEGImages/,
Annotations/, ImageSets/Main/), each annotation holding the boxes the shipped network (with
its verifier, at its card's threshold) finds there: a labeller corrects them (moves, adds,
deletes) instead of drawing every cap. ``--no-prelabel`` writes empty annotations. The set's
``swarmdock-dataset.json`` says ``source: recording`` and the mounting, so the tools that read it
know how the frames are mounted, and ``eval-detector`` calls it cross-domain.

Exit 0: written; 1: writing failed; 2: a bad argument or a video that cannot be read.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from swarmdock.schemas.messages import Mounting
from swarmdock.tools.dataset import INFO_FILE, Box, split_of, voc_xml, write_voc_lists
from swarmdock.tools.errors import ToolError

SOURCE = "recording"
JPEG_QUALITY = 95


def extract(
    video: Path,
    out: Path,
    *,
    every: int,
    mounting: Mounting,
    limit: int | None = None,
    prelabel: bool = True,
    progress: bool = True,
) -> tuple[int, int]:
    """Write the set; return (frames written, boxes pre-labelled)."""
    from rich.console import Console
    from rich.progress import Progress

    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise ToolError(f"{video}: not a video OpenCV can read")
    total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or None
    detect = None
    if prelabel:
        from swarmdock.services.nn.detector import OnnxDetector
        from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER

        detect = OnnxDetector(SHIPPED_MODEL, verifier=SHIPPED_VERIFIER)
    img_dir, ann_dir = out / "JPEGImages", out / "Annotations"
    img_dir.mkdir(parents=True, exist_ok=True)
    ann_dir.mkdir(parents=True, exist_ok=True)
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    present: dict[str, bool] = {}
    written, boxes_n = 0, 0
    try:
        with Progress(console=Console(stderr=True), disable=not progress, transient=True) as bar:
            task = bar.add_task(f"frames of {video.name}", total=total)
            for index in itertools.count():
                if (limit is not None and written >= limit) or not cap.grab():
                    break
                bar.advance(task)
                if index % every:
                    continue  # grabbed, not decoded
                ok, got = cap.retrieve()
                if not ok:
                    break
                frame = np.asarray(got, np.uint8)
                stem = f"{video.stem}_{index:06d}"
                boxes = []
                if detect is not None:
                    boxes = [
                        Box(*d.box_raw_px)
                        for d in detect.detect_all(frame, mounting)
                        if d.score >= detect.own_threshold
                    ]
                h, w = frame.shape[:2]
                if not cv2.imwrite(
                    str(img_dir / f"{stem}.jpg"), frame, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
                ):
                    raise OSError(f"cannot write {img_dir / (stem + '.jpg')}")
                (ann_dir / f"{stem}.xml").write_text(
                    voc_xml(
                        f"{stem}.jpg", w, h, boxes, img_dir.name, database="swarmdock-recording"
                    )
                )
                splits[split_of(written)].append(stem)
                present[stem] = bool(boxes)
                written, boxes_n = written + 1, boxes_n + len(boxes)
    finally:
        cap.release()
    if not written:
        raise ToolError(f"{video}: no frame could be read")
    info = {
        "source": SOURCE,
        "mounting": mounting.value,
        "video": str(video),
        "every": every,
        "prelabelled_by": (
            "the shipped network and verifier (unchecked: correct them)" if prelabel else None
        ),
    }
    (out / INFO_FILE).write_text(json.dumps(info) + "\n")
    write_voc_lists(out, splits, present)
    return written, boxes_n


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock frames",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("video", type=Path, help="a recording (any file OpenCV reads)")
    parser.add_argument("--out", type=Path, required=True, help="the set's folder")
    parser.add_argument("--every", type=int, default=10, help="keep every N-th frame (10)")
    parser.add_argument(
        "--mounting",
        choices=[x.value for x in Mounting],
        required=True,
        help="how the camera that recorded it is mounted (the frames are written as recorded)",
    )
    parser.add_argument("--limit", type=int, help="write at most N frames")
    parser.add_argument(
        "--no-prelabel", action="store_true", help="empty annotations (no network run)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.every < 1:
        parser.error("--every must be at least 1")
    if args.limit is not None and args.limit < 1:
        parser.error("--limit must be at least 1")
    if not args.video.is_file():
        print(f"swarmdock frames: {args.video}: no such file", file=sys.stderr)
        return 2
    try:
        n, boxes = extract(
            args.video,
            args.out,
            every=args.every,
            mounting=Mounting(args.mounting),
            limit=args.limit,
            prelabel=not args.no_prelabel,
            progress=not args.quiet and sys.stderr.isatty(),
        )
    except ToolError as exc:
        print(f"swarmdock frames: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the disk filled, the folder went away
        print(f"swarmdock frames: writing {args.out} failed: {exc}", file=sys.stderr)
        return 1
    said = (
        f", {boxes} boxes pre-labelled by the network: check them" if not args.no_prelabel else ""
    )
    print(f"wrote {n} frames (voc) to {args.out}{said}", file=sys.stderr)
    return 0
