"""Service settings: data folder, seeding, token, limits, job workers."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from app.seed import SeedConfig

MIB = 1 << 20
# A 4096 x 4096 map of 3 float32 layers, base64-encoded in JSON (4/3 of its bytes), plus
# room for the JSON or HDF5 around it.
MAP_BYTES = 4096 * 4096 * 3 * 4 * 4 // 3 + MIB


@dataclass(frozen=True)
class BodyLimits:
    """Largest request bodies in bytes, per kind of route (enforced while the body streams)."""

    maps: int = MAP_BYTES      # POST /v1/maps, and inline maps in /v1/costmaps and /v1/plans
    models: int = 50 * MIB     # POST /v1/models/{name}/versions
    datasets: int = 500 * MIB  # POST /v1/datasets
    other: int = 1 * MIB       # every other request


@dataclass(frozen=True)
class Settings:
    """Everything the service is configured with. ``api_token`` None: writes need no token."""

    data_dir: Path = Path(".terrex")
    seed: bool = True
    seed_config: SeedConfig = field(default_factory=SeedConfig)
    api_token: str | None = None
    limits: BodyLimits = field(default_factory=BodyLimits)
    job_concurrency: int = 1
    job_max_attempts: int = 3
    jobs: str = "local"        # where train/transfer jobs run: local | ray | ray:ADDRESS (app.ray_jobs)
    model_cache_size: int = 8
    costmap_cache_bytes: int = 512 * MIB

    @classmethod
    def from_env(cls, **overrides) -> "Settings":
        """Settings with ``TERREX_API_TOKEN``, ``TERREX_SEED_RUNS``, ``TERREX_SEED_EPOCHS``,
        ``TERREX_JOB_CONCURRENCY`` and ``TERREX_JOBS`` read from the environment, then ``overrides``."""
        env = os.environ
        seed_config = SeedConfig(
            runs=int(env.get("TERREX_SEED_RUNS", SeedConfig.runs)),
            epochs=int(env.get("TERREX_SEED_EPOCHS", SeedConfig.epochs)))
        values = {"api_token": env.get("TERREX_API_TOKEN") or None, "seed_config": seed_config,
                  "job_concurrency": int(env.get("TERREX_JOB_CONCURRENCY", 1)),
                  "jobs": env.get("TERREX_JOBS") or "local"}
        return cls(**{**values, **overrides})
