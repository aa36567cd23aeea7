"""A job's spec: what a train, transfer or demo-seed job runs, in one typed place.

The service checks a request and writes the spec (``app.service.routes.jobs``), demo seeding
writes its own (``app.seed``), and the worker (``app.worker``, or a Ray task) reads it back;
the store keeps it as the JSON of :meth:`JobSpec.to_dict`. Everything the training reads is
pinned at submission — the robot's profile, channels and window — so that a later change of
the robot's profile does not change a queued job.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any


@dataclass(frozen=True)
class Simulate:
    """A seed job's simulated runs (``costmodel.sim.simulate_runs``)."""

    runs: int
    size_m: float
    seed: int


@dataclass(frozen=True)
class JobSpec:
    """One job's inputs. ``datasets``: run files (sha256 ids in the store); ``name``: the model
    name the result is registered under (``alias`` then points at it); ``teacher``
    (transfer): a pinned ``name@version``; ``frozen``: the transfer variant; ``ensemble``:
    members (1: one network); ``recipe``: ``costmodel.train`` / ``costmodel.transfer`` options
    overriding ``costmodel.learn.training.DEFAULT_RECIPE``; ``profile``: the robot's profile
    (``RobotProfile.to_dict``) for a custom robot; ``simulate``: a seed job's runs."""

    robot: str
    cost: str
    name: str
    epochs: int
    channels: list[str] | None = None     # None: the robot's
    window: int | None = None             # cells; None: the robot's
    datasets: list[str] = field(default_factory=list)
    val_datasets: list[str] = field(default_factory=list)
    seed: int = 0
    teacher: str | None = None
    frozen: int | str = "auto"
    alias: str | None = None
    ensemble: int = 1
    recipe: dict[str, Any] = field(default_factory=dict)
    profile: dict[str, Any] | None = None
    simulate: Simulate | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON the store keeps (and ``GET /v1/jobs/{id}`` shows as ``spec``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> JobSpec:
        """A stored spec (older specs lack the newer fields: their defaults apply)."""
        known = {f.name for f in fields(cls)}
        values = {key: value for key, value in data.items() if key in known}
        if values.get("simulate") is not None:
            values["simulate"] = Simulate(**values["simulate"])
        return cls(**values)

    def with_datasets(self, datasets: list[str]) -> JobSpec:
        """This spec reading ``datasets`` (a seed job, once its runs are stored)."""
        return replace(self, datasets=list(datasets))
