"""The declared wiring holds the code to it: every service of the simulated aPad is started as its
own process, asked what it declared on the bus, and compared with the wiring file and the key
catalogue (as the JSON-Schema drift test does for messages)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import CATALOGUE
from swarmdock.tools import wiring as w
from swarmdock.tools.errors import WiringError
from swarmdock.tools.launcher import Stack, sim_wiring

ROOT = Path(__file__).resolve().parents[1]


def declared_drift(
    stack: Stack, wiring: w.Wiring, timeout_s: float = 20.0
) -> tuple[list[str], dict[str, int]]:
    """Every service's drift from the wiring (and its pid), once its declarations settle: a
    service holds its liveliness token before its ``main`` has declared its inputs and outputs,
    so a busy machine may answer an early status with only the runtime's part."""
    assert stack.bus is not None
    deadline = time.monotonic() + timeout_s
    while True:
        problems, pids = [], {}
        for service in wiring.services:
            status = stack.bus.request(
                stack.keys.service_status(service), m.ServiceStatus, timeout_s=5.0
            )
            pids[service] = status.pid
            problems += w.drift(
                wiring,
                service,
                status.declared,
                namespace=stack.keys.namespace,
                vehicle_id=stack.keys.vehicle_id,
            )
        if not problems or time.monotonic() > deadline:
            return problems, pids
        time.sleep(0.5)


def test_every_running_service_declares_what_the_wiring_file_says(tmp_path: Path) -> None:
    wiring = sim_wiring()
    with Stack(wiring, vehicle_id="wired", log_dir=tmp_path) as stack:
        assert stack.wait_alive(90) == []
        problems, _ = declared_drift(stack, wiring)
    assert problems == []


def test_the_shore_station_declares_what_its_wiring_says(tmp_path: Path) -> None:
    """The voting broker and the live dashboard of ``shore-real.toml`` (on the wall clock). The
    stack runs as apad1, the aPad the dashboard follows, so its detail keys are that vehicle's."""
    from swarmdock.tools.launcher import free_port

    wiring = w.load(w.SHORE_WIRING)
    args = {
        "dashboard": ["--web-port", str(free_port()), "--grpc-port", str(free_port())],
        "broker": ["--set", f"ledger={tmp_path / 'ledger.sqlite'}"],
    }
    with Stack(wiring, vehicle_id="apad1", log_dir=tmp_path, service_args=args) as stack:
        assert stack.wait_alive(60) == []
        problems, _ = declared_drift(stack, wiring)
    assert problems == []


def test_drift_names_what_differs() -> None:
    wiring = sim_wiring()
    D, K = m.Declaration, m.DeclarationKind
    declared = [
        D(kind=K.PUBLISHER, key="swarmdock/apad/x/detection/hue"),
        D(kind=K.SUBSCRIBER, key="swarmdock/apad/x/track"),  # hue does not read tracks
        D(kind=K.PUBLISHER, key="swarmdock/apad/x/nowhere"),
    ]
    problems = w.drift(wiring, "hue", declared, namespace="swarmdock", vehicle_id="x")
    text = "\n".join(problems)
    assert "subscribes '<ns>/apad/<vehicle>/track' but the wiring file does not say so" in text
    assert "'swarmdock/apad/x/nowhere' matches no catalogue key" in text
    assert "the wiring file says subscribes '<ns>/apad/<vehicle>/camera/rgb', it did not" in text


@pytest.mark.parametrize("path", [w.SIM_WIRING, w.REAL_WIRING, w.SHORE_WIRING])
def test_the_catalogue_names_every_publisher_and_subscriber_of_the_wiring(path: Path) -> None:
    assert w.catalogue_drift(w.load(path)) == []


def test_the_real_wiring_is_the_simulated_one_less_the_simulator() -> None:
    sim, real = w.load(w.SIM_WIRING), w.load(w.REAL_WIRING)
    assert list(real.services) == [s for s in sim.services if s != "sim"]
    assert real.clock == "wall" and real.runtime == sim.runtime
    for name, svc in real.services.items():
        for kind, keys in sim.services[name].by_kind().items():
            assert svc.by_kind()[kind] == {k for k in keys if not k.startswith("<ns>/sim/")}, name
        assert all(v != "sim" for v in svc.settings.values()), name


@pytest.mark.parametrize(
    ("compose", "path"),
    [
        ("docker-compose.yml", w.REAL_WIRING),
        ("docker-compose.sim.yml", w.SIM_WIRING),
        ("docker-compose.shore.yml", w.SHORE_WIRING),
    ],
)
def test_the_compose_files_are_generated_from_the_wiring(compose: str, path: Path) -> None:
    target = "" if compose == "docker-compose.yml" else compose
    want = w.compose(w.load(path), source=path.name, target=target)
    assert (ROOT / compose).read_text() == want, (
        f"run `swarmdock wiring {path.name} --compose {compose}`"
    )


def test_bad_wiring_files_are_refused_with_the_reason(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("name = ")
    with pytest.raises(WiringError, match="not TOML"):
        w.load(bad)
    bad.write_text('name = "x"\nclock = "sim"\n[runtime]\n[services.hue]\nsubscribes = ["a/b"]\n')
    with pytest.raises(WiringError, match="'a/b' is not in the key catalogue"):
        w.load(bad)
    bad.write_text('name = "x"\nclock = "fast"\n[runtime]\n[services]\n')
    with pytest.raises(WiringError, match="clock"):
        w.load(bad)
    with pytest.raises(WiringError, match="cannot read"):
        w.load(tmp_path / "missing.toml")


def test_every_catalogue_key_is_someones() -> None:
    wiring = sim_wiring()
    used: set[str] = set()
    for svc in [wiring.runtime, *wiring.services.values()]:
        for keys in svc.by_kind().values():
            used |= keys
    # keys of parts that are not in the vehicle wiring (swarm, aMussels, shore, stepped sim)
    elsewhere = {s.key for s in CATALOGUE if "amussel" in s.key or "swarm/" in s.key}
    # stepped and lockstep simulation, IR mode
    elsewhere |= {
        "<ns>/sim/<vehicle>/step",
        "<ns>/sim/<vehicle>/lockstep/<service>",
        "<ns>/apad/<vehicle>/camera/ir",
        "<ns>/apad/<vehicle>/camera/ir/jpeg",
    }
    assert {s.key for s in CATALOGUE} - used - elsewhere == set()


def test_composed_services_declare_the_same_and_share_a_process(tmp_path: Path) -> None:
    wiring = sim_wiring()
    for name in ("hue", "nn", "align"):
        wiring.services[name].process = "perception"
    for name in ("fusion", "docking"):
        wiring.services[name].process = "control"
    with Stack(wiring, vehicle_id="composed", log_dir=tmp_path) as stack:
        assert list(stack.procs) == [
            "sim",
            "camera",
            "motion",
            "charger",
            "perception",
            "control",
            "broker",
        ]
        assert stack.wait_alive(90) == [], (tmp_path / "perception.log").read_text()[-2000:]
        problems, pids = declared_drift(stack, wiring)
        assert problems == []
        assert pids["hue"] == pids["nn"] == pids["align"] == stack.procs["perception"].pid
        assert pids["fusion"] == pids["docking"] != pids["hue"]
        detail = {
            s: stack.bus.request(stack.keys.service_status(s), m.ServiceStatus).detail
            for s in ("hue", "nn", "align", "fusion", "docking", "camera")
        }
        # one Zenoh session a process (the same settings), each service's own declarations
        assert detail["hue"]["zid"] == detail["nn"]["zid"] == detail["align"]["zid"]
        assert detail["fusion"]["zid"] == detail["docking"]["zid"] != detail["hue"]["zid"]
        assert detail["camera"]["zid"] not in (detail["hue"]["zid"], detail["fusion"]["zid"])
        # the wiring's niceness, thread by thread in one process: nn and align yield to hue
        assert (detail["nn"]["nice"], detail["align"]["nice"], detail["hue"]["nice"]) == (10, 10, 0)
        stack.restart("nn")  # a hosted service restarts with its process
        assert stack.wait_alive(60) == []
        codes = stack.stop()
    assert all(c == 0 for c in codes.values()), codes


COMPOSE_SPEC = ROOT / "tests" / "data" / "compose-spec.json"  # compose-spec 170098b, Apache-2.0
COMPOSE_FILES = ["docker-compose.yml", "docker-compose.sim.yml", "docker-compose.shore.yml"]


def _compose_errors(doc: object) -> list[str]:
    import json

    from jsonschema import Draft7Validator

    validator = Draft7Validator(json.loads(COMPOSE_SPEC.read_text()))
    return [f"{'/'.join(map(str, e.path))}: {e.message}" for e in validator.iter_errors(doc)]


@pytest.mark.parametrize("compose", COMPOSE_FILES)
def test_the_compose_files_follow_the_compose_specification(compose: str) -> None:
    import yaml

    assert _compose_errors(yaml.safe_load((ROOT / compose).read_text())) == []


def test_the_compose_check_can_fail() -> None:
    import yaml

    doc = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    doc["services"]["hue"]["comand"] = ["hue"]  # a typo compose would refuse
    doc["services"]["nn"]["restart"] = 5
    errors = _compose_errors(doc)
    assert any("comand" in e for e in errors) and any(e.startswith("services/nn") for e in errors)


def _default_env(value: str) -> str:
    """Compose's ``${NAME:-default}`` with nothing set: the default."""
    import re

    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", value)


@pytest.mark.parametrize("compose", COMPOSE_FILES)
def test_every_compose_command_is_a_swarmdock_service_with_valid_settings(
    compose: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """What each container would run, parsed by the service's own command line and settings
    (with the compose environment), without starting it; the image's build context and the
    health checks' command too. The certificates the secure file mounts are made by
    ``scripts/make-certs`` for the identities it names, as the README says."""
    import importlib
    import subprocess

    import yaml

    from swarmdock.runtime.settings import ServiceSettings
    from swarmdock.tools.cli import COMMANDS

    doc = yaml.safe_load((ROOT / compose).read_text())
    certs = tmp_path / "certs"
    who = "shore" if "shore" in compose else "apad1"
    names = [f"{who}-{n}" for n in doc["services"]]
    subprocess.run(
        [ROOT / "scripts" / "make-certs", certs, *names], check=True, capture_output=True
    )

    def here(value: str) -> str:  # the container's paths on this machine
        return _default_env(value).replace(w.CERTS_IN_CONTAINER, str(certs))

    dockerfile = (ROOT / "Dockerfile").read_text()
    checked = 0
    for name, svc in doc["services"].items():
        if str(svc.get("image", "")).startswith("eclipse/zenoh"):
            continue  # the official router image
        # the image's build: a stage of the Dockerfile (vehicle, or shore with the dashboard)
        build = svc["build"]
        assert build["context"] == "." and f" AS {build['target']}" in dockerfile
        assert svc["image"] == f"swarmdock-{build['target']}:latest"
        for k, v in svc["environment"].items():
            monkeypatch.setenv(k, here(str(v)))
        argv = [here(a) for a in svc["command"]]
        command = COMMANDS.get(argv[0])
        assert command is not None and command.service, f"{name}: {argv[0]!r} is no service"
        module = importlib.import_module(command.target.split(":")[0])
        settings = module.SPEC.settings(argv[1:])
        assert isinstance(settings, ServiceSettings), f"{name}: {argv} refused"
        check = [_default_env(a) for a in svc["healthcheck"]["test"]]
        assert check[:4] == ["CMD", "swarmdock", "health", name]
        checked += 1
    assert checked >= (2 if who == "shore" else 8)


def test_a_compose_file_for_one_vehicle_file_reads_it_in_every_container(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`swarmdock wiring --real --compose F --config apad7.toml`: the vehicle's id, its file
    mounted and read by each service, its ports instead of the wiring's, its devices mapped."""
    import importlib

    import yaml

    from swarmdock.runtime.settings import ServiceSettings
    from swarmdock.tools.cli import COMMANDS

    config = tmp_path / "apad7.toml"
    config.write_text(
        'vehicle_id = "apad7"\n'
        '[services.camera]\nsource = "/dev/video2"\nmounting = "ccw90"\n'
        '[services.motion]\nport = "/dev/ttyUSB3"\n'
    )
    out = tmp_path / "docker-compose.apad7.yml"
    assert w.main(["--real", "--compose", str(out), "--config", str(config)]) == 0
    doc = yaml.safe_load(out.read_text())
    assert _compose_errors(doc) == []
    camera, motion = doc["services"]["camera"], doc["services"]["motion"]
    assert "source=/dev/video0" not in camera["command"] and "driver=video" in camera["command"]
    assert camera["devices"] == ["/dev/ttyUSB1:/dev/ttyUSB1", "/dev/video2:/dev/video2"]
    assert motion["devices"] == ["/dev/ttyUSB3:/dev/ttyUSB3"]
    assert f"./apad7.toml:{w.VEHICLE_FILE_IN_CONTAINER}:ro" in motion["volumes"]
    assert "${VEHICLE:-apad7}" in " ".join(camera["command"])  # its identity by default
    # what each container runs, with the file (and certificates) where the container has them
    import subprocess

    certs = tmp_path / "certs"
    subprocess.run(
        [ROOT / "scripts" / "make-certs", certs, "apad7-camera", "apad7-motion", "apad7-hue"],
        check=True,
        capture_output=True,
    )

    def here(value: str) -> str:
        return (
            _default_env(value)
            .replace(w.VEHICLE_FILE_IN_CONTAINER, str(config))
            .replace(w.CERTS_IN_CONTAINER, str(certs))
        )

    for name in ("camera", "motion", "hue"):
        svc = doc["services"][name]
        for k, v in svc["environment"].items():
            monkeypatch.setenv(k, here(str(v)))
        module = importlib.import_module(COMMANDS[name].target.split(":")[0])
        settings = module.SPEC.settings([here(a) for a in svc["command"][1:]])
        assert isinstance(settings, ServiceSettings) and settings.vehicle_id == "apad7"
        if name == "camera":
            assert settings.source == "/dev/video2" and settings.mounting.value == "ccw90"
        if name == "motion":
            assert settings.port == "/dev/ttyUSB3"
    # a section for a service the wiring does not have is refused, naming it
    config.write_text('vehicle_id = "apad7"\n[services.sonar]\nport = "/dev/ttyUSB9"\n')
    with pytest.raises(WiringError, match="has no service sonar"):
        w.compose(w.load(w.REAL_WIRING), source="apad-real.toml", config=config)
