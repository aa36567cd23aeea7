"""Training a heading-aware network (``costmodel.model.fourier``) on map crops: the trunk once per
group of overlapping windows instead of once per window.

A ``terrex-fourier-v1`` window is wide (the footprint plus the reach on every side: 14 cells for
scarab2, 49 footprint windows), its trunk is unpadded and map-frame, and a trajectory's
consecutive poses overlap almost entirely. So the windows of a few consecutive samples of one
run are pasted back into the crop of the map they cover (their features are cut from one map's
features, so they agree cell for cell where they overlap), layers 1-12 run once over the crop,
and each sample takes its coefficients of z(θ) at its position in it. Per sample the result is the per-window forward's, to float rounding:

* unpadded convolutions, max-pool and PReLU give each crop position exactly the value the
  window's own pass gives it; layer 9's box average and dense1 commute (both linear) and act
  per position, so they run on the crop too, and so do layers 10-13 and the readout stencil
  (as ``costmodel.model.dense`` scores a whole map): each window takes its coefficients
  at its own position;
* batch normalisation in training mode takes its statistics as the per-window pass does, over
  every window's positions: each crop position is weighted by how many of the batch's windows
  cover it (:func:`weighted_batch_norm`; the running statistics are updated alike);
* a window symmetry (``costmodel.learn.augment``) is drawn per group, not per window: the crop
  is transformed once and each window's place in it moved with it.

What changes against the per-window pass, and only this: the order of samples within an epoch
(batches are made of groups of :data:`GROUP_POSES` consecutive samples of one run, the groups
shuffled, their boundaries moved by a random offset each epoch), the symmetry drawn per group,
and the dropout masks (layers 8 and 12, drop2 and drop3) drawn per crop position, so shared by
the windows that cover it (each window's own masks have the same distribution). docs/model.md ("Training it fast")
gives the cross-validation that says it does not change the result, and the speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from costmodel.learn.augment import GROUPS, group_elements
from costmodel.model.fourier import BoxAverage, FourierNet
from costmodel.model.samples import SampleSet

GROUP_POSES = 32      # consecutive samples of one run whose windows share a crop


def crop_ready(network: nn.Module, samples: SampleSet) -> bool:
    """Whether :func:`crop_costs` can train ``network`` on ``samples``: a ``FourierNet`` and
    map-frame samples that know where their windows lie (``SampleSet.cells``)."""
    return isinstance(network, FourierNet) and samples.cells is not None and bool((samples.cells >= 0).all())


def epoch_groups(runs: np.ndarray, size: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """``(order, group)`` of one epoch over samples of runs ``runs`` ``[N]`` (in each run's pose
    order): groups of ``size`` consecutive samples of one run (the boundaries moved by a random
    offset), ``group`` the group index of each sample ``[N]`` and ``order`` the samples group by
    group, the groups in a random order."""
    count = runs.shape[0]
    offset = int(torch.randint(size, (1,), generator=generator))
    keys = np.stack([runs, (np.arange(count) + offset) // size], axis=1)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.reshape(-1)
    rank = torch.randperm(int(group.max()) + 1 if count else 0, generator=generator).numpy()
    order = np.lexsort((np.arange(count), rank[group]))
    return torch.from_numpy(order), torch.from_numpy(group.astype(np.int64))


def group_choice(group: torch.Tensor, augmentation: str, generator: torch.Generator) -> torch.Tensor:
    """The element of ``augmentation`` of each sample, one drawn per group of ``group`` ``[N]``."""
    count = int(group.max()) + 1 if group.numel() else 0
    return group_elements(count, augmentation, generator)[group]


@dataclass(frozen=True)
class CropBatch:
    """A batch's windows pasted into crops: ``crops`` ``[G, C, H, W]`` corner features (zero
    where no window lies), and per window its crop ``group`` and the first row and column of
    its ``patch × patch`` corners in it (int64 ``[N]`` each)."""

    crops: torch.Tensor
    group: torch.Tensor
    rows: torch.Tensor
    cols: torch.Tensor
    patch: int

    def cover(self, size: int) -> torch.Tensor:
        """float32 ``[G, H', W']``: how many windows cover each position of a layer whose window
        block is ``size × size`` (the layer's grid is the crop's less ``patch − size``)."""
        shrink = self.patch - size
        groups, height, width = self.crops.shape[0], self.crops.shape[2] - shrink, self.crops.shape[3] - shrink
        corners = torch.zeros(groups, height + 1, width + 1)
        ones = torch.ones(self.group.shape[0])
        for dr, dc, sign in ((0, 0, 1.0), (size, 0, -1.0), (0, size, -1.0), (size, size, 1.0)):
            corners.index_put_((self.group, self.rows + dr, self.cols + dc), sign * ones, accumulate=True)
        return corners.cumsum(1).cumsum(2)[:, :height, :width]

    def gather(self, x: torch.Tensor) -> torch.Tensor:
        """Each window's value of a map over the crops whose position ``(0, 0)`` is the
        window's first, ``x`` ``[G, C, H', W']`` → ``[N, C]``."""
        flat = (self.group * x.shape[2] + self.rows) * x.shape[3] + self.cols
        return x.permute(0, 2, 3, 1).reshape(-1, x.shape[1]).index_select(0, flat)


def crop_batch(windows: torch.Tensor, starts: np.ndarray, group: np.ndarray, choice: np.ndarray | None,
               augmentation: str | None) -> CropBatch:
    """The :class:`CropBatch` of window corner features ``windows`` ``[N, C, p, p]`` (already
    under their symmetry, ``choice`` the element index of ``augmentation`` per window, one per
    group; None: untransformed), the first cells ``starts`` ``[N, 2]`` of the windows on their
    run's map, and their ``group`` ``[N]`` (the windows of one group are of one run). A group
    whose crop would hold more positions than its windows alone is split into one per window."""
    count, channels, patch = windows.shape[0], windows.shape[1], windows.shape[2]
    _, group = np.unique(group, return_inverse=True)
    group = group.reshape(-1)
    low, high = _bounds(starts, group)
    members = np.bincount(group)
    sides = high - low + patch
    sprawling = sides[:, 0] * sides[:, 1] > members * patch * patch
    if sprawling.any():
        alone = sprawling[group]
        group = np.where(alone, group.max() + 1 + np.arange(count), group)
        _, group = np.unique(group, return_inverse=True)
        group = group.reshape(-1)
        low, high = _bounds(starts, group)
        sides = high - low + patch
    rows, cols = starts[:, 0] - low[group, 0], starts[:, 1] - low[group, 1]
    height, width = sides[group, 0], sides[group, 1]
    if choice is not None and augmentation is not None:
        element = np.array(GROUPS[augmentation])[choice]          # [N, 3]: transpose, flip x, flip y
        transpose = element[:, 0]
        rows, cols = np.where(transpose, cols, rows), np.where(transpose, rows, cols)
        height, width = np.where(transpose, width, height), np.where(transpose, height, width)
        cols = np.where(element[:, 1], width - patch - cols, cols)
        rows = np.where(element[:, 2], height - patch - rows, rows)
        sides = np.zeros_like(sides)
        np.maximum.at(sides, group, np.stack([height, width], axis=1))
    crops = torch.zeros(int(group.max()) + 1, int(sides[:, 0].max()), int(sides[:, 1].max()), channels,
                        dtype=windows.dtype)
    batch = CropBatch(crops.permute(0, 3, 1, 2), torch.from_numpy(group.astype(np.int64)),
                      torch.from_numpy(rows.astype(np.int64)), torch.from_numpy(cols.astype(np.int64)), patch)
    steps = torch.arange(patch)
    crops[batch.group[:, None, None], (batch.rows[:, None] + steps)[:, :, None],
          (batch.cols[:, None] + steps)[:, None, :]] = windows.detach().permute(0, 2, 3, 1)
    return batch


def _bounds(starts: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per group the least and the greatest first cell of its windows, ``[G, 2]`` each."""
    groups = int(group.max()) + 1
    low = np.full((groups, 2), np.iinfo(np.int64).max)
    high = np.full((groups, 2), np.iinfo(np.int64).min)
    np.minimum.at(low, group, starts)
    np.maximum.at(high, group, starts)
    return low, high


def weighted_batch_norm(x: torch.Tensor, weight: torch.Tensor, bn: nn.BatchNorm2d) -> torch.Tensor:
    """``bn`` on crop maps ``x`` ``[G, C, h, w]`` as it acts on the windows they hold: in training
    mode with the mean and (biased) variance over the positions weighted by ``weight`` ``[G, h,
    w]`` (how many windows cover each), the running statistics updated as over that many
    positions; in inference mode (a frozen layer) with the running statistics."""
    if not bn.training:
        return F.batch_norm(x, bn.running_mean, bn.running_var, bn.weight, bn.bias, False, 0.0, bn.eps)
    total = weight.sum()
    w = weight[:, None]
    mean = (x * w).sum(dim=(0, 2, 3)) / total
    centred = x - mean.view(1, -1, 1, 1)
    var = (centred * centred * w).sum(dim=(0, 2, 3)) / total
    if bn.track_running_stats and bn.running_mean is not None and bn.running_var is not None:
        with torch.no_grad():
            bn.num_batches_tracked += 1
            momentum = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
            bn.running_mean.mul_(1 - momentum).add_(momentum * mean.detach())
            bn.running_var.mul_(1 - momentum).add_(momentum * var.detach() * total / (total - 1))
    scale = bn.weight / torch.sqrt(var + bn.eps)
    return centred * scale.view(1, -1, 1, 1) + bn.bias.view(1, -1, 1, 1)


def crop_coefficients(network: FourierNet, batch: CropBatch) -> torch.Tensor:
    """The ``[N, 2M + 1]`` coefficients of z(θ) of each window of ``batch``: what
    ``network.coefficients`` gives for the windows one by one (module docstring)."""
    return batch.gather(grid_coefficients(network, crop_outputs(network, batch)))


def grid_coefficients(network: FourierNet, x: torch.Tensor) -> torch.Tensor:
    """The coefficients of z(θ) ``[crops, 2M + 1, h − 2G, w − 2G]`` at every position of layer 13's
    outputs ``x`` ``[crops, 2M + 1 + G, h, w]`` on the crops' grid: the centre's own plus the
    readout stencil over its (2G + 1)² positions."""
    a = network.architecture
    own = x[:, :a.coefficients, a.reach:x.shape[2] - a.reach, a.reach:x.shape[3] - a.reach]
    return own if a.reach == 0 else own + F.conv2d(x[:, a.coefficients:], network.kernels)


def crop_outputs(network: FourierNet, batch: CropBatch) -> torch.Tensor:
    """Layer 13's outputs ``[crops, 2M + 1 + G, h, w]`` on the crops' grid of positions, each
    position what ``network.outputs`` gives there for a window alone (module docstring)."""
    a, patch = network.architecture, batch.patch
    x = batch.crops if network.adapter is None else network.adapter(batch.crops)
    features = x
    x = network.trunk_input(x)
    for _, name, layer in network.layer_list():  # the network's own layers, three acting on the crop's grid
        block = patch - (batch.crops.shape[2] - x.shape[2])  # the window block each position of x stands for
        x = network.layer_input(name, x, features, patch - 2 * a.reach)
        if isinstance(layer, nn.BatchNorm2d):
            x = weighted_batch_norm(x, batch.cover(block), layer)
        elif isinstance(layer, BoxAverage):  # each window's box of (block − 2G)² positions, at every position
            x = F.avg_pool2d(x, block - 2 * a.reach, stride=1)
        elif isinstance(layer, nn.Linear):
            x = _dense(layer, x)
        else:
            x = layer(x)
    return x


def _dense(layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """A dense layer at every position of ``x`` ``[G, C, h, w]`` (channels-last strides, so the
    permuted view is contiguous: a matrix product, faster here than a 1 × 1 convolution)."""
    assert isinstance(layer, nn.Linear)
    return F.linear(x.permute(0, 2, 3, 1), layer.weight, layer.bias).permute(0, 3, 1, 2)


def crop_costs(network: FourierNet, batch: CropBatch, basis: torch.Tensor) -> torch.Tensor:
    """The costs ``[N]`` of ``batch``'s windows at the headings whose ``heading_basis`` rows are
    ``basis`` ``[N, 2M + 1]``: ``network(windows, basis)`` from the crops."""
    return network.architecture.adjust((crop_coefficients(network, batch) * basis).sum(dim=1))
