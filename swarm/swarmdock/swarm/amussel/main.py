"""``swarmdock amussel``: the aMussels' own software for simulated aMussels (one process, many
identities). Each one runs :class:`SimAMussel` on the swarm clock: battery and predicted
consumption, a docking request (a ``zenoh.ext`` advanced publisher with history, so a broker that
joins later still gets it) when its battery is low, its status, charging while the swarm says it
is docked, and the upload of its logged data to the aPad it is docked to (chunked, CRC-checked,
resent until acknowledged; the aPad's store takes each chunk once).
"""

from __future__ import annotations

import hashlib
import random
from typing import Any

from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.swarm import datalog
from swarmdock.swarm.amussel.config import AMusselSettings
from swarmdock.swarm.amussel_model import AMusselParams, SimAMussel

NS = 1_000_000_000


def log_bytes(amussel_id: str, n: int, seed: int) -> bytes:
    """Deterministic stand-in for an aMussel's logged records (CSV-like lines)."""
    rng = random.Random(f"{amussel_id}:{seed}")
    out = bytearray()
    i = 0
    while len(out) < n:
        out += f"{i},{amussel_id},{rng.uniform(10, 25):.3f},{rng.uniform(7, 9):.3f}\n".encode()
        i += 1
    return bytes(out[:n])


def main(settings: AMusselSettings, rt: Runtime) -> None:
    rng = random.Random(settings.seed)
    params = AMusselParams(request_below_soc=settings.request_below_soc)
    mussels: dict[str, SimAMussel] = {}
    for aid in settings.amussels:
        n, e = rng.uniform(0, settings.area_m), rng.uniform(0, settings.area_m)
        mussels[aid] = SimAMussel(
            aid,
            n,
            e,
            rng.uniform(settings.soc_min, settings.soc_max),
            params,
            home_north_m=n,
            home_east_m=e,
        )
    bus, keys = rt.bus, rt.keys
    from_sim = settings.source == "sim"
    if from_sim:
        mussels.clear()  # created from the simulator's first report of each
    sim_status = (
        bus.subscribe(m.AMusselStatus, keys.amussel_status_all(), latest_only=False)
        if from_sim
        else None
    )
    events = bus.subscribe(m.RequestEvent, keys.request_event_all(), latest_only=False)
    acks = bus.subscribe(m.DataLogAck, f"{keys.namespace}/amussel/*/datalog/ack", latest_only=False)
    req_pubs: dict[str, Any] = {}
    uploads: dict[str, tuple[datalog.Upload, str, str]] = {}  # aMussel -> (upload, aPad, sha)
    last_ns: int | None = None
    for now in rt.ticks(settings.rate_hz):
        dt_s = 0.0 if last_ns is None else (now - last_ns) / NS
        last_ns = now
        if sim_status is not None:
            for got_st in sim_status.take():
                follow_sim(mussels, got_st.message, settings.amussels, params)
        for r in events.take():
            ev = r.message
            mu = mussels.get(ev.amussel_id)
            if mu is None:
                continue
            if from_sim:  # the simulator says where it is docked and whether it charges
                if ev.state in m.TERMINAL_STATES:
                    mu.request_ended(ev.request_id)
            elif ev.state in (m.RequestState.DOCKED, m.RequestState.CHARGING):
                mu.docked_to = ev.apad_id
                mu.charging = ev.state == m.RequestState.CHARGING
            elif ev.state in m.TERMINAL_STATES:
                if mu.docked_to is not None and ev.apad_id is not None:
                    mu.docked_to, mu.charging = None, False
                mu.request_ended(ev.request_id)
        for got in acks.take():
            a = got.message
            entry = uploads.get(a.amussel_id)
            if entry is not None and entry[0].log_id == a.log_id and entry[1] == a.apad_id:
                entry[0].on_ack(a.chunk_index, a.ok)
        for aid, mu in mussels.items():
            if not from_sim:
                mu.advance(dt_s)
            sender = f"{aid}/agent"
            stamp: dict[str, Any] = {"sender_id": sender, "capture_ns": now, "publish_ns": now}
            rid = mu.wants_request(now)
            if rid is not None:
                if aid not in req_pubs:
                    req_pubs[aid] = bus.publisher(
                        keys.docking_request(aid), latest_only=False, history=1
                    )
                req_pubs[aid].put(mu.request_message(rid, stamp))
            if not from_sim and (mu.status_due(now) or mu.docked_to is not None):
                bus.put(keys.amussel_status(aid), mu.status_message(stamp))
            target = settings.upload_to or mu.docked_to
            if target is not None and aid not in uploads:
                size = settings.upload_bytes or int(mu.data_backlog_bytes)
                if size > 0:
                    data = log_bytes(aid, size, settings.seed)
                    log_id = f"{aid}-log{now // NS}"
                    new = datalog.Upload(
                        log_id, datalog.split(data, settings.chunk_bytes), retry_s=settings.retry_s
                    )
                    uploads[aid] = (new, target, hashlib.sha256(data).hexdigest())
                    rt.log.info(
                        "upload started",
                        extra={
                            "fields": {"amussel": aid, "log": log_id, "bytes": size, "to": target}
                        },
                    )
            if aid in uploads:
                upl, to, _sha = uploads[aid]
                for c in upl.due(now):
                    bus.put(
                        keys.datalog_chunk(aid),
                        m.DataLogChunk(
                            **stamp,
                            amussel_id=aid,
                            log_id=upl.log_id,
                            chunk_index=c.index,
                            chunk_count=c.count,
                            to_apad=to,
                            data_b64=c.data_b64,
                            crc32=c.crc32,
                        ),
                    )
                if upl.done and mu.data_backlog_bytes:
                    mu.data_backlog_bytes = 0.0
        rt.detail.update(
            amussels={
                a: {"soc": round(mu.soc, 4), "docked_to": mu.docked_to, "request": mu.open_request}
                for a, mu in mussels.items()
            },
            uploads={
                a: {
                    "log_id": u.log_id,
                    "to": to,
                    "sha256": sha,
                    "chunks": len(u.chunks),
                    "acked": len(u.acked),
                    "resends": u.resends,
                    "done": u.done,
                }
                for a, (u, to, sha) in uploads.items()
            },
        )


def follow_sim(
    mussels: dict[str, SimAMussel],
    st: m.AMusselStatus,
    hosted: list[str],
    params: AMusselParams,
) -> None:
    """Take the simulator's reading of a hosted aMussel's body (battery, position, dock); its
    first reading places it and sets its station (home)."""
    if st.amussel_id not in hosted or st.north_m is None or st.east_m is None:
        return
    mu = mussels.get(st.amussel_id)
    if mu is None:
        mu = mussels[st.amussel_id] = SimAMussel(
            st.amussel_id,
            st.north_m,
            st.east_m,
            st.battery_soc,
            params,
            home_north_m=st.north_m,
            home_east_m=st.east_m,
        )
    mu.soc, mu.north_m, mu.east_m = st.battery_soc, st.north_m, st.east_m
    mu.mode, mu.docked_to, mu.charging = st.mode, st.docked_to, st.charging


SPEC = ServiceSpec(
    "amussel",
    AMusselSettings,
    main,
    description="Simulated aMussels' agents: battery, docking requests, status and data upload.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
