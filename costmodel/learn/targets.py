"""The targets a fit is trained on: the measured costs, or with the recipe's ``target_clip`` q
those above their q-quantile set to it — scarab2 velocity's noise is heavy-tailed (its stalls,
docs/model.md "The floor"), and a few poses' squared errors move a batch's gradient far. Only the
fit's targets are clipped: the validation costs, the fall-back's level and the card's metrics
stay the measured ones."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.model.samples import SampleSet


def check_target_clip(quantile: float | None) -> float | None:
    """``quantile`` if it is None or a number strictly between 0 and 1; a clear error otherwise."""
    if quantile is None:
        return None
    if isinstance(quantile, bool) or not isinstance(quantile, (int, float)) or not (
            math.isfinite(quantile) and 0 < quantile < 1):
        raise TerrexError(f"target clip must be a quantile strictly between 0 and 1 or None, got {quantile!r}")
    return float(quantile)


def clip_targets(samples: SampleSet, quantile: float | None) -> tuple[SampleSet, float | None]:
    """``(samples whose costs above their quantile are that quantile, the quantile's cost)``;
    ``(samples, None)`` as they are for ``quantile`` None."""
    checked = check_target_clip(quantile)
    if checked is None:
        return samples, None
    ceiling = float(np.quantile(samples.costs, checked))
    return replace(samples, costs=np.minimum(samples.costs, ceiling).astype(samples.costs.dtype)), ceiling
