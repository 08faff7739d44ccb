from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas.keys import check_id


class BrokerSettings(ServiceSettings):
    #: every voter of the swarm (the aPads' vehicle ids, optionally "shore"): a claim needs a
    #: strict majority of them. Empty: this vehicle alone (a one-aPad swarm)
    voters: list[str] = Field(default_factory=list, max_length=64)
    #: vote and keep the request table, but drive no vehicle (the shore's broker)
    voter_only: bool = False
    policy: Literal["energy", "mdvrp", "auction", "none"] = "energy"
    #: a claim's lease; a vanished holder's claim is re-offered at most this long after its
    #: last renewal (renewed every third of it)
    lease_s: float = Field(default=30.0, gt=0.0, le=3600.0)
    vote_timeout_s: float = Field(default=1.0, gt=0.0, le=30.0)
    #: SQLite file for votes, held claims, requests and data logs (None: in memory, forgotten)
    ledger: Path | None = None
    #: a pass at least this often (and on any message, at most 20 a second); this aPad's
    #: status goes to the swarm this often, and at once when its free docks or jobs change
    rate_hz: float = Field(default=2.0, gt=0.0, le=50.0)
    #: the swarm simulator's lockstep: do a pass only when the world asks (StepSync)
    lockstep: bool = False
    #: the aPad's battery (Wh) for sharing and propulsion, and what its solar panels add (W)
    energy_budget_wh: float = Field(default=400.0, ge=0.0, le=1e5)
    energy_recharge_w: float = Field(default=8.0, ge=0.0, le=1e4)
    reserve_wh: float = Field(default=50.0, ge=0.0, le=1e5)
    #: what the thrusters draw from the same battery while the aPad drives to an aMussel
    propulsion_w: float = Field(default=25.0, ge=0.0, le=1e4)
    charge_until_soc: float = Field(default=0.95, gt=0.0, le=1.0)
    max_charge_s: float = Field(default=4 * 3600.0, gt=0.0, le=86400.0)
    #: relocate a charged aMussel to its station when it drifted further than this (None: never)
    relocate_beyond_m: float | None = Field(default=100.0, ge=0.0)
    #: the camera finds an aMussel within about this distance; one farther away is driven to
    #: first (the docking service's goto), then docked
    search_within_m: float = Field(default=8.0, gt=0.0, le=1e4)
    #: after starting, claim nothing until every live broker's aPad was heard from (or this
    #: long): a broker that plans as if alone sends its aPad across the lagoon
    listen_first_s: float = Field(default=10.0, ge=0.0, le=600.0)
    #: an approach (docking manoeuvre, after any drive to the aMussel) not done in this long is
    #: aborted and the request given back (one the broker lost track of cannot hold it forever)
    approach_timeout_s: float = Field(default=900.0, gt=0.0, le=86400.0)
    #: after a failed claim or attempt, leave that request to others this long
    backoff_s: float = Field(default=20.0, ge=0.0, le=3600.0)
    #: store data-log chunks only from aMussels docked here ("docked") or from any ("any")
    datalog_accept: Literal["docked", "any"] = "docked"
    #: forward every complete data log stored here to this broker (the shore's) whenever its
    #: broker is alive (reachable), chunked and acknowledged like the upload; None: keep them
    forward_to: str | None = "shore"
    forward_retry_s: float = Field(default=2.0, gt=0.0, le=600.0)
    #: anti-entropy: merge the other brokers' request tables this often (after a partition
    #: heals, what was published meanwhile arrives this way)
    sync_s: float = Field(default=300.0, gt=0.0, le=86400.0)
    charger_efficiency: float = Field(default=0.75, gt=0.0, le=1.0)

    @field_validator("voters")
    @classmethod
    def _ids(cls, value: list[str]) -> list[str]:
        return [check_id(v, "voter id") for v in value]

    def voter_set(self) -> frozenset[str]:
        return frozenset(self.voters) if self.voters else frozenset({self.vehicle_id})
