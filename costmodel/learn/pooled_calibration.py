"""One calibration for all members of a traversability ensemble, fitted on their pooled
out-of-fold predictions (issue 28).

Each member of an ensemble (``costmodel.learn.ensembles``) holds out its own validation terrains
(``costmodel.learn.splits.validation_split``, drawn with its seed) and is calibrated on them alone
(``costmodel.learn.classify.calibrate``): a two-parameter fit on two or so terrains carries their
rate of getting stuck, so members come out biased in opposite directions and the mean of
calibrated members is not calibrated (docs/results.md "Round 4"). Here every member's
*uncalibrated* scores ``z`` at its own validation poses — terrain that member did not train on,
so out of fold for it — are pooled over the members (their validation terrains together: the
cross-fitting), one map ``z → z / T + b`` is fitted on all of them by the BCE of the poses, and
that one map is folded into every member's last layer (``classify.fold_calibration``: each
member's own map undone and the pooled one applied), so the saved safetensors networks give the
calibrated P as they are; the card's ``training.calibration`` records it (``scope``
"ensemble") beside the member's own fit it replaced.

:func:`cross_validated` says, on training terrain only, whether the pooled map beats each
member's own: leave one validation terrain out, fit both without it, score its poses.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from costmodel.core.resample import runs_at_resolution
from costmodel.core.run import Run
from costmodel.core.traversability import TRAVERSABLE, with_label
from costmodel.learn.classify import calibration_record, fit_calibration, fold_calibration, log_loss, probability, scores_z
from costmodel.learn.metrics import ece
from costmodel.learn.splits import matched_on, split_runs, terrain_of
from costmodel.model.samples import extract_samples

IDENTITY = (1.0, 0.0)   # (T, b) of no calibration


@dataclass(frozen=True)
class OutOfFold:
    """One member's uncalibrated scores ``z`` (its own calibration undone) at the poses of its
    validation runs, their 0/1 labels ``y`` and each pose's terrain (``terrain_of``)."""

    z: np.ndarray
    y: np.ndarray
    terrain: np.ndarray


def out_of_fold(model, val_runs: Sequence[Run]) -> OutOfFold:
    """``model``'s (a traversability classifier, calibrated or not) :class:`OutOfFold` scores
    at every labelled pose of ``val_runs`` its window can score, at each pose's yaw. The
    member's own map is undone from its float32 output: exact for any trained network's
    ``T`` (1–3 in the measured ensembles), lost to rounding only for a near-constant network
    whose fit ran ``T`` away."""
    runs = runs_at_resolution(list(val_runs), model.resolution)
    samples = extract_samples(runs, channels=model.channels, window=model.window, cost=TRAVERSABLE,
                              max_unknown_fraction=model.max_unknown_fraction, scales=model.scales,
                              frame=model.window_frame, ahead=model.window_ahead)
    temperature, shift = own_map(model.card)
    terrains = np.array([terrain_of(run) for run in runs])
    return OutOfFold((scores_z(model.network, samples) - shift) * temperature,
                     samples.costs.astype(np.float64), terrains[samples.runs])


def own_map(card: dict) -> tuple[float, float]:
    """The ``(T, b)`` a member's card says its network was calibrated with (identity: none)."""
    record = card["training"].get("calibration") or {}
    return float(record.get("temperature", 1.0)), float(record.get("shift", 0.0))


def pooled_fit(parts: Sequence[OutOfFold], method: str = "platt") -> tuple[float, float]:
    """``(T, b)`` fitted on the pooled poses of ``parts`` (identity without both classes)."""
    y = np.concatenate([part.y for part in parts])
    if y.size == 0 or np.unique(y).size < 2:
        return IDENTITY
    return fit_calibration(np.concatenate([part.z for part in parts]), y, method)


def calibrate_pooled(models: Sequence, parts: Sequence[OutOfFold], method: str = "platt") -> list:
    """Copies of the ``models`` (an ensemble's members; ``parts[k]``: member ``k``'s
    :func:`out_of_fold` scores) with one map fitted on their pooled poses folded into each
    network; each card's ``training.calibration`` the pooled record, the member's own kept in
    it as ``member``."""
    temperature, shift = pooled_fit(parts, method)
    z, y = np.concatenate([part.z for part in parts]), np.concatenate([part.y for part in parts])
    record = {"method": method, "samples": "poses", "scope": "ensemble", **calibration_record(z, y, temperature, shift),
              "val_terrains": len({t for part in parts for t in part.terrain.tolist()})}
    calibrated = []
    for model in models:
        card, network = model.card, copy.deepcopy(model.network)
        member_t, member_b = own_map(card)
        # undo the member's own z → z / T_k + b_k and apply the pooled one to the raw z
        fold_calibration(network, temperature / member_t, shift - member_b * member_t / temperature)
        card["training"]["calibration"] = {**record, "member": card["training"].get("calibration")}
        calibrated.append(type(model)(network, card))
    return calibrated


def pool_members(models: Sequence, runs: Sequence[Run], seeds: Sequence[int], val_fraction: float,
                 method: str = "platt", val_split: str = "random") -> list:
    """:func:`calibrate_pooled` of an ensemble's ``models`` trained on ``runs``, member ``k``
    with seed ``seeds[k]``: its validation runs the ones its training drew
    (``split_runs(runs, val_fraction, seed, …)`` with the recipe's ``val_split``, as
    ``costmodel.train`` draws them)."""
    labelled = [with_label(run) for run in runs]
    matched = matched_on(val_split, TRAVERSABLE)
    parts = [out_of_fold(model, split_runs(labelled, val_fraction, seed, matched)[1])
             for model, seed in zip(models, seeds)]
    return calibrate_pooled(models, parts, method)


def cross_validated(parts: Sequence[OutOfFold], method: str = "platt") -> dict:
    """Each member's own map against the pooled one, on training terrain only: every terrain of
    the members' validation poses left out in turn, both maps fitted without it (the member's on
    its other validation terrains, identity where none is left; the pooled on every member's
    other poses) and scored on its poses; the Brier score, BCE and ECE (10 bins) of each over all
    left-out poses, and ``better``: the one of lower Brier score (ties: the member's own)."""
    p: dict[str, list[np.ndarray]] = {"member": [], "pooled": []}
    ys: list[np.ndarray] = []
    for held in sorted({t for part in parts for t in part.terrain.tolist()}):
        others = [OutOfFold(part.z[part.terrain != held], part.y[part.terrain != held],
                            part.terrain[part.terrain != held]) for part in parts]
        pooled = pooled_fit(others, method)
        for part, rest in zip(parts, others):
            at = part.terrain == held
            if not at.any():
                continue
            own = pooled_fit([rest], method)
            p["member"].append(probability(part.z[at] / own[0] + own[1]))
            p["pooled"].append(probability(part.z[at] / pooled[0] + pooled[1]))
            ys.append(part.y[at])
    y = np.concatenate(ys) if ys else np.zeros(0)
    out: dict = {"poses": int(y.size)}
    for name, parts_p in p.items():
        q = np.concatenate(parts_p) if parts_p else np.zeros(0)
        out[name] = ({"brier": float(np.mean((q - y) ** 2)), "bce": log_loss(q, y), "ece": ece(q, y)} if y.size
                     else {"brier": None, "bce": None, "ece": None})
    out["better"] = ("pooled" if y.size and out["pooled"]["brier"] < out["member"]["brier"] else "member")
    return out
