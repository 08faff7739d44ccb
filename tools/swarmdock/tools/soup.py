"""``swarmdock soup-nn``: several fine-tunes of one network averaged into one (a model soup).

Fine-tunes of one model that differ only in their seed land near each other, and the average of
their weights (a uniform soup, Wortsman et al. 2022) is often better than any of them on a
camera none of them was trained on, for the cost of one network at run time. Stop 53: three
fine-tunes of the shipped detector with rehearsal, averaged, raised mAP@0.5 on the harbour
camera from 0.628 to 0.702 (each fine-tune alone 0.653-0.698) with the twin unchanged (the
README's record, docs/record/detection.md, "Stop 53").

The inputs are float ONNX files of one graph (``finetune-nn`` writes ``NAME_float.onnx``);
every float initializer is averaged, anything else (shapes, indices) must be equal in all of
them. The first file's metadata is kept, with ``soup`` naming the inputs; a key whose value
differs between them (each fine-tune's ``finetuned_on`` names its seed) holds every input's
value, in their order, joined by `` | ``. ``--int8 FILE``
also quantises the soup as the shipped model is made (``swarmdock.tools.quantize``).

Exit 0 written; 2 a file that cannot be read, is not ONNX, or holds another graph.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from swarmdock.tools.errors import ToolError


def _load(path: Path) -> Any:
    import onnx

    try:
        return onnx.load(str(path))
    except FileNotFoundError:
        raise ToolError(f"{path}: no such file") from None
    except Exception as exc:  # onnx raises DecodeError, ValueError ... for a file not ONNX
        raise ToolError(f"{path}: not an ONNX model ({type(exc).__name__})") from None


def _graph_key(model: Any) -> list[tuple[str, ...]]:
    """What must be equal for two models to be one graph: each node's op, inputs and outputs."""
    return [(n.op_type, *n.input, "->", *n.output) for n in model.graph.node]


def soup(paths: list[Path]) -> Any:
    """The uniform soup of the models at ``paths`` (an onnx ModelProto)."""
    from onnx import numpy_helper

    if len(paths) < 2:
        raise ToolError("a soup needs two models or more")
    models = [_load(p) for p in paths]
    base = models[0]
    names = [i.name for i in base.graph.initializer]
    for p, m in zip(paths[1:], models[1:], strict=True):
        if [i.name for i in m.graph.initializer] != names or _graph_key(m) != _graph_key(base):
            raise ToolError(f"{p}: another graph than {paths[0]} (its nodes or weights differ)")
    for k, init in enumerate(base.graph.initializer):
        arrays = [numpy_helper.to_array(m.graph.initializer[k]) for m in models]
        if any(a.shape != arrays[0].shape for a in arrays):
            raise ToolError(f"{init.name}: shapes {sorted({a.shape for a in arrays})} differ")
        if arrays[0].dtype.kind == "f":
            mean = np.mean(np.stack(arrays).astype(np.float64), axis=0).astype(arrays[0].dtype)
            init.CopyFrom(numpy_helper.from_array(mean, init.name))
        elif any(not np.array_equal(a, arrays[0]) for a in arrays):
            raise ToolError(f"{init.name}: a non-float weight that differs between the models")
    _merge_metadata(base, models[1:])
    _set_metadata(base, "soup", "uniform soup of " + ", ".join(p.name for p in paths))
    return base


def _set_metadata(model: Any, key: str, value: str) -> None:
    entry = next((p for p in model.metadata_props if p.key == key), None)
    if entry is None:
        entry = model.metadata_props.add()
        entry.key = key
    entry.value = value


def _merge_metadata(base: Any, others: list[Any]) -> None:
    """Keys whose values differ between the models hold all of them: the soup is all of them."""
    tables = [{p.key: p.value for p in m.metadata_props} for m in [base, *others]]
    keys = list(dict.fromkeys(k for t in tables for k in t))
    for key in keys:
        values = [t.get(key, "") for t in tables]
        if len(set(values)) > 1:
            _set_metadata(base, key, " | ".join(values))


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock soup-nn",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("models", type=Path, nargs="+", metavar="FLOAT.onnx")
    parser.add_argument("--out", type=Path, required=True, help="the float soup to write")
    parser.add_argument(
        "--int8", type=Path, metavar="FILE", help="also the soup quantised to int8, here"
    )
    args = parser.parse_args(argv)
    try:
        model = soup(args.models)
    except ToolError as exc:
        print(f"swarmdock soup-nn: {exc}", file=sys.stderr)
        return 2
    import onnx

    onnx.save(model, str(args.out))
    print(f"swarmdock soup-nn: wrote {args.out} ({len(args.models)} models)", file=sys.stderr)
    if args.int8 is not None:
        from swarmdock.services.nn.detector import ModelError
        from swarmdock.tools.quantize import quantize

        try:
            n = quantize(args.out, args.int8, progress=sys.stderr.isatty())
        except ModelError as exc:
            print(f"swarmdock soup-nn: {exc}", file=sys.stderr)
            return 2
        print(f"swarmdock soup-nn: wrote {args.int8} (calibrated on {n} frames)", file=sys.stderr)
    return 0
