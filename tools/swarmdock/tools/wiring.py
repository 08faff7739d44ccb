"""The declared wiring of a vehicle: which services run, with which drivers and settings, and which
keys each one publishes, subscribes, serves, asks and watches (as dora's dataflow file does).

One TOML file per vehicle kind (``vehicles/apad-sim.toml``, ``vehicles/apad-real.toml``).
``swarmdock up`` starts what it lists, ``docker-compose.yml`` is generated from it
(``swarmdock wiring --compose``), and a test starts every service and holds what each really
declared on the bus to this file and to the key catalogue. Keys are written as the catalogue's
patterns (``<ns>/apad/<vehicle>/track``), so the file reads like the catalogue.
"""

from __future__ import annotations

import argparse
import functools
import json
import re
import sys
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from swarmdock.runtime import settings as settings_mod
from swarmdock.runtime.bus import MAX_WIRE_BYTES
from swarmdock.runtime.errors import SettingsError
from swarmdock.schemas.keys import CATALOGUE
from swarmdock.schemas.messages import Declaration, DeclarationKind
from swarmdock.tools.errors import WiringError

VEHICLES_DIR = Path(__file__).resolve().parent / "vehicles"
SIM_WIRING = VEHICLES_DIR / "apad-sim.toml"
REAL_WIRING = VEHICLES_DIR / "apad-real.toml"
#: the shore of a simulated swarm (voting broker, the aMussels' agents)
SHORE_SIM_WIRING = VEHICLES_DIR / "shore-sim.toml"
SHORE_WIRING = VEHICLES_DIR / "shore-real.toml"

#: what each kind of declaration is called in the file
FIELD_OF_KIND = {
    DeclarationKind.PUBLISHER: "publishes",
    DeclarationKind.SUBSCRIBER: "subscribes",
    DeclarationKind.QUERYABLE: "serves",
    DeclarationKind.QUERIER: "asks",
    DeclarationKind.LIVELINESS: "alive",
    DeclarationKind.LIVELINESS_WATCH: "watches",
}


class Ports(BaseModel):
    model_config = ConfigDict(extra="forbid")
    publishes: list[str] = Field(default_factory=list)
    subscribes: list[str] = Field(default_factory=list)
    serves: list[str] = Field(default_factory=list)
    asks: list[str] = Field(default_factory=list)
    alive: list[str] = Field(default_factory=list)
    watches: list[str] = Field(default_factory=list)

    def by_kind(self) -> dict[DeclarationKind, set[str]]:
        return {k: set(getattr(self, f)) for k, f in FIELD_OF_KIND.items()}


class ServiceWiring(Ports):
    #: settings given to the service (``--set key=value``): drivers, ports, rates
    settings: dict[str, str | int | float | bool] = Field(default_factory=dict)
    #: the clock this service follows (default: the vehicle's)
    clock: Literal["wall", "sim"] | None = None
    #: host devices the service's drivers open (mapped into its container)
    devices: list[str] = Field(default_factory=list)
    #: run in one process with the other services of the same name (`swarmdock host`); unset:
    #: a process of its own (the default, where isolation matters)
    process: str | None = Field(default=None, pattern=r"^[A-Za-z0-9_-]{1,64}$")
    #: host folders mounted into its container (``host:container``): what it keeps
    volumes: list[str] = Field(default_factory=list)


class Wiring(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    description: str = ""
    clock: Literal["wall", "sim"]
    #: deployments of this wiring use TLS with mutual authentication and the router's access
    #: control (the generated compose file mounts certs/ and router.json5)
    secure: bool = False
    #: what the runtime declares for every service (liveliness, status, heartbeat, clock)
    runtime: Ports
    #: a vehicle (its devices, the aPad's services) or the shore station (joins the vehicles)
    role: Literal["vehicle", "shore"] = "vehicle"
    #: in start order
    services: dict[str, ServiceWiring]

    def expected(self, service: str) -> dict[DeclarationKind, set[str]]:
        """Every key pattern ``service`` should declare, the runtime's included."""
        svc = self.services[service]
        out = svc.by_kind()
        for kind, keys in self.runtime.by_kind().items():
            if kind == DeclarationKind.SUBSCRIBER and (svc.clock or self.clock) == "wall":
                keys = {k for k in keys if k != "<ns>/clock"}
            out[kind] |= keys
        return out

    def service_args(self, skip: Mapping[str, Iterable[str]] | None = None) -> dict[str, list[str]]:
        """Command-line arguments per service from its ``settings``, less the keys in
        ``skip[service]`` (a vehicle file sets those: it wins over the wiring's defaults)."""
        skip = skip or {}
        return {
            name: [
                a
                for k, v in svc.settings.items()
                if k not in set(skip.get(name, ()))
                for a in ("--set", f"{k}={str(v).lower() if isinstance(v, bool) else v}")
            ]
            for name, svc in self.services.items()
        }


def load(path: Path) -> Wiring:
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise WiringError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise WiringError(f"{path}: not TOML: {exc}") from None
    try:
        wiring = Wiring.model_validate(data)
    except ValidationError as exc:
        raise WiringError(f"{path}: {exc}") from None
    known = {spec.key for spec in CATALOGUE}
    for name, svc in {"runtime": wiring.runtime, **wiring.services}.items():
        for keys in svc.by_kind().values():
            for key in sorted(keys - known):
                raise WiringError(f"{path}: {name}: {key!r} is not in the key catalogue")
    return wiring


def with_dashboard(wiring: Wiring, *, web_port: int, grpc_port: int) -> Wiring:
    """``wiring`` plus the operator dashboard, live (the shore wiring's entry, following this
    vehicle): what ``swarmdock up --dashboard`` starts beside a vehicle's services."""
    entry = load(SHORE_WIRING).services["dashboard"].model_copy(deep=True)
    entry.settings = {"serve": True, "web_port": web_port, "grpc_port": grpc_port}
    out = wiring.model_copy(deep=True)
    out.services["dashboard"] = entry
    return out


#: the on-board layout's second process: the services that take a frame's longest work and
#: whose output the frame -> command path does not wait for (the network's detections only add
#: measurements, the alignment only trims the pan), so they share no interpreter lock with it
OFF_PATH = ("nn", "align")


def composed(
    wiring: Wiring, *, process: str = "vehicle", apart: Mapping[str, str] | None = None
) -> Wiring:
    """``wiring`` with every service but the simulator in one process (composition), the
    simulator in its own; ``apart``: services put in another process instead (service ->
    process name, e.g. ``{s: "perception" for s in OFF_PATH}``, or ``{"sim": process}`` for
    the simulator in the vehicle's)."""
    out = wiring.model_copy(deep=True)
    apart = apart or {}
    for name, svc in out.services.items():
        svc.process = apart.get(name, None if name == "sim" else process)
    return out


_PLACEHOLDER = re.compile(r"<(\w+)>")


@functools.lru_cache(maxsize=512)
def _pattern_regex(pattern: str, namespace: str, vehicle_id: str) -> re.Pattern[str]:
    out, pos = [], 0
    for m in _PLACEHOLDER.finditer(pattern):
        out.append(re.escape(pattern[pos : m.start()]))
        name = m.group(1)
        if name == "ns":
            out.append(re.escape(namespace))
        elif name == "vehicle":  # this vehicle, or every vehicle (the swarm's wildcards)
            out.append(f"(?:{re.escape(vehicle_id)}|\\*)")
        else:  # a concrete chunk or a wildcard for it
            out.append(r"(?:[A-Za-z0-9_\-]+|\*|\*\*)")
        pos = m.end()
    out.append(re.escape(pattern[pos:]))
    return re.compile("^" + "".join(out) + "$")


def catalogue_pattern(key: str, *, namespace: str, vehicle_id: str) -> str | None:
    """The catalogue pattern a concrete key (or key expression) belongs to, if any."""
    if key.startswith(f"{namespace}/@alive/"):  # a token, or a watch over tokens
        return "<ns>/@alive/<vehicle>/<service>"
    for spec in CATALOGUE:
        if _pattern_regex(spec.key, namespace, vehicle_id).match(key):
            return spec.key
    return None


def drift(
    wiring: Wiring,
    service: str,
    declared: list[Declaration],
    *,
    namespace: str,
    vehicle_id: str,
) -> list[str]:
    """Where what ``service`` declared differs from its wiring (empty: none)."""
    got: dict[DeclarationKind, set[str]] = {k: set() for k in FIELD_OF_KIND}
    problems = []
    for d in declared:
        pattern = catalogue_pattern(d.key, namespace=namespace, vehicle_id=vehicle_id)
        if pattern is None:
            problems.append(f"{service}: {d.kind.value} {d.key!r} matches no catalogue key")
            continue
        got[d.kind].add(pattern)
    want = wiring.expected(service)
    for kind, field in FIELD_OF_KIND.items():
        for key in sorted(got[kind] - want[kind]):
            problems.append(f"{service}: {field} {key!r} but the wiring file does not say so")
        for key in sorted(want[kind] - got[kind]):
            problems.append(f"{service}: the wiring file says {field} {key!r}, it did not")
    return problems


def catalogue_drift(wiring: Wiring) -> list[str]:
    """Where the catalogue's publisher / subscriber columns disagree with the wiring file."""
    by_key = {spec.key: spec for spec in CATALOGUE}
    problems = []
    for name, svc in wiring.services.items():
        for key in svc.publishes + svc.serves:
            if not re.search(rf"\b{name}\b", by_key[key].publisher):
                problems.append(f"catalogue {key!r}: publisher column does not name {name}")
        for key in svc.subscribes:
            if not re.search(rf"\b{name}\b|every service", by_key[key].subscribers):
                problems.append(f"catalogue {key!r}: subscribers column does not name {name}")
    return problems


#: the Zenoh ACL messages each kind of declaration needs at the router (ingress: from the client)
_ACL_MESSAGES = {
    DeclarationKind.PUBLISHER: ["put", "delete"],
    DeclarationKind.SUBSCRIBER: ["declare_subscriber"],
    DeclarationKind.QUERYABLE: ["declare_queryable", "reply"],
    DeclarationKind.QUERIER: ["query"],
    DeclarationKind.LIVELINESS: ["liveliness_token"],
    DeclarationKind.LIVELINESS_WATCH: ["declare_liveliness_subscriber", "liveliness_query"],
}
_ALL_MESSAGES = sorted({msg for msgs in _ACL_MESSAGES.values() for msg in msgs})


def identity(vehicle_id: str, service: str) -> str:
    """The certificate common name of one service of one vehicle."""
    return f"{vehicle_id}-{service}"


def concrete(pattern: str, *, namespace: str, vehicle_id: str, service: str) -> str:
    """A catalogue pattern as the key expression one service of one vehicle may use."""
    key = pattern.replace("<ns>", namespace).replace("<vehicle>", vehicle_id)
    return _PLACEHOLDER.sub(lambda m: service if m.group(1) == "service" else "*", key)


def _swarm_wide(kind: DeclarationKind, pattern: str) -> bool:
    """The brokers' keys a broker hears and asks of every vehicle (statuses, votes, tables):
    its wiring names them with ``<vehicle>``, which means "any" there."""
    return kind in (DeclarationKind.SUBSCRIBER, DeclarationKind.QUERIER) and "/broker/" in pattern


def member_rules(namespace: str, member: str) -> list[dict[str, object]]:
    """What another swarm member's router (certificate ``<vehicle>-router``: another aPad's or
    the shore's) may bring into this router: the swarm protocol (requests, the aMussels' keys,
    the brokers' statuses, votes and tables) and its own vehicle's broker and liveliness, never
    a command key or another vehicle's name."""
    v = member.removesuffix("-router")
    swarm = [f"{namespace}/swarm/**", f"{namespace}/amussel/**"]
    own_broker = [f"{namespace}/apad/{v}/broker/**"]
    rule: list[tuple[str, list[str], list[str]]] = [
        ("put", ["put", "delete"], [*swarm, *own_broker]),
        ("sub", ["declare_subscriber"], [*swarm, f"{namespace}/apad/*/broker/**"]),
        ("serve", ["declare_queryable", "reply"], own_broker),
        (
            "ask",
            ["query"],
            [f"{namespace}/apad/*/broker/vote", f"{namespace}/apad/*/broker/requests"],
        ),
        ("alive", ["liveliness_token"], [f"{namespace}/@alive/{v}/**"]),
        (
            "watch",
            ["declare_liveliness_subscriber", "liveliness_query"],
            [f"{namespace}/@alive/**"],
        ),
    ]
    return [
        {
            "id": f"member-{v}-{name}",
            "messages": messages,
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": keys,
        }
        for name, messages, keys in rule
    ]


def access_control(
    wiring: Wiring,
    *,
    namespace: str,
    vehicle_id: str,
    operators: list[str],
    members: list[str] | None = None,
) -> dict[str, object]:
    """The vehicle router's Zenoh access control, least privilege from the wiring: each service
    (identified by its certificate, ``<vehicle>-<service>``) may publish, serve, subscribe, ask
    and watch exactly what its wiring says; the ``operators`` (shore identities) may watch
    everything and ask any queryable (the docking commands among them) but publish nothing.
    Everything else is denied, so an authenticated peer without the role cannot move the aPad.
    ``members``: the other swarm members' routers (``<vehicle>-router``), which may bring the
    swarm protocol in (:func:`member_rules`), and nothing else."""
    rules: list[dict[str, object]] = [
        {  # every identity receives what it is allowed to see (the router's side of the flow)
            "id": "deliver",
            "messages": _ALL_MESSAGES,
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [f"{namespace}/**", f"{namespace}/@alive/**"],
        },
        {
            "id": "operate",
            "messages": [
                "declare_subscriber",
                "query",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [f"{namespace}/**", f"{namespace}/@alive/**"],
        },
    ]
    subjects: list[dict[str, object]] = [
        {"id": "operators", "cert_common_names": sorted(operators)}
    ]
    policies: list[dict[str, object]] = [
        {"id": "operators", "rules": ["deliver", "operate"], "subjects": ["operators"]}
    ]
    for name in wiring.services:
        ids = []
        for kind, patterns in wiring.expected(name).items():
            keys = sorted(
                {
                    # a liveliness watch looks at every vehicle's services, as declared
                    f"{namespace}/@alive/**"
                    if kind == DeclarationKind.LIVELINESS_WATCH
                    else concrete(
                        p,
                        namespace=namespace,
                        vehicle_id="*" if _swarm_wide(kind, p) else vehicle_id,
                        service=name,
                    )
                    for p in patterns
                }
            )
            if not keys:
                continue
            rule_id = f"{name}-{FIELD_OF_KIND[kind]}"
            rules.append(
                {
                    "id": rule_id,
                    "messages": _ACL_MESSAGES[kind],
                    "flows": ["ingress"],
                    "permission": "allow",
                    "key_exprs": keys,
                }
            )
            ids.append(rule_id)
        rules.append(  # its health check asks its own status, with its own identity
            {
                "id": f"{name}-health",
                "messages": ["query"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": [f"{namespace}/apad/{vehicle_id}/service/{name}/status"],
            }
        )
        ids.append(f"{name}-health")
        subjects.append({"id": name, "cert_common_names": [identity(vehicle_id, name)]})
        policies.append({"id": name, "rules": ["deliver", *ids], "subjects": [name]})
    for member in sorted(set(members or [])):
        v = member.removesuffix("-router")
        extra = member_rules(namespace, member)
        rules += extra
        subjects.append({"id": f"member-{v}", "cert_common_names": [member]})
        policies.append(
            {
                "id": f"member-{v}",
                "rules": ["deliver", *[r["id"] for r in extra]],
                "subjects": [f"member-{v}"],
            }
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


_COMPOSE_HEAD = """\
# GENERATED from {source} by `swarmdock wiring --compose`; edit the wiring file, not this.
{about}
#
#   {run}
#
# Not exercised here: the development machine has no Docker engine. `swarmdock up` runs the
# same set of processes without Docker.
x-service: &service
  image: swarmdock-{image}:latest
  build: {{context: ., target: {image}}}
  restart: unless-stopped
  network_mode: host
  ipc: host  # one /dev/shm: the camera's raw frames reach the detectors in shared memory
  environment:
    SWARMDOCK_VEHICLE_ID: ${{VEHICLE:-{default_id}}}
    SWARMDOCK_NAMESPACE: ${{NAMESPACE:-swarmdock}}
    SWARMDOCK_ZENOH__MODE: client
    SWARMDOCK_ZENOH__CONNECT: '["{scheme}/127.0.0.1:7447"]'
    SWARMDOCK_CLOCK: {clock}{tls_env}
  depends_on: [router]

services:
  router:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    network_mode: host
{router}"""

_ABOUT = {
    "vehicle": """\
# One aPad: a Zenoh router (the vehicle's own) and every service as its own container, each a
# client of the router. The router listens on the vehicle's WiFi and dials the shore's and the
# other aPads' routers (Zenoh >= 1.9: peers do not relay; vehicles mesh through their routers).""",
    "shore": """\
# The shore station: a Zenoh router the aPads' routers dial over the WiFi, the voting broker
# (the swarm's request table; its ledger and the aMussels' data logs, the swarm's store, in
# ./store) and the operator dashboard (rerun's web viewer on http://<shore>:9090).""",
}
_RUN = {
    "vehicle": 'VEHICLE=apad1 SWARM_ROUTERS=\'["tcp/shore.local:7447","tcp/apad2.local:7447"]\' '
    "docker compose{file_flag} up",
    "shore": "docker compose{file_flag} up",
}

# a vehicle's router dials the swarm's routers (a JSON list, e.g. the shore's and the other
# aPads'); the shore's only listens: the vehicles dial it
_PLAIN_ROUTER = {
    "vehicle": """\
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting", "--cfg", 'connect/endpoints:${{SWARM_ROUTERS:-{routers}}}']
""",
    "shore": """\
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
""",
}
# the router's config (TLS identity, mTLS, the ACL for this vehicle, the routers it dials) comes
# from `swarmdock wiring --router-config router.json5 --vehicle <id> --member ... --connect ...`,
# certs from make-certs
_SECURE_ROUTER = """\
    command: ["-c", "/etc/swarmdock/router.json5"]
    volumes: ["./certs:/etc/swarmdock/certs:ro", "./router.json5:/etc/swarmdock/router.json5:ro"]
"""
CERTS_IN_CONTAINER = "/etc/swarmdock/certs"


def router_config(
    wiring: Wiring,
    *,
    namespace: str,
    vehicle_id: str,
    operators: list[str],
    certs: str,
    members: list[str] | None = None,
    connect: list[str] | None = None,
) -> dict[str, object]:
    """The vehicle router's Zenoh configuration for a secure deployment: TLS with mutual
    authentication on 7447 for the vehicle's services, other vehicles' routers and the shore
    (``members``, their routers' identities; ``connect``, the endpoints of those it dials),
    and the access control of :func:`access_control`."""
    cn = identity(vehicle_id, "router")
    return {
        "mode": "router",
        "listen": {"endpoints": ["tls/0.0.0.0:7447"]},
        "connect": {"endpoints": list(connect or [])},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {
                # as every service's session: no message over twice a frame is reassembled
                "rx": {"max_message_size": MAX_WIRE_BYTES},
                "tls": {
                    "root_ca_certificate": f"{certs}/ca.pem",
                    "enable_mtls": True,
                    "listen_certificate": f"{certs}/{cn}.pem",
                    "listen_private_key": f"{certs}/{cn}.key",
                    "connect_certificate": f"{certs}/{cn}.pem",
                    "connect_private_key": f"{certs}/{cn}.key",
                    "verify_name_on_connect": False,
                },
            }
        },
        "access_control": access_control(
            wiring, namespace=namespace, vehicle_id=vehicle_id, operators=operators, members=members
        ),
    }


#: where a compose file's vehicle file is mounted in every container
VEHICLE_FILE_IN_CONTAINER = "/etc/swarmdock/vehicle.toml"


def vehicle_file(path: Path) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """A vehicle file (shared settings at the top, one ``[services.<name>]`` section each):
    the whole document and its service sections."""
    try:
        doc = settings_mod.read_file(path)
    except SettingsError as exc:  # unreadable, or not TOML
        raise WiringError(str(exc)) from None
    if not settings_mod.is_vehicle_file(doc):
        raise WiringError(
            f"{path}: not a vehicle file (shared settings at the top, one [services.<name>] "
            "section per service)"
        )
    sections = {k: dict(v) for k, v in doc["services"].items() if isinstance(v, dict)}
    return doc, sections


def compose(
    wiring: Wiring,
    *,
    source: str,
    target: str = "",
    config: Path | None = None,
) -> str:
    """docker-compose.yml for one vehicle of this wiring; with ``config`` (a vehicle file), for
    that vehicle: its id, every container reading the file (mounted beside the compose file),
    what the file sets left out of the commands, and the devices it names mapped."""
    role = wiring.role
    default_id = "apad1" if role == "vehicle" else "shore"
    sections: dict[str, dict[str, Any]] = {}
    if config is not None:
        doc, sections = vehicle_file(config)
        default_id = str(doc.get("vehicle_id", default_id))
        unknown = sorted(set(sections) - set(wiring.services))
        if unknown:
            raise WiringError(
                f"{config}: {wiring.name} has no service {', '.join(unknown)} "
                f"(it has {', '.join(wiring.services)})"
            )
    file_flag = f" -f {target}" if target else ""
    lines = [
        _COMPOSE_HEAD.format(
            source=source,
            about=_ABOUT[role],
            run=_RUN[role].format(file_flag=file_flag),
            image=role,
            default_id=default_id,
            clock=wiring.clock,
            scheme="tls" if wiring.secure else "tcp",
            tls_env=f"\n    SWARMDOCK_ZENOH__TLS__ROOT_CA: {CERTS_IN_CONTAINER}/ca.pem"
            if wiring.secure
            else "",
            router=_SECURE_ROUTER
            if wiring.secure
            else _PLAIN_ROUTER[role].format(
                # a simulated aPad alone dials nobody unless told
                routers='["tcp/shore.local:7447"]' if wiring.clock == "wall" else "[]"
            ),
        )
    ]
    args = wiring.service_args(skip={k: v.keys() for k, v in sections.items()})
    for name, svc in wiring.services.items():
        cmd = [name, *args[name]]
        section = sections.get(name, {})
        if config is not None:
            cmd += ["--config", VEHICLE_FILE_IN_CONTAINER]
        # the wiring's devices, less those whose setting the vehicle file replaces, plus the
        # devices the file names
        replaced = {str(v) for k, v in svc.settings.items() if k in section}
        named = [v for v in section.values() if isinstance(v, str) and v.startswith("/dev/")]
        devices = [d for d in svc.devices if d not in replaced]
        devices += [d for d in named if d not in devices]
        if svc.clock is not None and svc.clock != wiring.clock:
            cmd += ["--clock", svc.clock]
        tls_sets: list[str] = []
        if wiring.secure:  # each service its own identity (compose fills in ${VEHICLE})
            own = f"{CERTS_IN_CONTAINER}/${{VEHICLE:-{default_id}}}-{name}"
            tls_sets = ["--set", f"zenoh.tls.certificate={own}.pem"]
            tls_sets += ["--set", f"zenoh.tls.private_key={own}.key"]
            cmd += tls_sets
        quoted = ", ".join(f'"{c}"' for c in cmd)
        block = f"  {name}:\n    <<: *service\n    command: [{quoted}]\n"
        if devices:
            block += "    devices: [" + ", ".join(f'"{d}:{d}"' for d in devices) + "]\n"
        volumes = [f"./certs:{CERTS_IN_CONTAINER}:ro"] if wiring.secure else []
        volumes += svc.volumes
        if config is not None:
            volumes.append(f"./{config.name}:{VEHICLE_FILE_IN_CONTAINER}:ro")
        if volumes:
            block += "    volumes: [" + ", ".join(f'"{v}"' for v in volumes) + "]\n"
        # healthy while the service answers its status as running (same identity, same bus)
        check = ", ".join(f'"{c}"' for c in ["swarmdock", "health", name, *tls_sets])
        block += (
            f'    healthcheck:\n      test: ["CMD", {check}]\n'
            "      interval: 10s\n      timeout: 5s\n      retries: 3\n"
        )

        lines.append(block)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock wiring",
        description="Check a vehicle's wiring file, print its services, or write the compose file "
        "generated from it.",
    )
    parser.add_argument(
        "file", nargs="?", type=Path, help="wiring file (default: the shipped apad-sim.toml)"
    )
    parser.add_argument("--real", action="store_true", help="the shipped apad-real.toml")
    parser.add_argument("--compose", type=Path, help="write docker-compose.yml here")
    parser.add_argument(
        "--config",
        type=Path,
        metavar="VEHICLE.toml",
        help="with --compose: for this vehicle file's aPad (its id, the file mounted into every "
        "container and read by each service, its ports and devices instead of the wiring's); "
        "keep the file beside the compose file",
    )
    parser.add_argument(
        "--acl",
        type=Path,
        help="write the vehicle router's Zenoh access control (JSON) here: each service's "
        "certificate (CN <vehicle>-<service>) may use exactly its wiring's keys",
    )
    parser.add_argument(
        "--router-config",
        type=Path,
        help="write the vehicle router's Zenoh config (TLS, mTLS, the ACL) for a secure compose "
        "deployment here (certificates expected in ./certs, see scripts/make-certs)",
    )
    parser.add_argument("--vehicle", default="apad1", help="vehicle id for --acl / --router-config")
    parser.add_argument("--namespace", default="swarmdock", help="namespace for --acl")
    parser.add_argument(
        "--operator",
        action="append",
        default=[],
        help="shore identity allowed to watch and command (repeatable; default: operator)",
    )
    parser.add_argument(
        "--member",
        action="append",
        default=[],
        metavar="VEHICLE",
        help="another member of the swarm (an aPad or shore), whose router (certificate "
        "<vehicle>-router) may bring the swarm protocol into this one and nothing else "
        "(repeatable; --acl / --router-config)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="a member's router this router dials over the WiFi, e.g. tls/apad2.local:7447 "
        "(repeatable; --router-config)",
    )
    args = parser.parse_args(argv)
    members = [f"{v.removesuffix('-router')}-router" for v in args.member]
    path = args.file or (REAL_WIRING if args.real else SIM_WIRING)
    try:
        wiring = load(path)
    except WiringError as exc:
        print(f"swarmdock wiring: {exc}", file=sys.stderr)
        return 2
    problems = catalogue_drift(wiring)
    for p in problems:
        print(f"swarmdock wiring: {p}", file=sys.stderr)
    if args.acl is not None:
        doc = access_control(
            wiring,
            namespace=args.namespace,
            vehicle_id=args.vehicle,
            operators=args.operator or ["operator"],
            members=members,
        )
        args.acl.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.acl}")
    if args.router_config is not None:
        doc = router_config(
            wiring,
            namespace=args.namespace,
            vehicle_id=args.vehicle,
            operators=args.operator or ["operator"],
            certs=CERTS_IN_CONTAINER,
            members=members,
            connect=args.connect,
        )
        args.router_config.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.router_config}")
    if args.compose is not None:
        name = args.compose.name
        target = "" if name == "docker-compose.yml" else name
        try:
            text = compose(wiring, source=path.name, target=target, config=args.config)
        except WiringError as exc:
            print(f"swarmdock wiring: {exc}", file=sys.stderr)
            return 2
        args.compose.write_text(text)
        print(f"wrote {args.compose}")
    else:
        print(f"{wiring.name} ({path}): {wiring.description}")
        for name, svc in wiring.services.items():
            drivers = " ".join(f"{k}={v}" for k, v in svc.settings.items())
            print(f"  {name:<8} {drivers}")
    return 1 if problems else 0
