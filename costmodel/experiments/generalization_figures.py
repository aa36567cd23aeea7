"""Figures of the generalization protocol: predicted against measured cost on held-out terrain,
the calibration of σ, and predictions along held-out runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from costmodel import render


def _entries(found: dict) -> list[tuple[str, str, dict]]:
    return [(name, cost, entry) for name, costs in found.items() for cost, entry in costs.items()]


def scatter(path: Path, found: dict) -> Path:
    """Per data set and cost: measured against predicted (model, linear baseline) on held-out
    terrain, as log-density hexbins with the diagonal."""
    import matplotlib.pyplot as plt

    entries = _entries(found)
    fig, axes = plt.subplots(len(entries), 2, figsize=(9, 3.6 * len(entries)), squeeze=False)
    for row, (name, cost, entry) in enumerate(entries):
        poses, scores = entry["poses"], entry["scores"]
        hi = float(np.percentile(poses.measured, 99.5)) * 1.05
        lo = float(min(poses.measured.min(), 1.0))
        for ax, key, label in ((axes[row, 0], "model", "model"), (axes[row, 1], "linear", "linear geometric")):
            predicted = getattr(poses, key)
            ax.hexbin(predicted, poses.measured, gridsize=40, bins="log", extent=(lo, hi, lo, hi), cmap="viridis",
                      mincnt=1)
            ax.plot([lo, hi], [lo, hi], color="tab:red", linewidth=0.8)
            ax.axhline(float(poses.constant.mean()), color="white", linewidth=0.6, linestyle="--")
            s = scores["model" if key == "model" else "linear_geometric"]
            ax.set_title(f"{name} {cost}, {label}: RMSE {s['rmse']:.2f} ({s['ratio_to_constant']:.2f} × const.)",
                         fontsize=9)
            ax.set_xlabel("predicted cost")
            ax.set_ylabel("measured cost")
    return render.save(fig, path)


def calibration(path: Path, found: dict) -> Path:
    """Share of held-out poses within ±kσ of the model's mean, against k, per data set and
    cost; the 90–98 % band at k = 2 is the target."""
    import matplotlib.pyplot as plt

    fig, (ax, hist) = plt.subplots(1, 2, figsize=(11, 4.2))
    ks = np.linspace(0, 4, 81)
    for name, cost, entry in _entries(found):
        poses = entry["poses"]
        if not np.isfinite(poses.sigma).all():
            continue
        z = np.abs(poses.measured - poses.model) / poses.sigma
        ax.plot(ks, [(z <= k).mean() for k in ks], label=f"{name} {cost} ({(z <= 2).mean():.1%} at 2σ)")
        hist.hist(np.clip((poses.measured - poses.model) / poses.sigma, -6, 6), bins=60, histtype="step",
                  density=True, label=f"{name} {cost}")
    ax.axvline(2.0, color="black", linewidth=0.6)
    ax.axhspan(0.90, 0.98, color="tab:green", alpha=0.15, label="target at 2σ: 90–98 %")
    ax.plot(ks, [math.erf(k / math.sqrt(2)) for k in ks], color="grey", linestyle=":", label="Gaussian")
    ax.set(xlabel="k", ylabel="share of held-out poses within ±kσ", title="calibration of σ on held-out terrain")
    ax.legend(fontsize=7)
    hist.set(xlabel="(measured − mean) / σ", ylabel="density", title="standardised errors (clipped at ±6)")
    hist.legend(fontsize=7)
    return render.save(fig, path)


def along_runs(path: Path, found: dict) -> Path:
    """For each data set, the held-out run of its first cost with the most poses: measured
    cost, the model's mean ± 2σ, the linear baseline and the constant, against time."""
    import matplotlib.pyplot as plt

    shown = [(name, *next(iter(costs.items()))) for name, costs in found.items()]
    fig, axes = plt.subplots(len(shown), 1, figsize=(10, 3.2 * len(shown)), squeeze=False)
    for ax, (name, cost, entry) in zip(axes[:, 0], shown):
        poses = entry["poses"]
        names, counts = np.unique(poses.run, return_counts=True)
        at = poses.run == names[int(np.argmax(counts))]
        t = poses.t[at]
        ax.plot(t, poses.measured[at], color="black", linewidth=1.0, label="measured")
        ax.plot(t, poses.model[at], color="tab:blue", label="model (mean)")
        if np.isfinite(poses.sigma[at]).all():
            ax.fill_between(t, poses.model[at] - 2 * poses.sigma[at], poses.model[at] + 2 * poses.sigma[at],
                            color="tab:blue", alpha=0.15, label="±2σ")
        ax.plot(t, poses.linear[at], color="tab:orange", label="linear geometric")
        ax.plot(t, poses.constant[at], color="grey", linestyle="--", label="constant")
        ax.set(title=f"{name} {cost}: held-out run {names[int(np.argmax(counts))]}", xlabel="t [s]", ylabel="cost")
        ax.legend(fontsize=7, ncol=5)
    return render.save(fig, path)


def held_out_costmaps(path: Path, found: dict, runs: dict, cache: Path) -> Path:
    """For each data set (its first cost, outer fold 0): the held-out terrain's map with the
    runs driven on it, the fold's ensemble costmap (a robot-frame or heading-aware model: the
    least cost over its heading bins) and its σ — what a user of a model that never saw the terrain gets."""
    import matplotlib.pyplot as plt

    from costmodel.model.members import combine
    from costmodel.experiments.tasks import model_dir
    from costmodel.model.loading import load_model

    shown = [(name, *next(iter(costs.items()))) for name, costs in found.items()]
    fig, axes = plt.subplots(len(shown), 3, figsize=(15, 4.6 * len(shown)), squeeze=False)
    for row, (name, cost, entry) in zip(axes, shown):
        fold = entry["folds"][0]
        # either architecture, one per fold (combine refuses a mix, so the list's type is left open)
        members: list = [load_model(model_dir(cache, key)) for key in fold.members]
        model = combine(members, seeds=list(range(len(members)))) if len(members) > 1 else members[0]
        held = [runs[cache / rel] for rel in fold.test_runs]
        terrain = held[0].map
        layers = model.costmap_layers(terrain)
        render.draw_grid(row[0], terrain.layer("elevation"), terrain, f"{name}: held-out {held[0].area}"[:60],
                         "terrain", "elevation [m]")
        for run in held:
            if run.map is terrain or run.map.shape == terrain.shape and np.array_equal(
                    run.map.layer("elevation"), terrain.layer("elevation"), equal_nan=True):
                row[0].plot(run.trajectory.x, run.trajectory.y, color="white", linewidth=0.7)
        frame = "least over headings" if model.headings > 1 else "map frame"
        render.draw_grid(row[1], layers["mean"], terrain, f"{cost} cost, fold {fold.index} model ({frame})", "magma",
                         "cost")
        if layers.get("sigma") is not None:
            render.draw_grid(row[2], layers["sigma"], terrain, f"σ (ensemble of {model.members})", "viridis", "σ")
        else:
            row[2].axis("off")
    return render.save(fig, path)
