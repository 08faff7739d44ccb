"""What a deployment installs: the lock pins what the pyproject files ask for and the development
environment is the locked one; each image stage (Dockerfile) carries what its services import and
nothing of the others' (no Docker engine here: the stages' contents are checked, not built); the
exported datasets are read back by a reader written apart from ours (globox)."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from swarmdock.tools import dataset
from swarmdock.tools import wiring as w
from swarmdock.tools.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
PORTIONS = ("schemas", "runtime", "sim", "edge", "services", "swarm", "dashboards", "tools")


def _lock() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if "==" in line and not line.lstrip().startswith("#"):
            name, ver = line.split("==")
            pins[canonicalize_name(name.strip())] = ver.strip()
    return pins


def _declared() -> list[tuple[str, Requirement]]:
    """Every third-party requirement of the portions, the tools' eval extra and the dev tools."""
    out = []
    for folder in [*PORTIONS, "."]:
        project = tomllib.loads((ROOT / folder / "pyproject.toml").read_text())["project"]
        extras = project.get("optional-dependencies", {})
        for spec in [*project.get("dependencies", []), *extras.get("eval", [])] + (
            extras.get("dev", []) if folder == "." else []
        ):
            req = Requirement(spec)
            if not req.name.startswith("swarmdock"):
                out.append((folder, req))
    return out


def test_the_lock_pins_every_declared_requirement_within_its_range() -> None:
    pins = _lock()
    problems = []
    for folder, req in _declared():
        pin = pins.get(canonicalize_name(req.name))
        if pin is None:
            problems.append(f"{folder}: {req} is not in requirements.lock (run scripts/lock)")
        elif not req.specifier.contains(pin, prereleases=True):
            problems.append(f"{folder}: {req} but the lock pins {pin} (run scripts/lock)")
    assert problems == []
    assert "torch" not in pins  # training's torch comes from the machine's own wheel


def test_the_environment_is_the_locked_one() -> None:
    """scripts/bootstrap installs with the lock as constraints: what runs the tests is what an
    image installs."""
    wrong = []
    for name, pin in _lock().items():
        try:
            got = version(name)
        except PackageNotFoundError:
            wrong.append(f"{name}: locked {pin}, not installed")
            continue
        if got != pin:
            wrong.append(f"{name}: locked {pin}, installed {got}")
    assert wrong == []


def _stage_portions(stage: str) -> set[str]:
    """The portions a Dockerfile stage copies in (its own and those of the stage it builds on)."""
    text = (ROOT / "Dockerfile").read_text()
    stages = re.split(r"^FROM ", text, flags=re.M)[1:]
    by_name = {}
    for body in stages:
        head = body.splitlines()[0].split()
        by_name[head[-1]] = (head[0], set(re.findall(r"^COPY (\w+) \./\1$", body, re.M)))
    base, own = by_name[stage]
    return own | (_stage_portions(base) if base in by_name else set())


#: what a stage must not carry, by the import names of the libraries it leaves out
HEAVY = {"rerun", "matplotlib", "pycocotools", "onnx", "torch", "rich", "psutil"}


def _run_without(blocked: set[str], code: str) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter that cannot import ``blocked`` (modules, and their
    submodules), as an image without them."""
    hide = (
        "import importlib, importlib.abc, sys\n"
        f"blocked = {sorted(blocked)!r}\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if any(name == b or name.startswith(b + '.') for b in blocked):\n"
        "            raise ModuleNotFoundError(f'{name} is not in this image', name=name)\n"
        "sys.meta_path.insert(0, Block())\n"
    )
    return subprocess.run(
        [sys.executable, "-c", hide + code], capture_output=True, text=True, timeout=120
    )


def _imports_without(modules: list[str], blocked: set[str]) -> subprocess.CompletedProcess[str]:
    return _run_without(blocked, f"for m in {modules!r}:\n    importlib.import_module(m)\n")


@pytest.mark.parametrize(
    ("stage", "wirings"),
    [("vehicle", [w.REAL_WIRING, w.SIM_WIRING]), ("shore", [w.SHORE_WIRING])],
)
def test_each_image_stage_carries_what_its_services_import(stage: str, wirings: list[Path]) -> None:
    portions = _stage_portions(stage)
    assert portions >= {"schemas", "runtime", "tools"}
    left_out = {f"swarmdock.{p}" for p in set(PORTIONS) - portions}
    services = {name for path in wirings for name in w.load(path).services}
    modules = [COMMANDS[s].target.split(":")[0] for s in sorted(services)]
    modules += ["swarmdock.tools.cli", "swarmdock.tools.launcher"]  # `swarmdock health`
    blocked = left_out | (HEAVY - ({"rerun", "psutil"} if stage == "shore" else set()))
    run = _imports_without(modules, blocked)
    assert run.returncode == 0, run.stderr[-2000:]
    if stage == "vehicle":
        assert "dashboards" not in portions
        # and the check can fail: the dashboard is no vehicle service
        bad = _imports_without(["swarmdock.dashboards.recorder"], blocked)
        assert bad.returncode != 0 and "is not in this image" in bad.stderr


def test_a_tool_the_lean_image_lacks_says_what_to_install() -> None:
    run = _run_without(
        {"rerun"},
        "from swarmdock.tools.cli import main\nsys.exit(main(['dashboard', '--help']))\n",
    )
    assert run.returncode == 2
    assert "lacks 'rerun'" in run.stderr and "swarmdock-tools[eval]" in run.stderr


def test_the_exported_datasets_read_back_with_globox(tmp_path: Path) -> None:
    """globox (a reader of many detection formats, not ours) finds the same images and boxes."""
    import globox

    voc, yolo = tmp_path / "voc", tmp_path / "yolo"
    dataset.write(voc, 12, 42, "voc", progress=False)
    dataset.write(yolo, 12, 42, "yolo", progress=False)
    ours = {Path(s.image_path).stem: s for s in dataset.read(voc)}
    theirs = globox.AnnotationSet.from_pascal_voc(voc / "Annotations")
    assert len(theirs) == 12
    for ann in theirs:
        mine = ours[Path(str(ann.image_id)).stem]
        assert (ann.image_width, ann.image_height) == (mine.width_px, mine.height_px)
        # the file's corners are VOC's 1-based pixels; our reader gives 0-based ones
        assert sorted((round(b.xmin), round(b.ymin)) for b in ann.boxes) == sorted(
            (round(b.x_min) + 1, round(b.y_min) + 1) for b in mine.boxes
        )
    split = {}
    for part in ("train", "val"):
        got = globox.AnnotationSet.from_yolo_v5(
            yolo / "labels" / part, image_folder=yolo / "images" / part
        )
        split[part] = len(got)
        for ann in got:
            mine = ours[Path(str(ann.image_id)).stem]
            assert len(ann.boxes) == len(mine.boxes)
            for a, b in zip(
                sorted(ann.boxes, key=lambda b: b.xmin),
                sorted(mine.boxes, key=lambda b: b.x_min),
                strict=True,
            ):
                # VOC corners are 1-based whole pixels, YOLO's centres normalised: a pixel apart
                assert a.label == "0"
                assert abs(a.xmin - b.x_min) <= 1.5 and abs(a.ymax - b.y_max) <= 1.5
    assert split["train"] + split["val"] == 12 and split["val"] >= 1
