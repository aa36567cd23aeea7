"""The experiments' figures (thesis Figs. 9-14) as PNG, drawn with ``costmodel.render``.

Each shows one case (scenario 0, the protocol's figure row): the direct model against the
transfer variant that ``auto`` ranked best on the student's validation runs (never one chosen
by its test score).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from costmodel import render
from costmodel.experiments.outcomes import Outcome
from costmodel.experiments.tasks import model_dir
from costmodel.io.h5files import read_run
from costmodel.learn.transfer import DIRECT
from costmodel.model.predictions import pose_predictions


def _models(outcome: Outcome, cache: Path) -> tuple:
    from costmodel.model.loading import load_model

    best = outcome.selection.best_transfer
    return (load_model(model_dir(cache, outcome.case.tasks[DIRECT])),
            load_model(model_dir(cache, outcome.case.tasks[best])), best.upper())


def learning_curves(path: Path, outcome: Outcome, cache: Path) -> Path:
    """Training loss and validation RMSE per epoch of direct and transferred training on the
    fit runs of the student's split, validated on its held-out runs (Fig. 9, 13a; the
    curves end where early stopping ended them)."""
    direct, transferred, name = _models(outcome, cache)
    fig, (train_ax, val_ax) = render.panels(2)
    for model, label, colour in ((direct, "direct", "tab:blue"), (transferred, f"transfer {name}", "tab:red")):
        curve = model.card["learning_curve"]
        train_ax.plot(curve["epoch"], curve["loss"], color=colour, label=label)
        if any(value is not None for value in curve["val_loss"]):
            val_ax.plot(curve["epoch"], curve["val_rmse"], color=colour, label=label)
    row = outcome.case.row
    loss = direct.card["training"].get("loss", "mape").upper()
    train_ax.set(title=f"{row.label} {row.group}: training {loss}", xlabel="epoch", ylabel=loss)
    val_ax.set(title="validation RMSE (held-out student data)", xlabel="epoch", ylabel="RMSE [cost]")
    for ax in (train_ax, val_ax):
        ax.set_yscale("log")
        ax.legend()
    return render.save(fig, path)


def predictions_along_run(path: Path, outcome: Outcome, cache: Path) -> Path:
    """Measured cost and both models' predictions along the first test run (Fig. 10, 13b)."""
    direct, transferred, name = _models(outcome, cache)
    run = read_run(outcome.case.test_runs[0])
    measured = run.cost(direct.cost_method)
    fig, (ax,) = render.panels(1, size=5.0)
    fig.set_size_inches(12, 4.5)
    t = run.trajectory.t
    ax.plot(t, measured, color="black", linewidth=1.0, label="measured (ground truth)")
    for model, label, colour in ((direct, "direct", "tab:blue"), (transferred, f"transfer {name}", "tab:red")):
        predicted = pose_predictions(model, run)   # at each pose's yaw for a heading-aware model
        known = np.isfinite(predicted)
        error = float(np.sqrt(np.mean((predicted[known] - measured[known]) ** 2)))
        ax.plot(t, predicted, color=colour, linewidth=1.2, label=f"{label} (RMSE {error:.2f})")
    row = outcome.case.row
    ax.set(title=f"{row.label} {row.group}: cost along test run {Path(outcome.case.test_runs[0]).stem} "
                 f"({run.area})", xlabel="time [s]", ylabel=f"cost ({direct.cost_method})")
    ax.legend()
    return render.save(fig, path)


def costmaps(path: Path, outcome: Outcome, cache: Path) -> Path:
    """Height map and both models' whole-map costmaps of the first test run, with its driven
    path in red (Fig. 11, 14); a heading-aware model's: per cell its least-cost heading."""
    direct, transferred, name = _models(outcome, cache)
    run = read_run(outcome.case.test_runs[0])
    maps = [direct.costmap(run.map), transferred.costmap(run.map)]
    finite = np.concatenate([m[np.isfinite(m)] for m in maps])
    vmin, vmax = (np.percentile(finite, [1, 99]) if finite.size else (None, None))
    fig, axes = render.panels(3)
    render.draw_grid(axes[0], run.map.layer("elevation"), run.map, "height map", "terrain", "elevation [m]")
    for ax, costs, label in zip(axes[1:], maps, ("direct", f"transfer {name}")):
        render.draw_grid(ax, costs, run.map, f"costmap: {label} ({direct.cost_method})", "magma", "cost",
                         vmin=vmin, vmax=vmax)
    for ax in axes:
        render.draw_path(ax, run.trajectory.x, run.trajectory.y, label="driven path")
        ax.legend(loc="upper right")
    return render.save(fig, path)


def efficiency_curve(path: Path, found: list[Outcome]) -> Path:
    """Test RMSE against the number of student runs k: direct, and the transfers (mean ± its
    standard error over the cases), one panel per pair and one over all pairs."""
    labels = list(dict.fromkeys(o.case.row.label for o in found))
    fig, axes = render.panels(len(labels) + 1, size=4.5)
    styles = {"direct": ("tab:blue", "o", "-"), "t0": ("tab:orange", "s", ":"), "t4": ("tab:red", "^", ":"),
              "t8": ("tab:purple", "v", ":"), "auto": ("black", "D", "--")}
    for ax, label in zip(axes, labels + ["all pairs"]):
        chosen = [o for o in found if label == "all pairs" or o.case.row.label == label]
        for name, (colour, marker, line) in styles.items():
            ks = sorted({o.case.row.student_count for o in chosen if name in o.rmse})
            values = [np.array([o.rmse[name] for o in chosen if o.case.row.student_count == k and name in o.rmse])
                      for k in ks]
            if not ks:
                continue
            means = np.array([v.mean() for v in values])
            errors = np.array([v.std() / np.sqrt(v.size) for v in values])
            ax.errorbar(ks, means, yerr=errors, color=colour, marker=marker, linestyle=line, capsize=3, label=name)
        ax.set(title=label, xlabel="student runs k", ylabel="test RMSE (mean ± s.e.)")
        ax.set_xticks(sorted({o.case.row.student_count for o in chosen}))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return render.save(fig, path)
