"""What scoring needs of the service: its settings, its store and a costmap scorer — the
service's own (:class:`app.service.context.Context` extends it), or a compute worker's
(:mod:`app.service.compute`). A module of its own so that the compute workers and the costmap
workflow need nothing of the service's context."""

from __future__ import annotations

from dataclasses import dataclass

from app.service.scoring import Scorer
from app.service.settings import Settings
from app.store import Store


@dataclass
class Core:
    """The settings, the store and a costmap scorer: the service's, or a compute worker's own."""

    settings: Settings
    store: Store
    scorer: Scorer
