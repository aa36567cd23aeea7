"""The automatic choice between direct training and the transfers (``frozen="auto"``).

The rule (docs/transfer.md, "The automatic choice"), in two steps over the cross-fitting folds
(:mod:`costmodel.learn.transfer.folds`), every candidate trained with the same recipe on a
fold's fit runs and validated on its held-out runs:

1. **Screen on fold 0** (the split the returned model is trained on): direct, T0, T4 and T8;
   the best transfer is the one with the lowest RMSE on fold 0's held-out runs. Unless it is at
   least :data:`MARGIN` (10 %) below direct's there, direct is returned ("negative transfer")
   and no further fold is trained.
2. **Confirm on every fold**: direct and that transfer are trained on folds 1, 2, …; the
   transfer is kept only when its RMSE over the pooled held-out poses of all folds is again at
   least :data:`MARGIN` below direct's, a two-level (validation run, block) bootstrap of those
   poses puts it below direct's with probability ≥ ``confidence``, and the validation has at
   least ``min_blocks`` blocks; otherwise direct.

The model returned is fold 0's candidate of that name: every fold trains on as much data as it,
so the comparison has no data-size gap — the gap between fold models and a final model
retrained on more data made an earlier cross-validated rule lose up to 105 % to direct — and
the evidence spans as many held-out terrains as folds. Screening first trains 4 models where
the transfer is hopeless and 4 + 2 per further fold otherwise, instead of 4 per fold.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from costmodel.core.errors import TerrexError
from costmodel.learn.training import TrainedModel
from costmodel.model.heading_model import HeadingModel
from costmodel.model.residual import ResidualModel
from costmodel.core.run import POSE_RATE_HZ, Run
from costmodel.model.samples import extract_samples
from costmodel.learn.evaluation import pose_scores
from costmodel.learn.metrics import mape, rmse
from costmodel.learn.transfer.student_network import teacher_reference
from costmodel.learn.transfer.variants import DIRECT, Student

# The relative validation gain a transfer needs besides the bootstrap (see decide): held-out runs of the
# student's own terrain overstate a small gain (docs/transfer.md, "Why this rule").
MARGIN = 0.10
RULE = (f"fold 0's best transfer (lowest RMSE on its held-out runs) if it is at least {MARGIN * 100:g} % below "
        f"direct's there and, with direct and it trained on the other cross-fitting folds, its RMSE over the "
        f"held-out poses of all folds is at least {MARGIN * 100:g} % below direct's and below it with two-level "
        "(run, block) bootstrap probability >= confidence over at least min_blocks blocks; else direct (negative transfer); every "
        "candidate of a fold trained on its fit runs with the same recipe; the model returned is fold 0's")
# per fold: (predictions by candidate, measured cost, validation run of each pose, block of each pose)
FoldEvidence = tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray]


class NoValidationPoses(TerrexError):
    """Fold 0's held-out runs have no pose the candidates can score: nothing to choose on."""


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

    ``scores``: validation RMSE, MAPE and poses of each candidate scored on every fold used
    (direct and the best transfer over all folds; all four when fold 0's screen stopped);
    ``fold0``: the same for all four on fold 0's held-out runs; ``best_transfer``: fold 0's
    best transfer; ``prob_better``: bootstrap probability (:func:`prob_lower_rmse`) that its
    RMSE is below direct's over the folds used; ``screened_out``: fold 0 showed it less than
    :data:`MARGIN` better, so no further fold was trained; ``choice``: that transfer when the
    rule holds (module docstring), else ``"direct"``; ``folds``: the folds whose held-out runs
    were scored; ``split``: how their validation runs were held out; ``skipped_folds``: the further
    folds left out, by number, and why (``costmodel.learn.transfer.api.usable_folds``)."""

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
    fold0: dict[str, dict] | None = None
    screened_out: bool = False
    skipped_folds: dict[int, str] = field(default_factory=dict)

    @property
    def negative_transfer(self) -> bool:
        return self.choice == DIRECT

    def record(self) -> dict:
        """The card's ``lineage.auto`` entry."""
        return {"choice": self.choice, "negative_transfer": self.negative_transfer,
                "best_transfer": self.best_transfer, "prob_better": round(self.prob_better, 4),
                "confidence": self.confidence, "margin": MARGIN, "min_blocks": self.min_blocks,
                "screened_out": self.screened_out, "validation": self.scores, "fold0": self.fold0 or self.scores,
                "split": self.split, "validation_groups": self.validation_groups,
                "validation_blocks": self.validation_blocks, "rule": RULE,
                "folds": self.folds, "skipped_folds": {str(k): why for k, why in self.skipped_folds.items()},
                "final": "fold 0's candidate as trained (its fit runs; early stopping and fall-back on its held-out runs)"}

    def summary(self) -> str:
        """One line for people: the choice and why."""
        scores = ", ".join(f"{name} {score['rmse']:.3f}" for name, score in self.scores.items())
        if not self.negative_transfer:
            verdict = f"chose {self.choice}"
        elif self.screened_out:
            verdict = (f"negative transfer: returning the direct model ({self.best_transfer} is not {MARGIN:.0%} "
                       f"better on fold 0's held-out runs: no further fold trained)")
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


def validation_predictions(models: Mapping[str, TrainedModel], val_runs: Sequence[Run]) -> tuple[dict[str, np.ndarray],
                                                                                          np.ndarray, np.ndarray]:
    """``(predictions by candidate, measured costs, run index)`` of every validation pose all
    candidates score (one sample per pose; each candidate reads the windows with its own
    feature scales)."""
    predictions, measured, runs_of_pose = {}, None, None
    for name, model in models.items():
        if isinstance(model, ResidualModel):   # its linear part at each pose's cell and yaw
            predicted, costs, runs = pose_scores(model, val_runs)
        else:
            samples = extract_samples(val_runs, channels=model.channels, window=model.window, cost=model.cost_method,
                                      max_unknown_fraction=model.max_unknown_fraction, scales=model.scales)
            costs, runs = samples.costs, samples.runs
            # a heading-aware candidate at each pose's own yaw
            if isinstance(model, HeadingModel):
                if samples.yaw is None:
                    raise TerrexError("a heading-aware candidate needs each validation pose's yaw")
                predicted = model.predict(samples.features, samples.yaw)
            else:
                predicted = model.predict(samples.features)
        if measured is not None and not np.array_equal(costs, measured):
            raise TerrexError("the candidates score different validation poses; they must share window and rules")
        predictions[name], measured, runs_of_pose = predicted, costs, runs
    return predictions, measured, runs_of_pose


def fold_evidence(models: Mapping[str, TrainedModel], val_runs: Sequence[Run], student: Student) -> FoldEvidence:
    """One fold's validation evidence: every candidate's per-pose predictions on ``val_runs``,
    the measured costs, the run and the bootstrap block (``student.opts["block_s"]``) of each pose."""
    predictions, measured, runs_of_pose = validation_predictions(models, val_runs)
    block_poses = max(1, int(round(student.opts["block_s"] * _pose_rate(val_runs))))
    return predictions, measured, runs_of_pose, _blocks(runs_of_pose, block_poses)


def pool(folds: Sequence[FoldEvidence], names: Sequence[str]) -> tuple[dict[str, np.ndarray], np.ndarray,
                                                                       np.ndarray, np.ndarray]:
    """The folds' evidence for candidates ``names`` as one: predictions, measured costs, and
    run and block ids made distinct across folds."""
    groups, blocks, group0, block0 = [], [], 0, 0
    for _, _, runs_of_pose, block in folds:
        groups.append(runs_of_pose + group0)
        blocks.append(block + block0)
        if block.size:     # a fold whose held-out runs have no scorable pose adds nothing
            group0, block0 = int(groups[-1].max()) + 1, int(blocks[-1].max()) + 1
    predictions = {name: np.concatenate([fold[0][name] for fold in folds]) for name in names}
    return predictions, np.concatenate([fold[1] for fold in folds]), np.concatenate(groups), np.concatenate(blocks)


def screen(first: FoldEvidence, margin: float = MARGIN) -> tuple[str, bool]:
    """``(best transfer, passes)`` on fold 0's evidence: the transfer with the lowest RMSE
    there, and whether that RMSE is at least ``margin`` below direct's (step 1 of the rule)."""
    predictions, measured = first[0], first[1]
    errors = {name: rmse(pred, measured) for name, pred in predictions.items()}
    best = min((name for name in predictions if name != DIRECT), key=lambda name: (errors[name], name))
    return best, errors[best] < (1.0 - margin) * errors[DIRECT]


def decide_folds(folds: Sequence[FoldEvidence], *, confidence: float, resamples: int, seed: int,
                 min_blocks: int = 0, margin: float = MARGIN) -> tuple[str, str, float, bool]:
    """``(choice, best transfer, probability, screened out)``: the two-step rule of the module
    docstring on per-fold evidence (fold 0 first; further folds need only direct and fold 0's
    best transfer). Screened out, the probability is fold 0's alone."""
    best, passes = screen(folds[0], margin)
    used = folds if passes else folds[:1]
    choice, _, prob = decide(*pool(used, (DIRECT, best)), confidence=confidence, resamples=resamples, seed=seed,
                             min_blocks=min_blocks, margin=margin)
    return (choice if passes else DIRECT), best, prob, not passes


def _scores(predictions: dict[str, np.ndarray], measured: np.ndarray) -> dict[str, dict]:
    return {name: {"rmse": rmse(pred, measured), "mape": mape(pred, measured), "n": int(measured.size)}
            for name, pred in predictions.items()}


def choose(first: dict[str, TrainedModel], student: Student, folds: Sequence[tuple[list[Run], list[Run], str]],
           further: Callable[[str], list[dict[str, TrainedModel]]]) -> Selection:
    """The choice (rule: the module docstring) from ``first`` — direct and the transfers trained
    on fold 0's fit runs — and, when fold 0's screen passes, ``further(best)``: direct and that
    transfer trained on each further fold's fit runs (``folds[1:]``, in order)."""
    if not folds or not folds[0][1]:
        raise TerrexError("the automatic choice needs validation runs (val_fraction > 0)")
    evidence = [fold_evidence(first, folds[0][1], student)]
    if evidence[0][1].size == 0:
        raise NoValidationPoses("no validation pose of the student's runs can be scored (every window of the "
                                "held-out runs leaves the map or sees too many unknown cells)")
    best, passes = screen(evidence[0])
    if passes and len(folds) > 1:
        for models, (_, val_runs, _) in zip(further(best), folds[1:]):
            evidence.append(fold_evidence({DIRECT: models[DIRECT], best: models[best]}, val_runs, student))
    opts = student.opts
    choice, best, prob, screened_out = decide_folds(evidence, confidence=opts["confidence"],
                                                    resamples=opts["bootstrap"], seed=student.seed,
                                                    min_blocks=opts["min_blocks"])
    predictions, y, group_ids, block_ids = pool(evidence, list(first) if len(evidence) == 1 else (DIRECT, best))
    return Selection(choice=choice, best_transfer=best, prob_better=prob, confidence=opts["confidence"],
                     scores=_scores(predictions, y), fold0=_scores(evidence[0][0], evidence[0][1]),
                     split="; ".join(how for *_, how in folds[:len(evidence)]),
                     validation_groups=int(np.unique(group_ids).size), validation_blocks=int(np.unique(block_ids).size),
                     min_blocks=opts["min_blocks"], folds=len(evidence), screened_out=screened_out)


def with_auto_record(model: TrainedModel, selection: Selection, teacher: TrainedModel) -> TrainedModel:
    """``model`` (the chosen candidate) with the choice in its card: ``lineage.auto`` and a
    top-level ``negative_transfer``. A direct model keeps no teacher in its lineage (it was
    not initialised from one); the rejected teacher is named."""
    card = model.card
    if selection.negative_transfer:
        card["lineage"] = {"teacher": None, "adapter": None, "frozen_layers": 0,
                           "rejected_teacher": teacher_reference(teacher)}
    card["lineage"]["auto"] = selection.record()
    card["negative_transfer"] = selection.negative_transfer
    return type(model)(model.network, card)
