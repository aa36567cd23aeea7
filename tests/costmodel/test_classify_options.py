"""The traversability classifier's recipe options: the BCE's positive-class weight
(costmodel.learn.fit.bce), the calibration's method and samples (costmodel.learn.classify)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from costmodel.core.errors import TerrexError
from costmodel.core.traversability import TRAVERSABLE
from costmodel.learn.classify import calibrate
from costmodel.learn.fit import bce


def test_the_positive_weight_scales_the_not_traversable_term_of_the_bce():
    p = torch.tensor([0.2, 0.7, 0.9, 0.4], dtype=torch.float64)
    y = torch.tensor([1.0, 0.0, 0.5, 1.0], dtype=torch.float64)    # a cell mean of labels is 0.5
    positive, negative = -(y * torch.log(p)).mean(), -((1 - y) * torch.log1p(-p)).mean()
    assert float(bce(p, y)) == pytest.approx(float(positive + negative))
    assert float(bce(p, y, 3.0)) == pytest.approx(float(3.0 * positive + negative))


def test_unknown_calibration_method_or_samples_is_a_clear_error():
    network = torch.nn.Linear(1, 1)     # never used: the options are checked first
    with pytest.raises(TerrexError, match="unknown calibration 'isotonic'"):
        calibrate(network, None, "isotonic")  # type: ignore[arg-type]  # a stand-in network, never used
    with pytest.raises(TerrexError, match="unknown calibration samples 'cells'"):
        calibrate(network, None, "platt", "cells")  # type: ignore[arg-type]  # a stand-in network, never used


@pytest.mark.slow  # a training (one epoch) and pose extraction: seconds
def test_a_classifier_calibrated_on_the_validation_poses(sim_run_files):
    from costmodel import read_run, train

    runs = [read_run(p) for p in sim_run_files["scarab2"]]
    model = train(runs[:1], val_runs=runs[1:], robot="scarab2", cost=TRAVERSABLE, epochs=1, average_cells=True,
                  calibrate_on="poses", calibration="temperature", positive_weight=2.0,
                  architecture_id="terrex-cnn-v1")
    training = model.card["training"]
    record = training["calibration"]
    assert training["positive_weight"] == 2.0
    assert record["method"] == "temperature" and record["samples"] == "poses" and record["shift"] == 0.0
    # every labelled validation pose, more than the cell means the network validated on
    labelled = int(np.isfinite(runs[1].cost(TRAVERSABLE)).sum())
    assert training["samples"]["val"] < record["val_poses"] <= labelled
