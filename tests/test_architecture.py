"""The layout's promises, checked the way a tool or a new user would meet them: one import name
per file, pure cores, one error tree, and runs that are the same from two processes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PORTIONS = ("schemas", "runtime", "sim", "edge", "services", "swarm", "dashboards", "tools")

#: the algorithm cores: importing any of them must not load Zenoh
CORES = (
    "swarmdock.schemas.messages",
    "swarmdock.schemas.keys",
    "swarmdock.schemas.vehicle",
    "swarmdock.sim.physics",
    "swarmdock.sim.world",
    "swarmdock.sim.render",
    "swarmdock.sim.scenarios",
    "swarmdock.services.align.alignment",
    "swarmdock.services.align.gate",
    "swarmdock.services.docking.fsm",
    "swarmdock.services.docking.guidance",
    "swarmdock.services.docking.params",
    "swarmdock.services.fusion.filter",
    "swarmdock.services.fusion.cycle",
    "swarmdock.services.fusion.params",
    "swarmdock.services.hue.detector",
    "swarmdock.services.hue.params",
    "swarmdock.services.motion.condition",
    "swarmdock.services.motion.watchdog",
    "swarmdock.services.nn.detector",
    "swarmdock.runtime.frames",
    "swarmdock.runtime.settings",
)


def _python(code: str, *, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=cwd
    )


@pytest.mark.parametrize("module", CORES)
def test_a_core_imports_no_zenoh(module: str) -> None:
    out = _python(f"import sys, {module}; print('zenoh' in sys.modules)")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False", f"importing {module} loads zenoh"


def test_the_check_above_can_fail() -> None:
    out = _python("import sys, swarmdock.runtime.bus; print('zenoh' in sys.modules)")
    assert out.stdout.strip() == "True"


@pytest.mark.parametrize(
    "module",
    [
        "swarmdock.services.motion.main",
        "swarmdock.services.charger.main",
        "swarmdock.services.docking.main",
    ],
)
def test_services_with_no_pixels_load_no_numpy(module: str) -> None:
    # ~10 MiB resident a process: the frame's type in the hardware interfaces is for mypy only
    out = _python(f"import sys, {module}; print('numpy' in sys.modules)")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False", f"importing {module} loads numpy"


def test_no_symbolic_links_in_the_tree() -> None:
    files = subprocess.run(
        ["git", "ls-files", "-s"], capture_output=True, text=True, cwd=ROOT, check=True
    ).stdout.splitlines()
    links = [line.split("\t")[1] for line in files if line.startswith("120000")]
    assert links == []


@pytest.mark.parametrize("portion", PORTIONS)
def test_a_second_import_name_is_impossible_or_refused(portion: str) -> None:
    # from the repository root, as pytest, scripts and a curious user see it
    bare = _python(f"import {portion}.messages")
    assert bare.returncode != 0 and "ModuleNotFoundError" in bare.stderr
    nested = _python(f"import {portion}.swarmdock.{portion}")
    assert nested.returncode != 0
    assert f"import this package as swarmdock.{portion}" in nested.stderr


def test_every_file_has_one_module_name() -> None:
    out = _python(
        "import swarmdock.schemas.messages as a, importlib, sys\n"
        "import swarmdock.services.docking.fsm as f\n"
        "print(a.Mounting is f.Mounting if hasattr(f, 'Mounting') else True)\n"
        "print(sorted({m.__file__ for m in sys.modules.values()\n"
        "  if getattr(m, '__file__', None) and 'schemas/swarmdock' in m.__file__}) ==\n"
        "  sorted({m.__file__ for n, m in sys.modules.items() if n.startswith('swarmdock.schemas')\n"
        "  and getattr(m, '__file__', None)}))"
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True"]


def test_one_error_tree() -> None:
    from swarmdock.edge.errors import EdgeError
    from swarmdock.runtime.errors import RuntimeError_
    from swarmdock.schemas.errors import SchemaError, SwarmdockError
    from swarmdock.sim.errors import SimError
    from swarmdock.tools.errors import ToolError, WiringError
    from swarmdock.tools.mission import MissionError

    for err in (EdgeError, RuntimeError_, SchemaError, SimError, ToolError, WiringError):
        assert issubclass(err, SwarmdockError), err
    assert issubclass(MissionError, SwarmdockError)


def test_the_real_path_shares_the_vehicle_facts_with_the_simulator() -> None:
    import math

    from swarmdock.schemas.vehicle import DOCK_COUNT, dock_bearing_rad
    from swarmdock.services.docking.guidance import dock_velocity
    from swarmdock.sim.world import Dock

    for i in range(DOCK_COUNT):
        assert Dock(i).bearing_rad == dock_bearing_rad(i)
        b = dock_bearing_rad(i)
        assert dock_velocity(1.0, i) == pytest.approx((math.cos(b), math.sin(b)), abs=1e-12)
    with pytest.raises(ValueError):
        dock_bearing_rad(DOCK_COUNT)


def test_the_shipped_alignment_template_is_the_twins_dock_housing() -> None:
    import cv2
    import numpy as np

    from swarmdock.services.align.config import SHIPPED_TEMPLATE
    from swarmdock.sim.render import dock_template

    shipped = cv2.imread(str(SHIPPED_TEMPLATE), cv2.IMREAD_COLOR)
    assert shipped is not None and np.array_equal(shipped, dock_template())


def _dataset_digest(out: Path, seed: int) -> str:
    code = (
        "import hashlib, pathlib, sys\n"
        "from swarmdock.tools import dataset\n"
        f"out = pathlib.Path({str(out)!r})\n"
        f"dataset.write(out, 24, {seed}, 'voc', progress=False)\n"
        "h = hashlib.sha256()\n"
        "for p in sorted(out.rglob('*')):\n"
        "    if p.is_file(): h.update(p.relative_to(out).as_posix().encode()); h.update(p.read_bytes())\n"
        "print(h.hexdigest())\n"
    )
    out_ = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONHASHSEED": "random", "PATH": "/usr/bin:/bin"},
    )
    assert out_.returncode == 0, out_.stderr
    return out_.stdout.strip()


def test_two_processes_write_byte_identical_datasets(tmp_path: Path) -> None:
    a = _dataset_digest(tmp_path / "a", 11)
    b = _dataset_digest(tmp_path / "b", 11)
    assert a == b
    assert _dataset_digest(tmp_path / "c", 12) != a  # the digest does see the content


def test_two_processes_build_the_same_worlds() -> None:
    code = (
        "import hashlib\n"
        "from swarmdock.sim import scenarios\n"
        "from swarmdock.sim.world import World\n"
        "h = hashlib.sha256()\n"
        "for name, args in (('demo', {}), ('lake', {}), ('lagoon', {}),\n"
        "                   ('trial', {'distance_m': 4.5, 'condition': 'turbulent'})):\n"
        "    w = World(scenarios.build(name, 7, args))\n"
        "    w.set_speed_refs(0.3, 0.0, 0.1)\n"
        "    for _ in range(200): w.step(0.02)\n"
        "    h.update(w.snapshot(apad_id='a', sender_id='s', now_ns=0).model_dump_json().encode())\n"
        "print(h.hexdigest())\n"
    )
    runs = [
        subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=120,
            env={"PYTHONHASHSEED": str(s), "PATH": "/usr/bin:/bin"},
        )
        for s in (1, 2)
    ]
    for r in runs:
        assert r.returncode == 0, r.stderr
    assert runs[0].stdout == runs[1].stdout
