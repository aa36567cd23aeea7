"""Which network a training builds: ``terrex-cnn-v1`` (the thesis network, map- or robot-frame
windows; ``costmodel.model.network``), ``terrex-fourier-v1`` (heading-aware, every heading
from one pass; ``costmodel.model.fourier``) or ``terrex-residual-v1`` (a map-frame
``terrex-cnn-v1`` network over a heading-aware linear fit; ``costmodel.learn.residual``), with
its widths and its window.

The recipe's ``architecture_id`` names it; None is the robot's default,
``costmodel.learn.recipe.DEFAULT_ARCHITECTURES`` (docs/model.md, "The heading-aware regressor", says which
cross-validation chose each). The thesis protocols pass no ``architecture_id`` through their
recipe (``costmodel.experiments.protocols.RECIPE`` keeps only the loop's fields) and train
``terrex-cnn-v1`` whatever the default, as do transfers (their students are the teacher's network).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from costmodel.core.errors import TerrexError
from costmodel.core.robots import RobotProfile
from costmodel.learn.fallback import level_bias
from costmodel.learn.recipe import ARCHITECTURE_IDS, DEFAULT_ARCHITECTURES
from costmodel.model.fourier import FOURIER_ID, FourierArchitecture, FourierNet, heading_design
from costmodel.model.linear_head import RESIDUAL_ID
from costmodel.model.network import ARCHITECTURE_ID, Architecture, CostNet, TrunkNet, check_window



def default_architecture(profile: RobotProfile, cost: str) -> str:
    """The architecture id a training of ``profile``'s robot for ``cost`` builds when none is named."""
    return DEFAULT_ARCHITECTURES.get((profile.name, cost), ARCHITECTURE_ID)


@dataclass(frozen=True)
class NetworkPlan:
    """What a training builds: the architecture id, its widths (``c_max`` the runs' own), the
    window in cells and its frame."""

    kind: str
    architecture: Architecture
    window: int
    frame: str
    ahead: int

    def build(self, channels: Sequence[str], level: float, seed: int) -> TrunkNet:
        """The untrained network for feature ``channels``, seeded, predicting ``level`` (the
        training mean) everywhere before its first step."""
        torch.manual_seed(seed)
        network: TrunkNet
        if self.kind == FOURIER_ID:
            network = FourierNet(channels, self.architecture)   # type: ignore[arg-type]  # plan_network made it
        else:
            network = CostNet(channels, self.architecture)
        with torch.no_grad():
            level_bias(network, self.architecture.raw_log_cost(level))
        return network


def plan_network(architecture_id: str | None, widths: dict | None, *, profile: RobotProfile, cost: str,
                 window: int | None, frame: str, ahead: int, c_max: float) -> NetworkPlan:
    """The :class:`NetworkPlan` of a training's options: ``architecture_id`` (None: the robot's
    default for ``cost``), ``widths`` (the recipe's ``architecture``; for ``terrex-fourier-v1`` also
    ``harmonics`` and ``reach``, default the robot's design), ``window`` (None: the robot's; a
    heading-aware window is the footprint widened by the reach on every side, and the robot's
    footprint window itself — what the service and demo seeding pin — means that widened
    window), ``frame`` and ``ahead`` as resolved. A clear error for an unknown id or a frame the
    network cannot take. Robot-frame windows default to ``terrex-cnn-v1``, the network that takes them."""
    kind = architecture_id or (default_architecture(profile, cost) if frame == "map" else ARCHITECTURE_ID)
    if kind not in ARCHITECTURE_IDS:
        raise TerrexError(f"unknown architecture {kind!r} (known: {', '.join(ARCHITECTURE_IDS)})")
    options = {**(widths or {}), "c_max": c_max}
    if kind == ARCHITECTURE_ID:
        return NetworkPlan(kind, Architecture(**options), check_window(window or profile.window), frame, ahead)
    if frame != "map":
        raise TerrexError(f"{kind} cuts its window on the map's grid and takes the heading in its "
                          f"{'linear part' if kind == RESIDUAL_ID else 'head'}: window_frame must be 'map'")
    if kind == RESIDUAL_ID:
        return NetworkPlan(kind, Architecture(**options), check_window(window or profile.window), frame, 0)
    design_window, design = heading_design(profile)
    architecture = FourierArchitecture(**{"harmonics": design.harmonics, "reach": design.reach, **options})
    chosen = check_window(design_window if window in (None, profile.window) else window)
    if chosen < architecture.min_window():
        raise TerrexError(f"{FOURIER_ID} with reach {architecture.reach} needs a window of at least "
                          f"{architecture.min_window()} cells, got {chosen}")
    return NetworkPlan(kind, architecture, chosen, frame, 0)
