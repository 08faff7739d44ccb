"""Typed settings: defaults < config file (TOML/JSON) < environment < command line.

A config file is either one service's settings, or a **vehicle file** read by ``swarmdock up``
and every service alike: shared settings at the top (ids, bus, clock: each service takes those
its model knows) and one section per service under ``[services.<name>]`` (checked strictly, so
a misspelt key is an error naming it)::

    vehicle_id = "apad7"
    [services.camera]
    driver = "video"
    source = "/dev/video0"
    mounting = "ccw90"
    [services.hue.params]
    camera_tilt_rad = 0.21

Environment variables are ``SWARMDOCK_<FIELD>`` (nested with ``__``, e.g.
``SWARMDOCK_ZENOH__MODE=client``); the command line sets any field with ``--set field=value``
(nested with dots) besides the common flags of :func:`add_common_flags`.
"""

from __future__ import annotations

import argparse
import json
import os
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from swarmdock.runtime.errors import SettingsError
from swarmdock.schemas.keys import check_id

ENV_PREFIX = "SWARMDOCK_"


class TlsSettings(BaseModel):
    """Zenoh TLS with mutual authentication: one identity (certificate + key) per program, signed
    by the swarm's certificate authority; the certificate's common name is the identity that the
    routers' access control matches (``scripts/make-certs`` creates a test CA and certificates)."""

    model_config = ConfigDict(extra="forbid")
    root_ca: Path
    certificate: Path
    private_key: Path
    #: ask the other side for its certificate too (mutual authentication)
    mtls: bool = True

    @model_validator(mode="after")
    def _readable(self) -> TlsSettings:
        for name in ("root_ca", "certificate", "private_key"):
            path: Path = getattr(self, name)
            if not path.is_file():
                raise ValueError(f"tls.{name}: no such file {path}")
        return self


class ZenohSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = Field(default_factory=list)
    listen: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    #: TLS identity; use tls/<host>:<port> endpoints with it (None: plain TCP, loopback development)
    tls: TlsSettings | None = None
    #: a Zenoh access-control document (JSON) for a router (`swarmdock wiring --acl` writes one)
    access_control: Path | None = None
    #: extra JSON5 fragments inserted into the Zenoh config: {"path": "json5 value"}
    extra: dict[str, str] = Field(default_factory=dict)


class ServiceSettings(BaseModel):
    """What every service shares; each service's settings model extends it."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
    namespace: str = "swarmdock"
    vehicle_id: str = "apad1"
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    #: "wall": the vehicle's clock; "sim": follow the simulator's clock published on <ns>/clock
    clock: Literal["wall", "sim"] = "wall"
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    log_json: bool = False
    heartbeat_period_s: float = Field(default=1.0, gt=0.0, le=60.0)
    #: the sim clock believes a jump forward this large only once the next tick confirms it
    #: (the swarm-level simulator steps by a minute)
    clock_max_jump_s: float = Field(default=5.0, gt=0.0, le=3600.0)
    #: lockstep simulation (on the sim clock): report to the simulator when this service has
    #: done its work for each step, so a seeded run is reproducible (``bench docking``)
    sim_lockstep: bool = False
    #: the niceness of the service's threads on its host (Linux, -20..19; 0 leaves them as
    #: started; below the current one needs CAP_SYS_NICE): a service off the frame -> command
    #: path (the network detector, the alignment) yields the shared cores to the one on it,
    #: so its work waits, not the hue detection's
    nice: int = Field(default=0, ge=-20, le=19)
    #: the CPUs the service's threads run on (Linux affinity, CPU numbers; empty: any). Set
    #: before its Zenoh session opens, so a session's own threads share it (in a composed
    #: process, those of the service that opened it). On board, the frame -> command path on
    #: one core and the services off it on another keep the network's work off the hue
    #: detection's core; a CPU this host lacks is said and the service runs unpinned
    cpus: list[int] = Field(default_factory=list)

    @field_validator("cpus")
    @classmethod
    def _cpus(cls, value: list[int]) -> list[int]:
        if any(c < 0 for c in value):
            raise ValueError(f"CPU numbers are 0 or more, got {value}")
        return sorted(set(value))

    @field_validator("namespace", "vehicle_id")
    @classmethod
    def _id(cls, value: str) -> str:
        return check_id(value)


S = TypeVar("S", bound=ServiceSettings)


def _deep_merge(base: dict[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _parse_value(text: str) -> Any:
    """A command-line or environment value: JSON when it parses, else the plain string."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def _nest(path: Sequence[str], value: Any) -> dict[str, Any]:
    out: dict[str, Any] = {path[-1]: value}
    for part in reversed(path[:-1]):
        out = {part: out}
    return out


def read_file(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise SettingsError(f"cannot read settings file {path}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as exc:
        raise SettingsError(f"settings file {path} is not valid: {exc}") from None
    if not isinstance(data, dict):
        raise SettingsError(f"settings file {path} must hold a table / object at the top")
    return data


def from_env(environ: Mapping[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, value in environ.items():
        if not name.startswith(ENV_PREFIX) or name == ENV_PREFIX + "CONFIG":
            continue
        path = name[len(ENV_PREFIX) :].lower().split("__")
        out = _deep_merge(out, _nest(path, _parse_value(value)))
    return out


def from_assignments(assignments: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in assignments:
        field, sep, value = item.partition("=")
        if not sep or not field:
            raise SettingsError(f"--set expects field=value, got {item!r}")
        out = _deep_merge(out, _nest(field.split("."), _parse_value(value)))
    return out


def is_vehicle_file(data: Mapping[str, Any]) -> bool:
    return isinstance(data.get("services"), dict)


def vehicle_section(
    data: Mapping[str, Any], model: type[BaseModel], service: str
) -> dict[str, Any]:
    """One service's view of a vehicle file: the shared keys its model knows, then its section."""
    shared = _only_known(model, {k: v for k, v in data.items() if k != "services"})
    section = data["services"].get(service, {})
    if not isinstance(section, dict):
        raise SettingsError(f"[services.{service}] must be a table")
    return _deep_merge(shared, section)


def load(
    model: type[S],
    *,
    file: Path | None = None,
    environ: Mapping[str, str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    service: str | None = None,
) -> S:
    """Build ``model`` from its defaults, a file, the environment and explicit overrides.

    ``service`` names the section of a vehicle file this model reads."""
    environ = os.environ if environ is None else environ
    data: dict[str, Any] = {}
    file = file or (
        Path(environ[ENV_PREFIX + "CONFIG"]) if ENV_PREFIX + "CONFIG" in environ else None
    )
    if file is not None:
        doc = read_file(file)
        if is_vehicle_file(doc):
            if service is None:
                raise SettingsError(f"{file} is a vehicle file: say which service's section")
            doc = vehicle_section(doc, model, service)
        data = _deep_merge(data, doc)
    data = _deep_merge(data, _only_known(model, from_env(environ)))
    data = _deep_merge(data, overrides or {})
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}"
            for e in exc.errors(include_url=False)
        )
        where = f" (from {file})" if file is not None else ""
        raise SettingsError(f"invalid {model.__name__}{where}: {problems}") from None


def _only_known(model: type[BaseModel], data: dict[str, Any]) -> dict[str, Any]:
    """Environment variables are shared by all services: keep those this model knows."""
    return {k: v for k, v in data.items() if k in model.model_fields}


def add_common_flags(parser: argparse.ArgumentParser) -> None:
    """The flags every service program shares (as zenoh-python's examples/common does)."""
    g = parser.add_argument_group("bus and identity")
    g.add_argument("--config", type=Path, help="settings file (TOML or JSON)")
    g.add_argument("--mode", choices=["peer", "client", "router"], help="Zenoh session mode")
    g.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on (repeatable)",
    )
    g.add_argument("--namespace", help="swarm namespace (first key chunk)")
    g.add_argument("--vehicle", dest="vehicle_id", help="vehicle id of this aPad")
    g.add_argument("--clock", choices=["wall", "sim"], help="time source")
    g.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    g.add_argument(
        "--set",
        dest="assignments",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="set any settings field (nested with dots; values parsed as JSON)",
    )


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    zenoh: dict[str, Any] = {}
    for flag in ("mode", "connect", "listen"):
        if getattr(args, flag, None):
            zenoh[flag] = getattr(args, flag)
    if zenoh:
        out["zenoh"] = zenoh
    for flag in ("namespace", "vehicle_id", "clock", "log_level"):
        if getattr(args, flag, None):
            out[flag] = getattr(args, flag)
    return _deep_merge(out, from_assignments(getattr(args, "assignments", []) or []))
