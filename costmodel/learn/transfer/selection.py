"""The automatic choice between direct training and the transfers (``frozen="auto"``).

The rule (docs/transfer.md, "The automatic choice"): the candidates — direct, T0, T4, T8 — are
trained with the same recipe on the fit runs of each cross-fitting fold
(:mod:`costmodel.learn.transfer.folds`) and validated on its held-out runs; the best
transfer (lowest RMSE over the pooled validation poses of all folds) is chosen only when that
RMSE is at least :data:`MARGIN` (10 %) below direct's, a two-level (validation run, block)
bootstrap of those poses says it is below direct's with probability ≥ ``confidence``, and the
validation has at least ``min_blocks`` blocks; otherwise direct ("negative transfer"). The model returned is fold 0's candidate of that name: every
fold trains on as much data as it, so the comparison has no data-size gap — the gap between
fold models and a final model retrained on more data made the earlier cross-validated rule
lose up to 105 % to direct — and the evidence spans as many held-out terrains as folds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.model.cost_model import CostModel
from costmodel.core.run import POSE_RATE_HZ, Run
from costmodel.model.samples import extract_samples
from costmodel.learn.training import mape, rmse
from costmodel.learn.transfer.student_network import teacher_reference
from costmodel.learn.transfer.variants import DIRECT, Student

# The relative validation gain a transfer needs besides the bootstrap (see decide): held-out runs of the
# student's own terrain overstate a small gain (docs/transfer.md, "Why a 10 % margin").
MARGIN = 0.10
RULE = ("the best transfer if its RMSE over the validation poses of all cross-fitting folds is at least 10 % below "
        "direct's and below it with two-level (run, block) bootstrap probability >= confidence over at least "
        "min_blocks blocks; else "
        "direct (negative transfer); every candidate of a fold trained on its fit runs with the same recipe; "
        "the model returned is fold 0's")


def _blocks(runs_of_pose: np.ndarray, block_poses: int) -> np.ndarray:
    """Block index of each pose: consecutive poses of one run, ``block_poses`` long."""
    block = np.zeros(runs_of_pose.size, dtype=np.int64)
    next_id = 0
    for run in np.unique(runs_of_pose):
        where = np.flatnonzero(runs_of_pose == run)
        block[where] = next_id + np.arange(where.size) // block_poses
        next_id = int(block[where].max()) + 1
    return block


def prob_lower_rmse(errors_a: np.ndarray, errors_b: np.ndarray, groups: np.ndarray, blocks: np.ndarray, *,
                    resamples: int, seed: int) -> float:
    """Two-level bootstrap probability that the RMSE of errors ``a`` is below that of errors
    ``b`` (paired per pose). Each resample draws the groups (validation runs) with
    replacement, and within each drawn group its blocks of consecutive poses with
    replacement: terrain differs from run to run, and errors of neighbouring poses are
    correlated, so neither poses nor blocks of one run are independent evidence."""
    ids, inverse = np.unique(blocks, return_inverse=True)
    n_block = np.bincount(inverse).astype(np.float64)
    sse_a = np.bincount(inverse, weights=np.square(errors_a, dtype=np.float64))
    sse_b = np.bincount(inverse, weights=np.square(errors_b, dtype=np.float64))
    block_group = np.zeros(ids.size, dtype=np.int64)
    block_group[inverse] = groups
    members = [np.flatnonzero(block_group == g) for g in np.unique(block_group)]
    rng = np.random.default_rng(seed)
    picked = rng.integers(0, len(members), size=(resamples, len(members)))
    total_a, total_b, total_n = np.zeros(resamples), np.zeros(resamples), np.zeros(resamples)
    for slot in range(len(members)):
        for index, member in enumerate(members):
            chosen = picked[:, slot] == index
            draw = member[rng.integers(0, member.size, size=(int(chosen.sum()), member.size))]
            total_a[chosen] += sse_a[draw].sum(axis=1)
            total_b[chosen] += sse_b[draw].sum(axis=1)
            total_n[chosen] += n_block[draw].sum(axis=1)
    return float(np.mean(total_a / total_n < total_b / total_n))


@dataclass
class Selection:
    """The outcome of the automatic choice (:func:`choose`).

    ``scores``: validation RMSE, MAPE and poses of each candidate; ``best_transfer``: the
    transfer with the lowest validation RMSE; ``prob_better``: bootstrap probability
    (:func:`prob_lower_rmse`) that its RMSE is below direct's; ``choice``: that transfer when
    the rule holds (module docstring), else ``"direct"``; ``negative_transfer``: the choice is
    direct; ``split``: how the validation runs were held out."""

    choice: str
    best_transfer: str
    prob_better: float
    confidence: float
    scores: dict[str, dict]
    split: str
    validation_groups: int
    validation_blocks: int
    min_blocks: int = 0
    folds: int = 1

    @property
    def negative_transfer(self) -> bool:
        return self.choice == DIRECT

    def record(self) -> dict:
        """The card's ``lineage.auto`` entry."""
        return {"choice": self.choice, "negative_transfer": self.negative_transfer,
                "best_transfer": self.best_transfer, "prob_better": round(self.prob_better, 4),
                "confidence": self.confidence, "margin": MARGIN, "min_blocks": self.min_blocks,
                "validation": self.scores,
                "split": self.split, "validation_groups": self.validation_groups,
                "validation_blocks": self.validation_blocks, "rule": RULE,
                "folds": self.folds,
                "final": "fold 0's candidate as trained (its fit runs; early stopping and fall-back on its held-out runs)"}

    def summary(self) -> str:
        """One line for people: the choice and why."""
        scores = ", ".join(f"{name} {score['rmse']:.3f}" for name, score in self.scores.items())
        if not self.negative_transfer:
            verdict = f"chose {self.choice}"
        elif self.validation_blocks < self.min_blocks:
            verdict = (f"negative transfer: returning the direct model (only {self.validation_blocks} validation "
                       f"blocks, fewer than {self.min_blocks}: too little to prefer a transfer)")
        else:
            verdict = (f"negative transfer: returning the direct model ({self.best_transfer} is not "
                       f"{MARGIN:.0%} better with probability >= {self.confidence:g})")
        return (f"{verdict}; validation RMSE {scores}; P({self.best_transfer} < direct) = {self.prob_better:.3f} "
                f"over {self.validation_groups} held-out runs of {self.folds} folds, {self.validation_blocks} blocks "
                f"({self.split})")


def decide(predictions: dict[str, np.ndarray], measured: np.ndarray, groups: np.ndarray, blocks: np.ndarray, *,
           confidence: float, resamples: int, seed: int, min_blocks: int = 0,
           margin: float = 0.0) -> tuple[str, str, float]:
    """``(choice, best transfer, probability)`` from per-pose validation predictions of
    ``"direct"`` and the transfer variants (the rule of the module docstring): the best
    transfer when there are ``min_blocks`` blocks, its RMSE is below ``(1 − margin)`` times
    direct's, and the bootstrap probability that it is below direct's reaches ``confidence``."""
    errors = {name: rmse(pred, measured) for name, pred in predictions.items()}
    transfers = [name for name in predictions if name != DIRECT]
    best = min(transfers, key=lambda name: (errors[name], name))
    prob = prob_lower_rmse(predictions[best] - measured, predictions[DIRECT] - measured, groups, blocks,
                           resamples=resamples, seed=seed)
    enough = np.unique(blocks).size >= min_blocks
    choice = best if enough and errors[best] < (1.0 - margin) * errors[DIRECT] and prob >= confidence else DIRECT
    return choice, best, prob


def _pose_rate(runs: Sequence[Run]) -> float:
    """Poses per second of the first run (Terrex's ``POSE_RATE_HZ`` for a run of one pose)."""
    t = runs[0].trajectory.t
    return float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else POSE_RATE_HZ


def validation_predictions(models: dict[str, CostModel], val_runs: Sequence[Run]) -> tuple[dict[str, np.ndarray],
                                                                                          np.ndarray, np.ndarray]:
    """``(predictions by candidate, measured costs, run index)`` of every validation pose all
    candidates score (one sample per pose; each candidate reads the windows with its own
    feature scales)."""
    predictions, measured, runs_of_pose = {}, None, None
    for name, model in models.items():
        samples = extract_samples(val_runs, channels=model.channels, window=model.window, cost=model.cost_method,
                                  max_unknown_fraction=model.max_unknown_fraction, scales=model.scales)
        if measured is not None and not np.array_equal(samples.costs, measured):
            raise TerrexError("the candidates score different validation poses; they must share window and rules")
        predictions[name], measured, runs_of_pose = model.predict(samples.features), samples.costs, samples.runs
    return predictions, measured, runs_of_pose


def choose(fold_models: list[dict[str, CostModel]], student: Student, folds: Sequence[tuple[list[Run], list[Run], str]]
           ) -> Selection:
    """The choice among the candidates (``fold_models[k]``: ``"direct"`` and transfers trained on
    fold k's fit runs) from their errors on every fold's validation runs (rule: the module
    docstring)."""
    if not folds or not folds[0][1]:
        raise TerrexError("the automatic choice needs validation runs (val_fraction > 0)")
    parts: dict[str, list[np.ndarray]] = {name: [] for name in fold_models[0]}
    measured, groups, blocks = [], [], []
    for (_, val_runs, _), models in zip(folds, fold_models):
        predictions, y, runs_of_pose = validation_predictions(models, val_runs)
        for name, predicted in predictions.items():
            parts[name].append(predicted)
        offset = groups[-1].max() + 1 if groups else 0
        block_poses = max(1, int(round(student.opts["block_s"] * _pose_rate(val_runs))))
        measured.append(y)
        groups.append(runs_of_pose + offset)
        blocks.append(_blocks(runs_of_pose, block_poses) + (blocks[-1].max() + 1 if blocks else 0))
    y = np.concatenate(measured)
    if y.size == 0:
        raise TerrexError("no validation pose of the student's runs can be scored")
    predictions = {name: np.concatenate(values) for name, values in parts.items()}
    group_ids, block_ids = np.concatenate(groups), np.concatenate(blocks)
    opts = student.opts
    choice, best, prob = decide(predictions, y, group_ids, block_ids, confidence=opts["confidence"],
                                resamples=opts["bootstrap"], seed=student.seed, min_blocks=opts["min_blocks"],
                                margin=MARGIN)
    scores = {name: {"rmse": rmse(pred, y), "mape": mape(pred, y), "n": int(y.size)} for name, pred in predictions.items()}
    return Selection(choice=choice, best_transfer=best, prob_better=prob, confidence=opts["confidence"],
                     scores=scores, split="; ".join(how for *_, how in folds),
                     validation_groups=int(np.unique(group_ids).size), validation_blocks=int(np.unique(block_ids).size),
                     min_blocks=opts["min_blocks"], folds=len(folds))


def with_auto_record(model: CostModel, selection: Selection, teacher: CostModel) -> CostModel:
    """``model`` (the chosen candidate) with the choice in its card: ``lineage.auto`` and a
    top-level ``negative_transfer``. A direct model keeps no teacher in its lineage (it was
    not initialised from one); the rejected teacher is named."""
    card = model.card
    if selection.negative_transfer:
        card["lineage"] = {"teacher": None, "adapter": None, "frozen_layers": 0,
                           "rejected_teacher": teacher_reference(teacher)}
    card["lineage"]["auto"] = selection.record()
    card["negative_transfer"] = selection.negative_transfer
    return CostModel(model.network, card)
