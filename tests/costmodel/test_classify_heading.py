"""The heading-aware traversability classifier (costmodel.learn.classify on terrex-fourier-v1):
Platt and temperature calibration fold into the Fourier head exactly at every heading, and a trained
classifier gives P(not traversable) per heading bin."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from costmodel.core.traversability import TRAVERSABLE
from costmodel.learn.classify import calibrate, classifier_architecture, probability, scores_z
from costmodel.learn.metrics import network_costs
from costmodel.model.derived import RELIEF
from costmodel.model.features import feature_channels
from costmodel.model.fourier import FOURIER_ID, FourierArchitecture, FourierNet, heading_basis
from costmodel.model.heading_model import HeadingModel
from costmodel.model.samples import SampleSet
from costmodel.model.costmaps import score

CHANNELS = ["elevation"]


def labelled_windows(network: FourierNet, count: int, seed: int) -> SampleSet:
    """Random windows at random headings, labelled 1 with the probability of a sharper version
    of the network's own score (so that calibration has a temperature and a shift to find)."""
    rng = np.random.default_rng(seed)
    width = network.architecture.min_window() + 2
    features = rng.normal(0.0, 1.0, (count, len(network.features), width - 1, width - 1)).astype(np.float32)
    yaw = rng.uniform(-np.pi, np.pi, count)
    samples = SampleSet(features=features, costs=np.zeros(count, np.float32), runs=np.zeros(count, np.int64),
                        channels=list(network.features), window=width, yaw=yaw)
    z = scores_z(network, samples)
    truth = probability(2.5 * (z - z.mean()) + np.log(np.arctanh(0.3)))
    samples.costs = (rng.uniform(size=count) < truth).astype(np.float32)
    return samples


@pytest.mark.slow  # 600 labelled windows and a calibration fitted per method (0.4 s of CPU each; 8-9 s with two torch threads on a busy machine)
@pytest.mark.parametrize("method", ["platt", "temperature"])
@pytest.mark.parametrize("readout", [(), (0.025, 0.05, 0.1)], ids=["elevation", "relief_readout"])
def test_calibration_folds_into_the_fourier_head_at_every_heading(method, readout):
    """With the relief readout too: its terms are inputs of dense2, so z stays linear in it."""
    torch.manual_seed(0)
    channels = [*CHANNELS, RELIEF] if readout else CHANNELS
    network = FourierNet(feature_channels(channels), FourierArchitecture(harmonics=2, reach=2, c_max=1.0,
                                                                         relief_readout=readout))
    with torch.no_grad():
        network.body.dense2.weight.mul_(3.0)    # a head whose score varies with the heading
    samples = labelled_windows(network, 600, seed=1)
    x = torch.from_numpy(samples.features[:40])
    headings = np.linspace(-np.pi, np.pi, 16, endpoint=False)
    bases = [torch.from_numpy(np.repeat(heading_basis(h, 2)[None].astype(np.float32), 40, axis=0)) for h in headings]
    network.eval()
    with torch.inference_mode():
        before = [network_costs(network, x, basis, raw=True).double().numpy() for basis in bases]
    record = calibrate(network, samples, method)
    assert record["method"] == method and record["val_bce_after"] < record["val_bce_before"]
    assert record["temperature"] != pytest.approx(1.0, abs=0.05)
    if method == "platt":
        assert record["shift"] != pytest.approx(0.0, abs=0.05)
    else:
        assert record["shift"] == 0.0     # the temperature alone: the ranking's scale, no shift
    with torch.inference_mode():
        for z, basis in zip(before, bases):
            # the network's own output is the calibrated probability, per heading
            np.testing.assert_allclose(network(x, basis).double().numpy(),
                                       probability(z / record["temperature"] + record["shift"]), rtol=1e-4,
                                       atol=1e-6)


@pytest.mark.slow  # a small ensemble training of the heading-aware classifier (a few seconds)
def test_a_heading_aware_classifier_gives_p_stuck_per_heading_bin(sim_run_files):
    from costmodel import read_run
    from costmodel.learn.ensembles import train_ensemble

    runs = [read_run(p) for p in sim_run_files["scarab2"]]
    model = train_ensemble(runs, members=2, workers=1, robot="scarab2", cost=TRAVERSABLE, epochs=2,
                           val_fraction=0.5, architecture_id=FOURIER_ID)
    assert isinstance(model, HeadingModel) and model.card["architecture"]["id"] == FOURIER_ID
    assert model.card["training"]["loss"] == "bce" and model.card["training"]["calibration"]["method"] == "platt"
    every = score(model, runs[0].map, heading="all", layers=("mean", "sigma"))
    assert every.mean.ndim == 3 and every.mean.shape[0] == model.headings > 1
    known = np.isfinite(every.mean)
    assert known.any() and ((every.mean[known] > 0) & (every.mean[known] < 1)).all()
    assert (every.sigma[known] >= 0).all()
    # the P of a cell differs between headings somewhere: the label is along the heading
    cells = known.all(axis=0)        # a cell is scored in every bin or in none
    assert (known.any(axis=0) == cells).all()
    assert np.ptp(every.mean[:, cells], axis=0).max() > 1e-4


def test_the_pioneer_classifier_is_heading_aware_by_default_the_others_not():
    # the inner cross-validation's choice (docs/results.md "Round 3"); training reads it when no
    # architecture is named
    assert classifier_architecture("pioneer3at") == FOURIER_ID
    assert classifier_architecture("scarab2") is None and classifier_architecture("spot") is None
