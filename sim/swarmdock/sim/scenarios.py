"""Ready-made worlds: the demo, the paper's two field experiments, and randomised trials."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from swarmdock.sim.errors import SimError
from swarmdock.sim.physics import PRESETS, Environment
from swarmdock.sim.world import AMusselSpec, APadSpec, DistractorSpec, WorldConfig

#: the lake experiment's four start distances (m), from the paper
LAKE_START_DISTANCES_M = (4.18, 5.11, 4.13, 4.16)


def environment(preset: str, **overrides: float) -> Environment:
    if preset not in PRESETS:
        raise SimError(f"unknown environment preset {preset!r}: choose from {sorted(PRESETS)}")
    return replace(PRESETS[preset], **overrides)  # type: ignore[arg-type]


def _distractors(
    rng: np.random.Generator, n_debris: int, n_pads: int, radius_m: float = 8.0
) -> list[DistractorSpec]:
    out = []
    for kind, n in (("debris", n_debris), ("lily_pad", n_pads)):
        for _ in range(n):
            r, b = rng.uniform(1.5, radius_m), rng.uniform(-math.pi, math.pi)
            out.append(
                DistractorSpec(
                    kind,
                    r * math.cos(b),
                    r * math.sin(b),
                    float(
                        rng.uniform(0.015, 0.035) if kind == "debris" else rng.uniform(0.1, 0.25)
                    ),
                    float(
                        rng.choice([0.0, 8.0, 20.0, 350.0])
                        if kind == "debris"
                        else rng.uniform(0, 60)
                    ),
                )
            )
    return out


def demo(seed: int = 0, *, preset: str = "calm", count: int = 4) -> WorldConfig:
    """aMussels scattered 3-5 m around the aPad, none in the camera's view at the start."""
    rng = np.random.default_rng(seed)
    bearings = np.linspace(0, 2 * math.pi, count, endpoint=False) + math.radians(60)
    bearings += rng.uniform(-0.3, 0.3, count)
    amussels = [
        AMusselSpec(
            f"amussel{i + 1}",
            float(r * math.cos(b)),
            float(r * math.sin(b)),
            soc=float(rng.uniform(0.15, 0.5)),
            rope_m=0.4,
        )
        for i, (b, r) in enumerate(zip(bearings, rng.uniform(3.0, 5.0, count), strict=True))
    ]
    return WorldConfig(
        env=environment(preset), amussels=amussels, seed=seed, distractors=_distractors(rng, 1, 2)
    )


def lake(start_index: int = 0, seed: int = 0) -> WorldConfig:
    """The structured lake experiment: an anchored aMussel at the origin; the aPad on a 4-5 m
    circle (start points from the northernmost, clockwise: 4.18, 5.11, 4.13, 4.16 m), turned
    so the aMussel is out of view (the camera looks outward, away from it)."""
    rng = np.random.default_rng(seed)
    d = LAKE_START_DISTANCES_M[start_index % 4]
    bearing = start_index * math.pi / 2  # 0: north of the aMussel, then clockwise
    north, east = d * math.cos(bearing), d * math.sin(bearing)
    yaw_away = bearing + float(rng.uniform(-0.6, 0.6))  # bow (camera) pointing away
    return WorldConfig(
        env=environment("calm", sun_elevation_rad=float(rng.uniform(0.4, 1.2))),
        apad_north_m=north,
        apad_east_m=east,
        apad_yaw_rad=yaw_away,
        seed=seed,
        amussels=[AMusselSpec("amussel1", 0.0, 0.0, soc=0.3, rope_m=0.3)],
        distractors=_distractors(rng, 0, 2),
    )


def lagoon(seed: int = 0) -> WorldConfig:
    """The lagoon stress test: wind and chop, a free-drifting aMussel."""
    rng = np.random.default_rng(seed)
    b = float(rng.uniform(-math.pi, math.pi))
    return WorldConfig(
        env=environment("turbulent"),
        seed=seed,
        apad_yaw_rad=b + math.pi,
        amussels=[AMusselSpec("amussel1", 3.5 * math.cos(b), 3.5 * math.sin(b), soc=0.3)],
        distractors=_distractors(rng, 1, 1),
    )


def trial(seed: int, *, distance_m: float, condition: str, decoy: bool = False) -> WorldConfig:
    """One Monte Carlo attempt: one aMussel at ``distance_m`` on a random bearing, a random
    heading, drift and lighting; anchored in calm water, drifting in turbulent water.
    ``decoy``: a second aMussel (``amussel2``, not asked for) 1.5-5 m away on a bearing at least
    60 deg from the first, drawn from its own stream (the rest of the trial is unchanged)."""
    rng = np.random.default_rng(seed)
    b = float(rng.uniform(-math.pi, math.pi))
    env = environment(
        condition,
        sun_elevation_rad=float(rng.uniform(0.15, 1.3)),
        current_dir_rad=float(rng.uniform(-math.pi, math.pi)),
    )
    rope_m = 0.3 if condition == "calm" else None
    amussels = [
        AMusselSpec(
            "amussel1", distance_m * math.cos(b), distance_m * math.sin(b), soc=0.3, rope_m=rope_m
        )
    ]
    if decoy:
        other = np.random.default_rng([seed, 1])
        bd = b + float(other.choice([-1.0, 1.0]) * other.uniform(math.pi / 3, math.pi))
        rd = float(other.uniform(1.5, 5.0))
        amussels.append(
            AMusselSpec("amussel2", rd * math.cos(bd), rd * math.sin(bd), soc=0.6, rope_m=rope_m)
        )
    return WorldConfig(
        env=env,
        seed=seed,
        apad_yaw_rad=float(rng.uniform(-math.pi, math.pi)),
        amussels=amussels,
        distractors=_distractors(
            rng, int(rng.integers(0, 2)), int(rng.integers(0, 3)), radius_m=max(3.0, distance_m)
        ),
    )


def ahead(seed: int = 0, *, distance_m: float = 8.0, condition: str = "calm") -> WorldConfig:
    """An aMussel straight ahead of dock 0: a long, steady approach (for latency benchmarks)."""
    return WorldConfig(
        env=environment(condition),
        seed=seed,
        amussels=[AMusselSpec("amussel1", distance_m, 0.0, soc=0.3, rope_m=0.3)],
    )


def swarm(
    seed: int = 0,
    *,
    preset: str = "calm",
    apads: int = 2,
    per_apad: int = 2,
    spacing_m: float = 30.0,
) -> WorldConfig:
    """Several aPads on one water, ``spacing_m`` apart on a line east, each with ``per_apad``
    aMussels scattered 3-5 m around it (out of its camera's view) and far beyond the others'
    cameras: the aMussels' requests are one stream every aPad's broker sees and races for."""
    if not 1 <= apads <= 16 or not 1 <= per_apad <= 4:
        raise SimError(f"swarm: apads must be 1..16 and per_apad 1..4 (got {apads}, {per_apad})")
    rng = np.random.default_rng(seed)
    amussels: list[AMusselSpec] = []
    poses: list[APadSpec] = []
    for k in range(apads):
        east0 = k * spacing_m
        poses.append(APadSpec(0.0, east0, float(rng.uniform(-math.pi, math.pi))))
        bearings = np.linspace(0, 2 * math.pi, per_apad, endpoint=False) + math.radians(60)
        bearings += rng.uniform(-0.3, 0.3, per_apad)
        for b, r in zip(bearings, rng.uniform(3.0, 5.0, per_apad), strict=True):
            amussels.append(
                AMusselSpec(
                    f"amussel{len(amussels) + 1}",
                    float(r * math.cos(b)),
                    east0 + float(r * math.sin(b)),
                    soc=float(rng.uniform(0.15, 0.3)),
                    rope_m=0.4,
                )
            )
    first = poses[0]
    return WorldConfig(
        env=environment(preset),
        apad_north_m=first.north_m,
        apad_east_m=first.east_m,
        apad_yaw_rad=first.yaw_rad,
        more_apads=poses[1:],
        amussels=amussels,
        seed=seed,
    )


SCENARIOS = {
    "swarm": swarm,
    "demo": demo,
    "lake": lake,
    "lagoon": lagoon,
    "trial": trial,
    "ahead": ahead,
}


def build(name: str, seed: int, args: dict[str, Any]) -> WorldConfig:
    if name not in SCENARIOS:
        raise SimError(f"unknown scenario {name!r}: choose from {sorted(SCENARIOS)}")
    config: WorldConfig = SCENARIOS[name](seed=seed, **args)  # type: ignore[operator]
    return config
