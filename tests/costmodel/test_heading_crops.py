"""Training the heading-aware network on map crops (``costmodel.learn.crops``): per window the
same outputs, gradients and batch-normalisation statistics as running each window alone, under
every window symmetry, with a transfer adapter and frozen layers; the epoch's groups; ``fit``
takes the crop path only where it applies."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from tests.testkit.heading import random_heading_model
from tests.testkit.synthetic import synthetic_run

from costmodel.core.errors import TerrexError
from costmodel.learn.augment import GROUPS, augment_with_yaw
from costmodel.learn.crops import crop_batch, crop_costs, crop_ready, epoch_groups, group_choice
from costmodel.learn.fit import fit
from costmodel.learn.metrics import as_tensor, heading_inputs, network_costs
from costmodel.model.derived import RELIEF
from costmodel.model.features import feature_channels
from costmodel.model.fourier import FourierNet
from costmodel.model.samples import extract_samples


@pytest.fixture(scope="module")
def samples():
    runs = [synthetic_run(seed, size=48, poses=300) for seed in range(2)]
    return extract_samples(runs, channels=["elevation", "a", "b"], window=14, cost="velocity")


def _network(adapter: bool = False, frozen: int = 0) -> FourierNet:
    """A random heading-aware network without dropout (its masks are drawn per crop position, so
    only a network without it has one answer per window), in training mode."""
    net = random_heading_model(harmonics=2, reach=3, adapter_from=["elevation", "a", "b", "c"] if adapter else None,
                               channels=["elevation", "a", "b"]).network
    assert isinstance(net, FourierNet)
    net.body.drop2.p = net.body.drop3.p = 0.0
    net.freeze_first(frozen)
    return net.train()


def _both(net: FourierNet, samples, index: torch.Tensor, group: torch.Tensor, choice: torch.Tensor | None,
          augmentation: str | None, x: torch.Tensor | None = None):
    """The costs and parameter gradients of the per-window pass and of the crop pass over the
    samples ``index``, each from its own copy of ``net``, and the two copies."""
    x = as_tensor(samples) if x is None else x
    yaw = torch.from_numpy(samples.yaw)
    if augmentation is not None:
        x, yaw = augment_with_yaw(x, yaw, samples.channels, augmentation, None, choice=choice)
    basis = heading_inputs(net, yaw)
    window_net, crop_net = copy.deepcopy(net), copy.deepcopy(net)
    per_window = network_costs(window_net, x[index], basis[index])
    batch = crop_batch(x[index], samples.cells[index.numpy()], group[index].numpy(),
                       None if choice is None else choice[index].numpy(), augmentation)
    cropped = crop_costs(crop_net, batch, basis[index])
    (per_window.square().sum()).backward()
    (cropped.square().sum()).backward()
    return per_window, cropped, window_net, crop_net, batch


def _assert_same(per_window, cropped, window_net, crop_net):
    torch.testing.assert_close(cropped, per_window, rtol=1e-4, atol=1e-6)   # float rounding, as dense scoring
    largest = max(float(p.grad.abs().max()) for p in window_net.parameters() if p.grad is not None)
    for (name, a), b in zip(window_net.named_parameters(), crop_net.parameters()):
        if a.grad is None:
            assert b.grad is None, name
            continue
        # relative to the layer's largest gradient, plus rounding relative to the network's (a
        # bias before batch normalisation in training mode has no gradient but rounding)
        torch.testing.assert_close(b.grad, a.grad, rtol=0, atol=1e-4 * float(a.grad.abs().max()) + 2e-5 * largest,
                                   msg=name)
    for (name, a), b in zip(window_net.named_buffers(), crop_net.buffers()):
        torch.testing.assert_close(b.float(), a.float(), rtol=1e-5, atol=1e-6, msg=name)


@pytest.mark.parametrize("augmentation", [None, "dihedral"])
def test_crops_give_each_window_its_own_outputs_gradients_and_statistics(samples, augmentation):
    net = _network()
    order, group = epoch_groups(samples.runs, 16, torch.Generator().manual_seed(0))
    choice = group % len(GROUPS[augmentation]) if augmentation else None     # every element in the batch
    index = order[:192]
    per_window, cropped, window_net, crop_net, batch = _both(net, samples, index, group, choice, augmentation)
    assert batch.crops.shape[0] < index.shape[0]                                # windows do share crops
    _assert_same(per_window, cropped, window_net, crop_net)
    assert int(crop_net.body.bn1.num_batches_tracked) == 1


def test_crops_with_an_adapter_and_frozen_layers(samples):
    # a student with a fourth channel (the adapter's), its first block frozen: bn1 in inference mode
    rng = np.random.default_rng(2)
    extra = as_tensor(samples)
    fourth = torch.from_numpy(rng.normal(size=extra[:, :1].shape).astype(np.float32))
    x = torch.cat([extra, fourth], dim=1).contiguous(memory_format=torch.channels_last)
    net = _network(adapter=True, frozen=4)
    assert net.input_channels == feature_channels(["elevation", "a", "b", "c"])
    # the fourth channel must agree where windows overlap: make it a map-frame field of the cells
    starts = samples.cells
    x[:, -1] = torch.from_numpy((np.sin(0.3 * (starts[:, :1, None] + np.arange(13)[None, :, None]))
                                 + np.cos(0.2 * (starts[:, 1:, None] + np.arange(13)[None, None, :]))
                                 ).astype(np.float32))
    order, group = epoch_groups(samples.runs, 32, torch.Generator().manual_seed(3))
    choice = group_choice(group, "dihedral", torch.Generator().manual_seed(4))
    samples4 = copy.copy(samples)
    samples4.channels = net.input_channels
    per_window, cropped, window_net, crop_net, _ = _both(net, samples4, order[:128], group, choice, "dihedral", x=x)
    _assert_same(per_window, cropped, window_net, crop_net)
    assert crop_net.body.conv1.weight.grad is None and crop_net.adapter.weight.grad is not None
    assert int(crop_net.body.bn1.num_batches_tracked) == 0      # frozen: its running statistics untouched


@pytest.mark.parametrize("into,trunk", [("dense2", True), ("dense1", False)])
def test_crops_with_the_relief_readout(samples, into, trunk):
    """The relief readout's terms (extra inputs of dense2 or dense1, from the relief layer at each
    footprint window's centre) on the crops' grid: each window's outputs, gradients and statistics
    as alone, under every symmetry."""
    runs = [synthetic_run(seed, size=48, poses=300) for seed in range(2)]
    relief = extract_samples(runs, channels=["elevation", "a", "b", RELIEF], window=14, cost="velocity")
    net = random_heading_model(harmonics=2, reach=3, channels=["elevation", "a", "b", RELIEF],
                               relief_readout=(0.025, 0.05, 0.1), relief_into=into, relief_trunk=trunk).network
    assert isinstance(net, FourierNet)
    net.body.drop2.p = net.body.drop3.p = 0.0
    order, group = epoch_groups(relief.runs, 16, torch.Generator().manual_seed(5))
    choice = group % len(GROUPS["dihedral"])
    per_window, cropped, window_net, crop_net, _ = _both(net.train(), relief, order[:160], group, choice, "dihedral")
    _assert_same(per_window, cropped, window_net, crop_net)
    layer = window_net.body.dense2 if into == "dense2" else window_net.body.dense1
    assert float(layer.weight.grad[:, -3:].abs().max()) > 0      # the readout's weights learn


def test_a_group_that_sprawls_is_split_into_single_windows(samples):
    net = _network()
    first, last = np.flatnonzero(samples.runs == 0)[[0, -1]]
    far = np.abs(samples.cells - samples.cells[first]).max(axis=1) > 20
    index = torch.tensor([first, first + 1, int(np.flatnonzero(far & (samples.runs == 0))[0]), last])
    group = torch.zeros(len(samples), dtype=torch.int64)          # one group for windows far apart
    per_window, cropped, window_net, crop_net, batch = _both(net, samples, index, group, None, None)
    assert batch.crops.shape[0] == index.shape[0]
    _assert_same(per_window, cropped, window_net, crop_net)


def test_an_epochs_groups_are_consecutive_samples_of_one_run(samples):
    order, group = epoch_groups(samples.runs, 16, torch.Generator().manual_seed(5))
    assert sorted(order.tolist()) == list(range(len(samples)))
    for g in np.unique(group.numpy()):
        members = np.flatnonzero(group.numpy() == g)
        assert members.size <= 16 and np.all(np.diff(members) == 1) and np.unique(samples.runs[members]).size == 1
        position = np.flatnonzero(np.isin(order.numpy(), members))
        assert np.all(np.diff(position) == 1)                      # a group's samples come together
    again, _ = epoch_groups(samples.runs, 16, torch.Generator().manual_seed(5))
    assert torch.equal(order, again)


@pytest.mark.slow  # two short trainings of a heading-aware network (1.8 s)
def test_fit_takes_crops_only_where_they_apply(samples):
    net = random_heading_model(harmonics=2, reach=3).network
    some_samples = samples.subset(np.arange(len(samples)) < 160)
    assert crop_ready(net, some_samples)
    loose = some_samples.subset(np.ones(len(some_samples), bool))
    loose.cells = None                                             # samples that do not know their cells
    assert not crop_ready(net, loose)
    for some in (some_samples, loose):
        history = fit(copy.deepcopy(net), some, None, epochs=1, batch_size=64, augmentation="dihedral")
        assert np.isfinite(history[0]["loss"])
    with pytest.raises(TerrexError, match="crop group"):
        fit(copy.deepcopy(net), some_samples, None, epochs=1, crop_group=0)
