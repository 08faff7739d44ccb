"""``swarmdock train-hue-scorer``: the hue detector's learned blob selection, trained on
labelled frames (``swarmdock.services.hue.scorer``).

Every frame of every ``--dataset`` goes through the hue detector's mask once; each of its
largest blobs becomes a row of ``scorer.FEATURES``, labelled 1 when its centre lies on a cap
(``eval-detector``'s rule: the box grown by 25 %) and 0 otherwise (a blob on a difficult cap
only is left out: neither answer is wrong there). ``--members`` small networks (``--hidden``
ReLU units, 0 for a logistic regression; seeds ``--seed``, +1000, ...) learn them in PyTorch,
full batch, and the detector averages their logits (one network's choice varies with its seed
more than the ensemble's). The frames are split
by a seeded draw per set into a training part and a held-out part; the threshold is the one
with the best mean over the sets of *success - fp_weight x false-positive rate* (the
detector's frame-level figures with the best blob of each frame) on the training part, and
the held-out part says what it gives on frames the model never saw. Train on your own
renderers' or camera's frames, never on the frames you will judge it with.

Exit 0: written; 2: a bad argument or set.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmdock.schemas.errors import SwarmdockError
from swarmdock.tools.argcheck import make_dir
from swarmdock.tools.calibrate import split
from swarmdock.tools.errors import ToolError
from swarmdock.tools.evaluate import add_mounting_option, centre_hits, mounting_of

#: thresholds tried for the decision (probability of the best blob)
THRESHOLDS = tuple(round(0.025 * i, 3) for i in range(2, 40))


@dataclass
class FrameRows:
    """One frame's candidate rows, which of them lie on a cap, and whether it has a cap."""

    rows: list[list[float]]
    on_cap: list[int | None]  # 1 on a cap, 0 not, None on a difficult cap only
    kind: str  # "cap", "empty" or "difficult" (difficult caps only: not counted)


def collect(
    dataset: Path, mounting: Any, params: dict[str, Any], progress: bool
) -> list[FrameRows]:
    """Every frame's candidates (the detector's mask and features)."""
    import cv2
    from rich.console import Console
    from rich.progress import Progress

    from swarmdock.services.hue.detector import HueDetector
    from swarmdock.services.hue.params import HueParams
    from swarmdock.tools.dataset import DatasetError, read

    try:
        samples = read(dataset)
    except DatasetError as exc:
        raise ToolError(f"--dataset {dataset}: {exc}") from None
    if not samples:
        raise ToolError(f"--dataset {dataset}: no annotated images")
    det = HueDetector(HueParams(**{**params, "selection": "rules"}))
    out = []
    with Progress(disable=not progress, transient=True, console=Console(stderr=True)) as bar:
        task = bar.add_task(f"features of {dataset.name}", total=len(samples))
        for s in samples:
            img = cv2.imread(str(s.image_path))
            if img is None:
                raise ToolError(f"{s.image_path}: cannot read image")
            cands, rows = det.candidates(np.asarray(img, np.uint8), mounting)
            plain = [b for b in s.boxes if not b.difficult]
            hard = [b for b in s.boxes if b.difficult]
            on: list[int | None] = []
            for c in cands:
                if any(centre_hits(c.box_raw_px, b) for b in plain):
                    on.append(1)
                elif any(centre_hits(c.box_raw_px, b) for b in hard):
                    on.append(None)
                else:
                    on.append(0)
            kind = "cap" if plain else ("difficult" if hard else "empty")
            out.append(FrameRows(rows, on, kind))
            bar.advance(task)
    return out


def fit(
    x: np.ndarray,
    y: np.ndarray,
    *,
    hidden: int,
    epochs: int,
    seed: int,
    weight_decay: float,
    threads: int = 2,
) -> dict[str, Any]:
    """The network's parameters as ``scorer.ScorerFile`` keeps them (standardised inputs)."""
    import torch

    torch.manual_seed(seed)
    # the sums' order follows the thread count, and a small change compounds over the steps:
    # the same frames, seed and threads give the same file, bit for bit
    torch.set_num_threads(threads)
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale[scale < 1e-6] = 1.0
    xt = torch.tensor((x - mean) / scale, dtype=torch.float32)
    yt = torch.tensor(y, dtype=torch.float32)
    dims = [x.shape[1], *([hidden] if hidden > 0 else []), 1]
    mods: list[torch.nn.Module] = []
    for i in range(len(dims) - 1):
        mods.append(torch.nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2:
            mods.append(torch.nn.ReLU())
    net = torch.nn.Sequential(*mods)
    pos = float(yt.sum())
    pos_weight = torch.tensor((len(yt) - pos) / max(pos, 1.0))  # the classes weighed alike
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=pos_weight)
    opt = torch.optim.Adam(net.parameters(), lr=0.01, weight_decay=weight_decay)
    for _ in range(epochs):
        opt.zero_grad()
        loss = loss_fn(net(xt)[:, 0], yt)
        loss.backward()
        opt.step()
    layers = [
        {"weight": m.weight.detach().double().tolist(), "bias": m.bias.detach().double().tolist()}
        for m in net
        if isinstance(m, torch.nn.Linear)
    ]
    return {
        "mean": mean.tolist(),
        "scale": scale.tolist(),
        "layers": layers,
        "loss": float(loss.detach()),
    }


def frame_figures(
    frames: list[FrameRows], probs: list[np.ndarray], threshold: float
) -> tuple[float, float]:
    """(success rate, false-positive rate) with the best blob of each frame at ``threshold``."""
    found = caps = fp = empty = 0
    for f, p in zip(frames, probs, strict=True):
        if f.kind == "difficult":
            continue
        best = int(np.argmax(p)) if len(p) else -1
        fires = best >= 0 and p[best] >= threshold
        if f.kind == "cap":
            caps += 1
            found += bool(fires and f.on_cap[best] == 1)
        else:
            empty += 1
            fp += bool(fires)
    return found / max(caps, 1), fp / max(empty, 1)


def train(
    sets: list[list[FrameRows]],
    *,
    hidden: int,
    epochs: int,
    seed: int,
    holdout: float,
    fp_weight: float,
    members: int = 1,
    weight_decay: float = 1e-3,
    threads: int = 2,
    without: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Fit on the training parts; choose the threshold there; figures on both parts.
    ``without``: features the networks do not read."""
    from swarmdock.services.hue.scorer import FEATURES, BlobScorer, Network, ScorerFile

    features = [f for f in FEATURES if f not in without]
    columns = [FEATURES.index(f) for f in features]
    parts = [split(len(s), holdout, seed + k) for k, s in enumerate(sets)]
    xs, ys = [], []
    for s, (tr, _) in zip(sets, parts, strict=True):
        for i in tr:
            for row, on in zip(s[i].rows, s[i].on_cap, strict=True):
                if on is not None:
                    xs.append([row[c] for c in columns])
                    ys.append(on)
    if not ys or sum(ys) == 0 or sum(ys) == len(ys):
        raise ToolError("the training frames need blobs both on caps and off them")
    models = [
        fit(
            np.asarray(xs, np.float64),
            np.asarray(ys, np.float64),
            hidden=hidden,
            epochs=epochs,
            seed=seed + 1000 * k,
            weight_decay=weight_decay,
            threads=threads,
        )
        for k in range(members)
    ]
    spec = ScorerFile(
        format="swarmdock-hue-scorer/1",
        features=features,
        networks=[Network(**{k: md[k] for k in ("mean", "scale", "layers")}) for md in models],
        threshold=0.5,
    )
    scorer = BlobScorer(spec)
    probs = [
        [scorer.probability(np.asarray(f.rows)) if f.rows else np.zeros(0) for f in s] for s in sets
    ]

    def objective(t: float, part: int) -> float:
        vals = []
        for s, p, pr in zip(sets, probs, parts, strict=True):
            idx = pr[part]
            sr, fpr = frame_figures([s[i] for i in idx], [p[i] for i in idx], t)
            vals.append(sr - fp_weight * fpr)
        return float(np.mean(vals))

    threshold = max(THRESHOLDS, key=lambda t: (round(objective(t, 0), 9), t))
    per_set = []
    for s, p, (tr, held) in zip(sets, probs, parts, strict=True):
        figures: dict[str, Any] = {}
        for name, idx in (("training", tr), ("held_out", held)):
            sr, fpr = frame_figures([s[i] for i in idx], [p[i] for i in idx], threshold)
            figures[name] = {
                "frames": len(idx),
                "success_rate": round(sr, 4),
                "false_positive_rate": round(fpr, 4),
            }
        per_set.append(figures)
    return {
        "scorer": spec.model_copy(update={"threshold": threshold}),
        "threshold": threshold,
        "rows": len(ys),
        "rows_on_caps": int(sum(ys)),
        "final_loss": [round(md["loss"], 5) for md in models],
        "objective_training": round(objective(threshold, 0), 4),
        "objective_held_out": round(objective(threshold, 1), 4),
        "sets": per_set,
    }


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock train-hue-scorer",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--dataset", type=Path, action="append", required=True, help="labelled set (repeat)"
    )
    add_mounting_option(parser)
    parser.add_argument("--out", type=Path, required=True, help="the scorer's JSON file")
    parser.add_argument("--hidden", type=int, default=16, help="hidden units (0: logistic)")
    parser.add_argument("--epochs", type=int, default=1500, help="full-batch Adam steps")
    parser.add_argument(
        "--members", type=int, default=5, help="networks (seeds) whose logits are averaged"
    )
    parser.add_argument("--weight-decay", type=float, default=1e-3, help="Adam's weight decay")
    parser.add_argument(
        "--threads",
        type=int,
        default=2,
        help="torch's threads (the result depends on them: 2 made the shipped scorer)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--holdout", type=float, default=0.3, help="share of each set held out")
    parser.add_argument(
        "--fp-weight", type=float, default=1.0, help="a false alarm's cost against a found cap"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a hue parameter the mask is made with (as eval-detector's --set)",
    )
    parser.add_argument(
        "--without",
        action="append",
        default=[],
        metavar="FEATURE",
        help="a feature of scorer.FEATURES the networks do not read (repeatable), e.g. "
        "rules_pass, whose checks hold the camera's calibration",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = parser.parse_args(argv)
    make_dir(parser, args.out.parent, "--out")  # before the work, not after it
    try:
        import torch  # noqa: F401  (said before any frame is read)
    except ModuleNotFoundError:
        print(
            "swarmdock train-hue-scorer: needs torch (pip install -e '.[train]')", file=sys.stderr
        )
        return 2
    try:
        if (
            args.hidden < 0
            or min(args.epochs, args.members, args.threads) < 1
            or not 0 < args.holdout < 1
        ):
            raise ToolError(
                "--hidden >= 0, --epochs, --members and --threads >= 1, and 0 < --holdout < 1"
            )
        from swarmdock.services.hue.scorer import FEATURES
        from swarmdock.tools.calibrate import _fixed
        from swarmdock.tools.dataset import info as read_info

        unknown = sorted(set(args.without) - set(FEATURES))
        if unknown:
            raise ToolError(
                f"--without {unknown[0]}: not a feature; they are {', '.join(FEATURES)}"
            )
        if set(FEATURES) <= set(args.without):
            raise ToolError("--without: every feature left out; the networks need one")

        fixed = _fixed(args.set)
        sets = []
        for k, path in enumerate(args.dataset):
            mounting = mounting_of(k, args.mounting or [], read_info(path))
            sets.append(collect(path, mounting, fixed, progress=not args.quiet))
        result = train(
            sets,
            hidden=args.hidden,
            epochs=args.epochs,
            seed=args.seed,
            holdout=args.holdout,
            fp_weight=args.fp_weight,
            members=args.members,
            weight_decay=args.weight_decay,
            threads=args.threads,
            without=tuple(args.without),
        )
    except (ToolError, SwarmdockError, OSError) as exc:
        print(f"swarmdock train-hue-scorer: {exc}", file=sys.stderr)
        return 2
    spec = result.pop("scorer")
    meta = {
        "datasets": [str(p) for p in args.dataset],
        "mask_params": fixed,
        "hidden": args.hidden,
        "epochs": args.epochs,
        "members": args.members,
        "weight_decay": args.weight_decay,
        "threads": args.threads,
        "seed": args.seed,
        "holdout": args.holdout,
        "fp_weight": args.fp_weight,
        **({"without": sorted(args.without)} if args.without else {}),
        **{k: v for k, v in result.items() if k != "threshold"},
    }
    for row, path in zip(meta["sets"], args.dataset, strict=True):
        row["dataset"] = str(path)
        # how a generated set was made (source, seed, count, mounting): the recipe, not a path
        row["made_by"] = read_info(path)
    try:
        args.out.write_text(
            json.dumps(spec.model_copy(update={"meta": meta}).model_dump(), indent=1) + "\n"
        )
    except OSError as exc:
        print(f"swarmdock train-hue-scorer: --out {args.out}: {exc}", file=sys.stderr)
        return 2
    summary = {"out": str(args.out), "threshold": result["threshold"], **meta}
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"wrote {args.out}: threshold {result['threshold']}, objective on the held-out "
            f"frames {result['objective_held_out']} (training {result['objective_training']})"
        )
        for row in meta["sets"]:
            h = row["held_out"]
            print(
                f"  {row['dataset']}: held out {h['frames']} frames, success "
                f"{h['success_rate']:.1%}, false positives {h['false_positive_rate']:.1%}"
            )
    return 0
