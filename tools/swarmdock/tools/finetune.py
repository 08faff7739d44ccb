"""``swarmdock finetune-nn``: the network fine-tuned on labelled frames of one's own camera
(needs the ``train`` extra: torch).

The shipped network was trained on our renderers only; on another camera it finds fewer caps
and fires on more look-alikes (the README's cross-domain tables). ``calibrate-nn`` moves its
threshold; this goes further and trains it on the user's frames. Each ``--dataset`` is split by
a seeded draw (``calibrate``'s split) into a part to train on and a held-out part. The trained
model (``--base``, the float model the shipped int8 one was made from) is loaded back from its
ONNX file (``train.load_onnx``), its batch norms frozen, and trained a few epochs at a low
learning rate on the training part (each frame ``--repeat`` times, with the training recipe's
crops, zooms, hue jitter and photometric augmentation) mixed with ``--rehearsal`` fresh frames
of each of our renderers, so that it keeps what it knew (the camera twin's docking needs it).

The fine-tuned model is quantised to int8 as the shipped one is (``quantize``; ``--float``
keeps it float). Its verifier is then trained further too (``--verifier-epochs``; 0 keeps it;
a verifier pair, as shipped, has each member trained on the same patches and is paired again):
on what the fine-tuned detector fires on in the training frames, labelled by their truth as
``train_verifier`` mines its renderers' frames, with the shipped detector's candidates on the
rehearsal frames mixed in, its batch norms frozen. Both the network the service runs by
default (``--model``: the shipped int8 model, with its verifier) and the fine-tuned one (with
its verifier, at the model card's threshold) are then scored on both parts with ``eval-detector``'s definitions; the objective is
``calibrate``'s (success rate - fp_weight x false-positive rate, mean over the sets), with
mAP@0.5 beside it. Only when the fine-tuned model is better on the held-out frames is it written
(``--model-out``; beside it ``NAME_float.onnx`` and ``NAME_verify.onnx``) and, with ``--out``, a
vehicle file's ``[services.nn]`` section naming them.

``--epochs 0`` keeps the detector as ``--base`` has it and fine-tunes its verifier alone, on
what that detector fires on (stop 54 fine-tuned the shipped pair behind the shipped detector's
new weights this way).

Exit 0: better on the held-out frames (written); 1: not better (nothing written, unless
``--force``); 2: a bad argument, set or model.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from swarmdock.schemas.errors import SwarmdockError
from swarmdock.tools.calibrate import (
    NN_SECTION,
    Figures,
    LabelledSet,
    _check,
    _finish,
    _parser,
    _sets,
    network_results,
    split,
    summary,
    threshold_figures,
)
from swarmdock.tools.errors import ToolError

TOOL = "finetune-nn"
#: the rehearsal frames' seeds: off every training and evaluation seed of the model card
REHEARSAL_SEED = 3_100_000
#: the verifier's fine-tune: a third of its training's peak learning rate
VERIFIER_LR = 1e-3


def _map50(results: list[Any], indices: list[int]) -> float:
    from swarmdock.tools.evaluate import coco_map

    return coco_map([results[i] for i in indices])[0]


def training_samples(
    sets: list[LabelledSet], parts: list[list[int]], *, repeat: int, size: int, seed: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The training parts' frames, each ``repeat`` times through the training recipe's
    preparation (JPEG round trip, upright, random crop and zoom, hue jitter; ``train._prepare``)."""
    from swarmdock.tools.train import _prepare

    rng = np.random.default_rng(seed)
    imgs, boxes = [], []
    for s, idx in zip(sets, parts, strict=True):
        for i in idx:
            for _ in range(repeat):
                img, bx = _prepare(
                    s.images[i],
                    s.samples[i].boxes,
                    int(rng.integers(70, 96)),
                    s.mounting,
                    size,
                    rng,
                )
                imgs.append(img)
                boxes.append(bx)
    return imgs, boxes


T = TypeVar("T")


def load_base(loader: Callable[[Path], T], path: Path, option: str) -> T:
    """A network to start from and its metadata (``train.load_onnx``; or
    ``train_verifier.load_verifiers``: each of a pair's members); a clear error naming
    ``option`` when it is not one of our training's."""
    from swarmdock.tools.train import NotOurModel

    try:
        return loader(path)
    except NotOurModel as exc:
        raise ToolError(f"{option} {exc}") from None


def input_size(meta: dict[str, str]) -> int:
    """The square input side, as the nn service reads it from the metadata."""
    return int(ast.literal_eval(meta.get("imgsz", "[288, 288]"))[0])


def finetune(
    net: Any,
    meta: dict[str, str],
    imgs: list[np.ndarray],
    boxes: list[np.ndarray],
    out: Path,
    *,
    size: int,
    epochs: int,
    lr: float,
    seed: int,
    note: str,
) -> None:
    """``net`` trained further on the prepared samples (batch norms frozen), written to
    ``out`` with ``meta`` and ``finetuned_on``."""
    import torch

    from swarmdock.tools.train import export_detector, fit

    torch.manual_seed(seed)
    fit(
        net,
        np.stack(imgs),
        boxes,
        epochs=epochs,
        lr=lr,
        batch=32,
        size=size,
        frozen_bn=True,
        pct_start=0.1,
    )
    export_detector(net, size, out, {**meta, "finetuned_on": note})


def finetune_verifier(
    nets: list[tuple[Any, dict[str, str]]],
    detector: Path,
    sets: list[LabelledSet],
    parts: list[list[int]],
    out: Path,
    *,
    rehearsal: int,
    epochs: int,
    lr: float,
    seed: int,
    workers: int,
    note: str,
    pair_threshold: float | None = None,
) -> int:
    """The verifier trained further on what the fine-tuned ``detector`` fires on in the
    training parts' frames (labelled by their truth, as ``train_verifier`` mines its
    renderers' frames), with candidates of the shipped detector on ``rehearsal`` fresh frames of
    each renderer mixed in; batch norms frozen. ``nets``: the verifier, or a pair's two
    members (``train_verifier.load_verifiers``), each trained on the same patches and paired
    again at ``pair_threshold``. Written to ``out``; returns the patch count, 0 (nothing
    written) when the patches hold no caps or no look-alikes."""
    from swarmdock.services.nn.detector import OnnxDetector
    from swarmdock.tools.train import export_onnx
    from swarmdock.tools.train_verifier import (
        MINE_THRESHOLD,
        PATCH_PX,
        Scores,
        fit_verifier,
        mine,
        mine_frame,
    )

    rng = np.random.default_rng(seed)
    det = OnnxDetector(detector, threads=1, score_threshold=MINE_THRESHOLD)
    patches: list[np.ndarray] = []
    labels: list[int] = []
    for s, idx in zip(sets, parts, strict=True):
        for i in idx:
            mine_frame(det, s.images[i], s.samples[i].boxes, s.mounting, rng, patches, labels)
    x = np.array(patches, np.uint8).reshape(-1, PATCH_PX, PATCH_PX, 3)
    y = np.array(labels, np.float32)
    if rehearsal:
        rx, ry = mine(rehearsal, rehearsal, REHEARSAL_SEED + 500_000 + seed, workers)
        x, y = np.concatenate([x, rx]), np.concatenate([y, ry])
    if not 0 < y.sum() < len(y):  # nothing to tell apart: the caller keeps the verifier
        return 0
    import onnx
    import torch

    from swarmdock.tools.verifier_pair import pair

    written = []
    for k, (net, meta) in enumerate(nets):
        torch.manual_seed(seed + k)
        fit_verifier(net, x, y, epochs=epochs, lr=lr, batch=128, rng=rng, frozen_bn=True)
        one = out if len(nets) == 1 else out.with_name(f"{out.stem}.member{k}{out.suffix}")
        export_onnx(
            Scores(net).eval(),
            torch.zeros(1, 3, PATCH_PX, PATCH_PX),
            one,
            inputs=["patches"],
            outputs=["score"],
            meta={**meta, "detector": detector.name, "finetuned_on": note},
            dynamic_axes={"patches": {0: "n"}, "score": {0: "n"}},
        )
        written.append(one)
    if len(nets) == 2:
        assert pair_threshold is not None, "a pair is paired again at its own threshold"
        members = [onnx.load(str(p)) for p in written]
        onnx.save(pair(*members, threshold=pair_threshold), str(out))
        for p in written:
            p.unlink()
    return len(y)


def verifier_beside(model_out: Path) -> Path:
    """Where the fine-tuned verifier goes beside ``--model-out``."""
    return model_out.with_name(model_out.stem + "_verify" + model_out.suffix)


def float_beside(model_out: Path) -> Path:
    """Where the float model goes beside an int8 ``--model-out``."""
    return model_out.with_name(model_out.stem + "_float" + model_out.suffix)


def section(args: argparse.Namespace, *, tuned_verifier_written: bool) -> dict[str, str]:
    """What the nn service is told to run: the fine-tuned model, and its verifier (the
    fine-tuned one, or the one given)."""
    out = {"model_path": str(args.model_out.resolve())}
    if tuned_verifier_written:
        out["verifier_path"] = str(verifier_beside(args.model_out).resolve())
    elif args.verifier is not None:
        out["verifier_path"] = str(args.verifier.resolve())
    return out


def _options(parser: argparse.ArgumentParser) -> None:
    from swarmdock.services.nn.params import TRAINED_MODEL

    parser.add_argument(
        "--model-out",
        type=Path,
        required=True,
        help="where the fine-tuned ONNX model goes, quantised to int8 as the shipped one is "
        "(written only when it is better on the held-out frames; the float model beside it, "
        "NAME_float.onnx, is the --base of a later fine-tune)",
    )
    parser.add_argument(
        "--float",
        action="store_true",
        help="write the float model only (no int8 quantisation; ~1.4x slower a frame)",
    )
    parser.add_argument(
        "--verifier-epochs",
        type=int,
        default=4,
        help="passes of the verifier's own fine-tune on what the fine-tuned detector fires on "
        "in your frames (4; 0: keep the verifier as it is)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write the model (and --out) even when it is not better on the held-out frames "
        "(the exit code still says so: 1)",
    )
    parser.add_argument(
        "--int8-frames",
        type=int,
        metavar="N",
        help="calibrate the int8 quantisation on N fresh frames of each of our renderers "
        "(default: the quantize tool's, 150 lake and 100 twin)",
    )
    parser.add_argument(
        "--base",
        type=Path,
        default=TRAINED_MODEL,
        help="the float model to start from (default: the one the shipped int8 model was "
        "made from); only a model made by swarmdock's training can be fine-tuned",
    )
    parser.add_argument(
        "--model",
        type=Path,
        help="the model to beat (default: the shipped one, as the nn service runs it)",
    )
    parser.add_argument(
        "--verifier", type=Path, help="the second look at the boxes (default: the shipped one)"
    )
    parser.add_argument(
        "--epochs",
        type=int,
        default=5,
        help="passes over the samples (5; 0: keep the detector as --base has it and fine-tune "
        "its verifier alone)",
    )
    parser.add_argument("--lr", type=float, default=5e-4, help="peak learning rate (5e-4)")
    parser.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="samples made from each training frame, each with its own crop and jitter (3)",
    )
    parser.add_argument(
        "--rehearsal",
        type=int,
        default=600,
        help="fresh frames of each of our renderers (camera twin, lake camera) mixed in, so the "
        "model keeps what it knew (600 each; 0: none)",
    )
    parser.add_argument("--threads", type=int, default=2, help="torch and onnxruntime threads (2)")
    parser.add_argument(
        "--workers", type=int, default=2, help="processes rendering the rehearsal frames (2)"
    )


def entry(argv: list[str]) -> int:
    parser = _parser(
        TOOL,
        "The network fine-tuned on labelled frames of one's own camera (needs torch: "
        "pip install -e '.[train]').",
        NN_SECTION,
        holdout=0.3,
    )
    parser.description = (
        (parser.description or "").split("\n\n")[0] + "\n\n" + ((__doc__ or "").split("\n\n", 1)[1])
    )
    _options(parser)
    args = parser.parse_args(argv)
    _check(parser, args)
    if args.verifier_epochs < 0:
        parser.error("--verifier-epochs must be 0 or more")
    for name in ("repeat", "threads", "workers"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1")
    if args.epochs < 0:
        parser.error("--epochs must be 0 or more")
    if args.epochs == 0 and args.verifier_epochs == 0:
        parser.error("--epochs 0 and --verifier-epochs 0: nothing to fine-tune")
    if args.int8_frames is not None and args.int8_frames < 1:
        parser.error("--int8-frames must be at least 1")
    if args.rehearsal < 0:
        parser.error("--rehearsal must be 0 or more")
    if not args.lr > 0:
        parser.error("--lr must be a positive number")
    try:
        import torch  # noqa: F401  (said before anything is read)
    except ModuleNotFoundError:
        print(f"{TOOL}: needs torch (pip install -e '.[train]')", file=sys.stderr)
        return 2
    try:
        result = _run(args, _sets(args))
    except (ToolError, SwarmdockError, OSError) as exc:
        print(f"{TOOL}: {exc}", file=sys.stderr)
        return 2
    return _finish(TOOL, NN_SECTION, args, result, force=args.force)


def _run(args: argparse.Namespace, sets: list[LabelledSet]) -> dict[str, Any]:
    import shutil

    import torch

    from swarmdock.tools.train import make_data

    torch.set_num_threads(args.threads)
    t0 = time.time()
    from swarmdock.tools.train import load_onnx
    from swarmdock.tools.train_verifier import load_verifiers

    net, meta = load_base(load_onnx, args.base, "--base")
    size = input_size(meta)
    if args.verifier_epochs:  # read before anything is rendered: a bad one is said at once
        from swarmdock.services.nn.params import SHIPPED_VERIFIER

        v_nets, v_pair = load_base(load_verifiers, args.verifier or SHIPPED_VERIFIER, "--verifier")
    parts = [split(len(s.samples), args.holdout, args.seed + k) for k, s in enumerate(sets)]
    if args.epochs:
        imgs, boxes = training_samples(
            sets, [p[0] for p in parts], repeat=args.repeat, size=size, seed=args.seed
        )
        if args.rehearsal:
            r_imgs, r_boxes = make_data(
                args.rehearsal, args.rehearsal, REHEARSAL_SEED + args.seed, size, args.workers
            )
            imgs += list(r_imgs)
            boxes += r_boxes
        print(
            f"{TOOL}: {len(imgs)} samples ({sum(len(p[0]) for p in parts)} of your frames x "
            f"{args.repeat}, {2 * args.rehearsal} rehearsal) in {time.time() - t0:.0f} s",
            file=sys.stderr,
        )
    note = (
        ", ".join(f"{s.path} ({len(p[0])} frames)" for s, p in zip(sets, parts, strict=True))
        + (
            f" x{args.repeat}, {args.epochs} epochs, lr {args.lr:g}"
            if args.epochs
            else f", the verifier alone behind {args.base.name}"
        )
        + f", rehearsal {args.rehearsal} + {args.rehearsal}, seed {args.seed}"
    )
    with tempfile.TemporaryDirectory(prefix="swarmdock-finetune-") as tmp:
        if args.epochs:
            tuned = float_model = Path(tmp) / "finetuned.onnx"
            finetune(
                net, meta, imgs, boxes, tuned, size=size, epochs=args.epochs, lr=args.lr,
                seed=args.seed, note=note,
            )  # fmt: skip
        else:  # the detector kept as it is: its verifier is mined behind it
            tuned = float_model = args.base
        if not args.float:  # as the shipped model is made (the quantize tool's recipe)
            from swarmdock.tools.quantize import quantize

            tuned = Path(tmp) / "finetuned_int8.onnx"
            counts = (
                {}
                if args.int8_frames is None
                else {"lake": args.int8_frames, "twin": args.int8_frames}
            )
            with contextlib.redirect_stdout(sys.stderr):  # its calibrator prints: --json is ours
                quantize(float_model, tuned, progress=sys.stderr.isatty(), **counts)
        tuned_verifier = args.verifier
        if args.verifier_epochs:
            tuned_verifier = Path(tmp) / "finetuned_verify.onnx"
            n = finetune_verifier(
                v_nets, float_model, sets, [p[0] for p in parts],
                tuned_verifier, rehearsal=args.rehearsal, epochs=args.verifier_epochs,
                lr=VERIFIER_LR, seed=args.seed, workers=args.workers, note=note,
                pair_threshold=v_pair,
            )  # fmt: skip
            if n:
                print(f"{TOOL}: the verifier fine-tuned on {n} patches", file=sys.stderr)
            else:
                tuned_verifier = args.verifier
                print(
                    f"{TOOL}: the verifier is kept as it is: the patches of your frames hold no "
                    "caps or no look-alikes to tell apart (--rehearsal adds our renderers')",
                    file=sys.stderr,
                )
        old, own_old = network_results(
            sets, model=args.model, verifier=args.verifier, threads=args.threads,
            what="the model now",
        )  # fmt: skip
        new, own_new = network_results(
            sets, model=tuned, verifier=tuned_verifier, threads=args.threads,
            what="the fine-tuned model",
        )  # fmt: skip

        def score(k: int, idx: list[int]) -> tuple[Figures, Figures]:
            return threshold_figures(old[k], idx, own_old), threshold_figures(new[k], idx, own_new)

        result = summary(sets, parts, score, fp_weight=args.fp_weight)
        for k, row in enumerate(result["sets"]):  # mAP@0.5 beside each part's rates
            for part, idx in zip(("calibration", "held_out"), parts[k], strict=True):
                row[f"{part}_default"]["map50"] = round(_map50(old[k], idx), 4)
                row[f"{part}_calibrated"]["map50"] = round(_map50(new[k], idx), 4)
        written = [args.model_out]
        keep = bool(result["better_on_held_out"]) or args.force
        if keep:
            args.model_out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(tuned, args.model_out)
            if tuned != float_model:  # the float one too: the --base of a later fine-tune
                written.append(float_beside(args.model_out))
                shutil.copyfile(float_model, written[-1])
            if tuned_verifier is not None and tuned_verifier != args.verifier:
                written.append(verifier_beside(args.model_out))
                shutil.copyfile(tuned_verifier, written[-1])
    result.update(
        seed=args.seed,
        holdout=args.holdout,
        seconds=round(time.time() - t0, 1),
        finetuned_on=note,
        params=section(args, tuned_verifier_written=tuned_verifier != args.verifier),
        written=[str(p) for p in written] if keep else [],
    )
    return result
