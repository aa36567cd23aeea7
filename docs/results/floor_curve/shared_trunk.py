"""Issue 23 round 9 item 2, a prototype (not product code): one ``terrex-fourier-v1`` trunk for
all of scarab2's costs — velocity, slope and difference heads on layers 1-12 shared, trained
jointly — measured by bench/floor_curve.py's inner cross-validation (its training terrain
family only, never bench/paths.py's test seeds 1401-1406).

    python docs/results/floor_curve/shared_trunk.py SIZE VAL_START CACHE [SEEDS] [EPOCHS]

The network is scarab2's heading-aware design (M = 2, reach 3, window 14) whose layer 13 gives
3 × (2M + 1 + G) channels: one block of the centre's coefficients and readout maps per cost. It
is trained as ``costmodel.train`` trains one cost (the recipe's loop: AdamW 1e-3, weight decay
1e-4, batch 256, the dihedral symmetries with the heading, map crops of 32 consecutive poses,
validation on a seeded 20 % of the training terrains, early stopping after 20 epochs without a
lower validation loss, the best epoch's weights kept) on the sum of the three costs' squared
errors, each over its training variance (so each cost weighs as much as its own constant's
error), on the poses where all three costs are measured; after it each head is shrunk toward its
constant on the validation terrains as the recipe's ``shrink`` fall-back. The velocity and slope
heads are scored as bench/floor_curve.py scores a model (the same validation poses, truth and
constant); one JSON line per (cost, seed) with label ``shared-trunk`` and the keys of
bench/floor_curve.py, then one of each cost's mean over the seeds.
"""
import json
import math
import sys
import time
import copy
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))   # the repository root
from bench import floor_curve as fc
from costmodel.core.robots import get_robot
from costmodel.core.run import Run
from costmodel.learn.architectures import plan_network
from costmodel.learn.augment import augment_with_yaw
from costmodel.learn.crops import GROUP_POSES, crop_batch, crop_outputs, epoch_groups, grid_coefficients, group_choice
from costmodel.learn.fallback import SHRINK_STEP
from costmodel.learn.metrics import as_tensor, heading_inputs
from costmodel.learn.splits import common_c_max, validation_split
from costmodel.model.features import compute_features, feature_channels
from costmodel.model.fourier import FourierNet, heading_basis
from costmodel.model.samples import corner_windows, extract_samples

ROBOT, COSTS, SCORED = "scarab2", ("velocity", "slope", "difference"), ("velocity", "slope")
size, val_start, cache = int(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
seeds = [int(s) for s in sys.argv[4].split(",")] if len(sys.argv) > 4 else [0]
epochs = int(sys.argv[5]) if len(sys.argv) > 5 else 100
PATIENCE, LR, WEIGHT_DECAY, BATCH = 20, 1e-3, 1e-4, 256
profile = get_robot(ROBOT)
channels = list(profile.channels)
validation = {cost: [fc.cached_run(ROBOT, val_start + i, cache, truth_of=cost) for i in range(4)] for cost in SCORED}
pool = [fc.cached_run(ROBOT, val_start + 4 + i, cache)[0] for i in range(size)]


def jointly_measured(run: Run) -> Run:
    """``run`` with every cost unmeasured (NaN) at a pose where any of the three is not a positive
    finite number, so that each cost's samples are of the same poses in the same order."""
    good = np.logical_and.reduce([np.isfinite(run.cost(c)) & (run.cost(c) > 0) for c in COSTS])
    return Run(run.robot, run.area, run.source, run.map, run.trajectory,
               {c: np.where(good, run.cost(c), np.nan) for c in COSTS})


class SharedTrunk:
    """The trained network and, per cost, its head's block, level and shrink factor α."""

    def __init__(self, network: FourierNet, levels: dict, alphas: dict, window: int) -> None:
        self.network, self.levels, self.alphas, self.window = network, levels, alphas, window

    def raw(self, x: torch.Tensor, yaw: np.ndarray) -> dict:
        """Unadjusted log-costs per cost of windows ``x`` alone at headings ``yaw``."""
        a = self.network.architecture
        block = a.coefficients + a.reach
        with torch.inference_mode():
            out = self.network.outputs(x)
            basis = torch.from_numpy(heading_basis(yaw, a.harmonics).astype(np.float32))
            return {cost: (grid_coefficients(self.network, out[:, k * block:(k + 1) * block])[:, :, 0, 0]
                           * basis).sum(dim=1) for k, cost in enumerate(COSTS)}

    def costs(self, x: torch.Tensor, yaw: np.ndarray) -> dict:
        a = self.network.architecture
        raw = self.raw(x, yaw)
        result = {}
        for cost, z in raw.items():
            z0 = a.raw_log_cost(self.levels[cost])
            result[cost] = a.adjust(z0 + self.alphas[cost] * (z - z0)).numpy()
        return result

    def head(self, cost: str):
        """One cost's head, scored like a model (what bench/floor_curve.gaps calls)."""
        trunk = self

        class Head:
            window = trunk.window

            def score_cells(self, terrain, rows, cols, yaw):
                features = compute_features(terrain.stack(channels), channels, terrain.resolution)
                windows = corner_windows(features, rows, cols, trunk.window)
                x = torch.from_numpy(np.ascontiguousarray(windows.transpose(0, 2, 3, 1))).permute(0, 3, 1, 2)
                return trunk.costs(x, np.asarray(yaw))[cost]

        return Head()


def train_shared(runs: list, seed: int) -> tuple[SharedTrunk, dict]:
    runs = [jointly_measured(run) for run in runs]
    train_runs, val_runs, _ = validation_split(runs, 0.2, seed)
    plan = plan_network(None, None, profile=profile, cost="velocity", window=None, frame="map", ahead=0,
                        c_max=common_c_max(runs))
    a, window = plan.architecture, plan.window

    def samples(some, cost):
        return extract_samples(some, channels=channels, window=window, cost=cost, per_heading=True)

    train = {cost: samples(train_runs, cost) for cost in COSTS}
    val = {cost: samples(val_runs, cost) for cost in COSTS}
    first = train[COSTS[0]]
    assert all(np.array_equal(train[c].yaw, first.yaw) and len(val[c]) == len(val[COSTS[0]]) for c in COSTS)
    levels = {cost: float(train[cost].costs.mean()) for cost in COSTS}
    scale = {cost: float(train[cost].costs.var()) for cost in COSTS}
    torch.manual_seed(seed)
    network = FourierNet(feature_channels(channels), a)
    block = a.coefficients + a.reach
    network.body.dense2 = nn.Linear(a.dense, len(COSTS) * block)
    with torch.no_grad():
        network.body.dense2.bias.zero_()
        for k, cost in enumerate(COSTS):
            network.body.dense2.bias[k * block] = a.raw_log_cost(levels[cost])
    shuffle = torch.Generator().manual_seed(seed)
    mirrors = torch.Generator().manual_seed(seed + 1)
    x_all, yaw_all = as_tensor(first), torch.from_numpy(first.yaw)
    targets = torch.stack([torch.from_numpy(train[c].costs) for c in COSTS], dim=1)
    x_val, yaw_val = as_tensor(val[COSTS[0]]), val[COSTS[0]].yaw
    val_targets = {c: val[c].costs for c in COSTS}
    optimizer = torch.optim.AdamW(network.parameters(), lr=LR, weight_decay=WEIGHT_DECAY)
    trunk = SharedTrunk(network, levels, {c: 1.0 for c in COSTS}, window)
    best, best_state, since, history = math.inf, None, 0, []
    for _ in range(epochs):
        network.train()
        order, group = epoch_groups(first.runs, GROUP_POSES, shuffle)
        choice = group_choice(group, "dihedral", mirrors)
        x_train, yaw_train = augment_with_yaw(x_all, yaw_all, first.channels, "dihedral", mirrors, choice=choice)
        basis = heading_inputs(network, yaw_train)
        if order.shape[0] % BATCH == 1:
            order = order[:-1]
        for start in range(0, order.shape[0], BATCH):
            index = order[start:start + BATCH]
            batch = crop_batch(x_train[index], first.cells[index.numpy()], group[index].numpy(),
                               choice[index].numpy(), "dihedral")
            out = crop_outputs(network, batch)
            loss = 0.0
            for k, cost in enumerate(COSTS):
                z = (batch.gather(grid_coefficients(network, out[:, k * block:(k + 1) * block])) * basis[index]).sum(1)
                loss = loss + ((a.adjust(z) - targets[index, k]) ** 2).mean() / scale[cost]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        network.eval()
        predicted = trunk.costs(x_val, yaw_val)
        val_loss = sum(float(np.mean((predicted[c] - val_targets[c]) ** 2)) / scale[c] for c in COSTS)
        history.append(val_loss)
        if val_loss < best:
            best, best_state, since = val_loss, copy.deepcopy(network.state_dict()), 0
        else:
            since += 1
            if since >= PATIENCE:
                break
    network.load_state_dict(best_state)
    network.eval()
    # the recipe's shrink fall-back, per head, on the validation terrains
    raw = trunk.raw(x_val, yaw_val)
    alphas = {}
    for cost in COSTS:
        z0 = a.raw_log_cost(levels[cost])
        grid = np.round(np.arange(0.0, 1.0 + SHRINK_STEP / 2, SHRINK_STEP), 6)
        errors = [float(np.sqrt(np.mean((a.adjust(z0 + g * (raw[cost] - z0)).numpy() - val_targets[cost]) ** 2)))
                  for g in grid]
        alphas[cost] = float(grid[int(np.argmin(errors))])
    trunk.alphas = alphas
    return trunk, {"epochs_run": len(history), "best_epoch": int(np.argmin(history)) + 1, "alpha": alphas}


heads = {cost: [] for cost in SCORED}
for seed in seeds:
    began = time.perf_counter()
    trunk, info = train_shared(pool, seed)
    seconds = time.perf_counter() - began
    for cost in SCORED:
        constant = float(extract_samples(pool, channels=channels, window=profile.window, cost=cost).costs.mean())
        head = trunk.head(cost)
        heads[cost].append(head)
        record = {"robot": ROBOT, "cost": cost, "label": "shared-trunk", "runs": size, "val_runs": 4,
                  "val_start": val_start, "seed": seed, "architecture": "terrex-fourier-v1 (shared trunk, 3 heads)",
                  "epochs": epochs, "epochs_run": info["epochs_run"], "best_epoch": info["best_epoch"],
                  "alpha": info["alpha"][cost], "train_seconds": round(seconds, 1),
                  **fc.gaps(head, fc.linear_baseline(pool, cost), constant, validation[cost], cost)}
        print(json.dumps(record), flush=True)
        print(f"shared trunk {cost} {size} runs fold {val_start} seed {seed}: gap {record['floor_gap']:.3f} "
              f"({seconds:.0f} s, {info})", file=sys.stderr, flush=True)
if len(seeds) > 1:
    for cost in SCORED:
        constant = float(extract_samples(pool, channels=channels, window=profile.window, cost=cost).costs.mean())
        record = {"robot": ROBOT, "cost": cost, "label": "shared-trunk", "runs": size, "val_runs": 4,
                  "val_start": val_start, "seed": "mean", "seeds": seeds,
                  **fc.gaps(fc.MeanOf(heads[cost]), fc.linear_baseline(pool, cost), constant, validation[cost], cost)}
        print(json.dumps(record), flush=True)
