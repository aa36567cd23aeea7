"""The models bench/paths.py plans with: its settings, the training runs (simulated terrain no
test terrain of the bench uses) and the learned models trained on them — each case's
``costmodel.train`` model (the robot's default architecture, or ``train_options``'), or an
ensemble of them — cached under a digest of the training code, its defaults and the runs."""

from __future__ import annotations

import hashlib
import inspect
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

DEFAULT_SEEDS = (1401, 1402, 1403, 1404, 1405, 1406)   # no other code or test uses these seeds
TRAIN_SEED = 1400
TRAIN_RUNS = 20
HELD_OUT_TERRAINS = 20  # further terrains of the training family the p_max and λ choices score (bench/held_out_choice.py)
MEMBERS = 3            # the learned model's ensemble size: σ for learned_k1
CASES = (("scarab2", "velocity"), ("scarab2", "slope"), ("scarab2", "difference"), ("spot", "angle"))

@dataclass(frozen=True)
class Settings:
    """What the bench measures on; :func:`main`'s defaults, smaller ones for tests."""

    seeds: tuple[int, ...] = DEFAULT_SEEDS
    pairs: int = 10
    size_m: float = 12.0
    min_pair_m: float = 5.0
    edge_m: float = 1.0
    truth_headings: int = 8
    truth_draws: int = 8
    train_runs: int = TRAIN_RUNS
    train_duration_s: float = 90.0                      # the simulator's default run
    held_out_terrains: int = HELD_OUT_TERRAINS          # i = train_runs … + this − 1: no training run's terrain
    train_options: dict = field(default_factory=dict)   # {} = the default recipe
    members: int = MEMBERS                              # 1: a single model (no σ, no learned_k1)
    cases: tuple[tuple[str, str], ...] = CASES


def training_runs(robot: str, settings: Settings) -> list:
    """The training runs: ``simulate_runs(robot, train_runs, TRAIN_SEED)`` (run i on the 20 m
    terrain of seed ``derived_seed(TRAIN_SEED, "runs", i)``), of ``train_duration_s``."""
    from costmodel.sim import generate_terrain, simulate_run

    return [simulate_run(generate_terrain(seed, size_m=20.0), robot, seed, duration_s=settings.train_duration_s)
            for seed in train_terrain_seeds(settings)]


def train_terrain_seeds(settings: Settings) -> list[int]:
    """The training runs' terrain seeds, ``derived_seed(TRAIN_SEED, "runs", i)`` for i < ``train_runs``."""
    from costmodel.sim.seeds import derived_seed

    return [derived_seed(TRAIN_SEED, "runs", i) for i in range(settings.train_runs)]


def held_out_seeds(settings: Settings) -> list[int]:
    """Terrains of the training family no training run is on: ``derived_seed(TRAIN_SEED, "runs",
    i)`` for i = ``train_runs`` … ``train_runs + held_out_terrains`` − 1 (the choices of
    bench/held_out_choice.py; never a test terrain, bench/paths.py checks)."""
    from costmodel.sim.seeds import derived_seed

    return [derived_seed(TRAIN_SEED, "runs", i)
            for i in range(settings.train_runs, settings.train_runs + settings.held_out_terrains)]


def train_models(settings: Settings, cache: Path | None, log) -> dict:
    """``{case: (model, constant, seconds)}``: the learned model of each case (trained, or loaded
    from the cache: seconds None) and the constant predictor (the mean cost of its training
    samples)."""
    import costmodel
    from costmodel.learn.ensembles import train_ensemble
    from costmodel.experiments.pools import source_digest
    from costmodel.experiments.tasks import training_digest
    from costmodel.core.robots import get_robot
    from costmodel.model.samples import extract_samples
    from costmodel.learn.recipe import TRAIN_OPTIONS

    package = ROOT / "costmodel"
    # what a trained model depends on (the experiments' digest), and the costmap scoring the bench uses
    code = training_digest() + source_digest([package / name for name in ("model/dense.py", "model/artifact.py")])
    defaults = {name: p.default for name, p in inspect.signature(costmodel.train).parameters.items()
                if p.default is not inspect.Parameter.empty}
    runs = {robot: training_runs(robot, settings) for robot in sorted({robot for robot, _ in settings.cases})}
    out: dict = {}
    for robot, cost in settings.cases:
        profile = get_robot(robot)
        constant = float(extract_samples(runs[robot], channels=profile.channels, window=profile.window,
                                         cost=cost).costs.mean())
        recipe = json.dumps({"code": code, "defaults": defaults, "options": TRAIN_OPTIONS,
                             "overrides": settings.train_options, "robot": robot, "cost": cost,
                             "runs": [settings.train_runs, TRAIN_SEED, settings.train_duration_s],
                             "members": settings.members},
                            sort_keys=True, default=str)
        folder = None if cache is None else cache / f"{robot}-{cost}-{hashlib.sha256(recipe.encode()).hexdigest()[:12]}"
        if folder is not None and (folder / "card.json").exists():
            out[(robot, cost)] = (costmodel.load_model(folder), constant, None)
            log(f"loaded the {robot} {cost} model from {folder}")
            continue
        began = time.perf_counter()
        if settings.members > 1:
            model = train_ensemble(runs[robot], members=settings.members, workers=min(2, settings.members),
                                   robot=robot, cost=cost, **settings.train_options)
        else:
            model = costmodel.train(runs[robot], robot=robot, cost=cost, **settings.train_options)
        seconds = time.perf_counter() - began
        log(f"trained the {robot} {cost} model in {seconds:.0f} s")
        if folder is not None:
            model.save(folder)
        out[(robot, cost)] = (model, constant, seconds)
    return out
