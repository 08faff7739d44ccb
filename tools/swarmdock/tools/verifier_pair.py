"""Two verifiers as one ONNX file: a box passes only when both members pass it.

    python -m swarmdock.tools.verifier_pair A.onnx B.onnx --out PAIR.onnx --threshold 0.55

Each verifier learns the look-alikes of the frames it was mined on, and each misses some the
other knows: the stop-29 verifier (mined on the shipped lake camera, every ball buoy a squat
drum) lets a harbour video's round orange float through, and one mined on a lake camera with
round balls lets a far orange buoy through that the first rejects. The pair's ``score`` is the
lower of its members' (a box needs both); both see the same patches in one graph, so the
service, ``eval-detector``, ``replay`` and ``calibrate-nn`` run a pair as any verifier, and
``finetune-nn`` fine-tunes each member and pairs them again (:func:`members`).

The members must agree on the patch and the candidate rule (``patch_px``, ``context``,
``candidate_threshold``, ``max_candidates``, ``combine``); the pair's metadata carries those,
its own decision threshold on the combined score (choose it on held-out frames with
``eval-detector --threshold``; the model card says how the shipped pair's was chosen), and
each member's own metadata under ``a.`` and ``b.``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

#: what a pair's members must agree on: how the service cuts and scores their patches
SHARED = ("patch_px", "context", "candidate_threshold", "max_candidates", "combine")
PREFIXES = ("a_", "b_")
#: the pair's metadata key and its value (the only rule there is: the lower score)
PAIR_KEY, PAIR_RULE = "pair", "min"


class PairError(ValueError):
    """Two verifiers that cannot be paired, or a pair that cannot be split."""


def is_pair(meta: dict[str, str]) -> bool:
    return meta.get(PAIR_KEY) == PAIR_RULE


def meta_of(model: Any) -> dict[str, str]:
    """An ONNX model's metadata as a dict."""
    return {p.key: p.value for p in model.metadata_props}


def pair(a: Any, b: Any, *, threshold: float) -> Any:
    """One model (``onnx.ModelProto``) scoring ``patches`` by both ``a`` and ``b``: ``score``
    is the lower of the two; ``threshold`` is the pair's decision threshold."""
    from onnx import checker, compose, helper

    ma, mb = meta_of(a), meta_of(b)
    for model, m, name in ((a, ma, "first"), (b, mb, "second")):
        if is_pair(m):
            raise PairError(f"the {name} verifier is a pair already: pair single verifiers")
        ins = [i.name for i in model.graph.input]
        outs = [o.name for o in model.graph.output]
        if ins != ["patches"] or outs != ["score"]:
            raise PairError(
                f"the {name} verifier maps {ins} to {outs}, not ['patches'] to ['score']"
            )
    differ = [k for k in SHARED if ma.get(k) != mb.get(k)]
    if differ:
        said = ", ".join(f"{k} {ma.get(k)!r} / {mb.get(k)!r}" for k in differ)
        raise PairError(f"the two verifiers cut or score their patches differently: {said}")
    if a.opset_import != b.opset_import:
        raise PairError("the two verifiers were exported with different ONNX opsets")
    pa, pb = (compose.add_prefix(m, p) for m, p in zip((a, b), PREFIXES, strict=True))
    nodes = [helper.make_node("Identity", ["patches"], [p + "patches"]) for p in PREFIXES]
    nodes += [*pa.graph.node, *pb.graph.node]
    nodes.append(helper.make_node("Min", [p + "score" for p in PREFIXES], ["score"]))
    graph = helper.make_graph(
        nodes,
        "verifier_pair",
        [a.graph.input[0]],
        [a.graph.output[0]],
        initializer=[*pa.graph.initializer, *pb.graph.initializer],
    )
    out = helper.make_model(graph, opset_imports=a.opset_import, ir_version=a.ir_version)
    meta = {k: ma[k] for k in SHARED if k in ma}
    meta.update(
        {
            PAIR_KEY: PAIR_RULE,
            "score_threshold": str(threshold),
            "detector": ma.get("detector", ""),
            "trained_on": "the lower score of two verifiers: "
            f"(a) {ma.get('trained_on', '?')}; (b) {mb.get('trained_on', '?')}",
        }
    )
    meta.update({f"a.{k}": v for k, v in ma.items()})
    meta.update({f"b.{k}": v for k, v in mb.items()})
    helper.set_model_props(out, meta)
    checker.check_model(out)
    return out


def members(model: Any) -> list[Any]:
    """A pair's two members, each as the single verifier it was (``score`` of ``patches``,
    its own metadata), in the order they were paired."""
    from onnx import helper

    meta = meta_of(model)
    if not is_pair(meta):
        raise PairError("not a verifier pair (its metadata has no pair = 'min')")
    g = model.graph
    out = []
    for p, key in zip(PREFIXES, ("a.", "b."), strict=True):

        def strip(name: str, p: str = p) -> str:
            return name[len(p) :] if name.startswith(p) else name

        nodes = []
        for n in g.node:
            if not n.output or not all(o.startswith(p) for o in n.output):
                continue  # the other member's, or the pair's own Min
            if n.op_type == "Identity" and list(n.input) == ["patches"]:
                continue  # the pair's bridge to this member's input
            c = type(n)()
            c.CopyFrom(n)
            c.name = strip(n.name)
            c.input[:] = [strip(i) for i in n.input]
            c.output[:] = [strip(o) for o in n.output]
            nodes.append(c)
        inits = []
        for i in g.initializer:
            if i.name.startswith(p):
                c = type(i)()
                c.CopyFrom(i)
                c.name = strip(i.name)
                inits.append(c)
        graph = helper.make_graph(nodes, "verifier", [g.input[0]], [g.output[0]], initializer=inits)
        single = helper.make_model(graph, opset_imports=model.opset_import)
        single.ir_version = model.ir_version
        helper.set_model_props(
            single, {k[len(key) :]: v for k, v in meta.items() if k.startswith(key)}
        )
        out.append(single)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m swarmdock.tools.verifier_pair",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("first", type=Path, help="a verifier (swarmdock.tools.train_verifier's)")
    ap.add_argument("second", type=Path, help="another, cutting its patches the same way")
    ap.add_argument("--out", type=Path, required=True, help="the pair's ONNX file to write")
    ap.add_argument(
        "--threshold",
        type=float,
        required=True,
        help="the pair's decision threshold on the combined score (choose it on held-out "
        "frames: `swarmdock eval-detector --verifier PAIR --threshold T`)",
    )
    args = ap.parse_args(argv)
    if not 0.0 < args.threshold < 1.0:
        ap.error(f"--threshold {args.threshold}: between 0 and 1")
    import onnx

    try:
        loaded = []
        for path in (args.first, args.second):
            try:
                loaded.append(onnx.load(str(path)))
            except Exception as exc:  # onnx raises its own DecodeError, OSError, ...
                raise PairError(f"{path}: not a readable ONNX model ({exc})") from None
        both = pair(*loaded, threshold=args.threshold)
    except PairError as exc:
        print(f"verifier_pair: {exc}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(both, str(args.out))
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB): the lower score of "
          f"{args.first.name} and {args.second.name}, threshold {args.threshold:g}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
