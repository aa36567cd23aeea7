"""The recipe's ``loss="student_t"``: a Student-t likelihood around the prediction whose scale
is learned with the network (``costmodel.learn.fit.student_t_nll``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import stats

from costmodel.learn.fit import _loss, fit, student_t_nll, target_scale
from costmodel.learn.recipe import LOSSES, STUDENT_T_DOF
from costmodel.model.features import feature_channels
from costmodel.model.network import CostNet
from costmodel.model.samples import extract_samples
from tests.testkit.synthetic import synthetic_run

CHANNELS = ["elevation", "a", "b"]


@pytest.mark.parametrize("scale", [0.3, 2.0])
def test_the_loss_is_the_student_t_negative_log_likelihood_up_to_its_constant(scale):
    residuals = [torch.tensor([0.1, -0.4, 2.5]), torch.tensor([-3.0, 0.0, 7.0, 0.2])]
    log_scale = torch.tensor(math.log(scale))
    offsets = [float(student_t_nll(r, log_scale)) + float(np.mean(stats.t.logpdf(r.numpy(), STUDENT_T_DOF, scale=scale)))
               for r in residuals]
    assert offsets[0] == pytest.approx(offsets[1], abs=1e-5)      # the same constant for any residuals
    # and the constant is the log-density's: -log Γ((ν+1)/2) + log Γ(ν/2) + log(νπ)/2
    nu = STUDENT_T_DOF
    assert offsets[0] == pytest.approx(math.lgamma((nu + 1) / 2) - math.lgamma(nu / 2) - 0.5 * math.log(nu * math.pi),
                                       abs=1e-5)


def test_a_far_residual_pulls_less_than_a_near_one():
    residual = torch.tensor([2.0, 10.0], requires_grad=True)
    student_t_nll(residual, torch.tensor(0.0)).backward()
    assert residual.grad is not None
    pull_near, pull_far = residual.grad.tolist()
    assert pull_far < pull_near                     # (ν + 1) r / (ν s² + r²) falls beyond r = √ν s
    # the recipe's loss of that name is this function of prediction − target
    assert "student_t" in LOSSES
    assert float(_loss(torch.tensor([3.0]), torch.tensor([1.0]), "student_t", 1.0, torch.tensor(0.0))) == \
        pytest.approx(float(student_t_nll(torch.tensor([2.0]), torch.tensor(0.0))))


def test_the_starting_scale_is_the_costs_robust_spread():
    costs = torch.tensor([1.0, 1.0, 2.0, 3.0, 100.0])
    # median 2, absolute deviations 1, 1, 0, 1, 98: their median 1
    assert target_scale(costs) == pytest.approx(1.4826)
    assert target_scale(torch.full((4,), 5.0)) == pytest.approx(5e-3)   # no spread: kept off 0


@pytest.mark.slow  # a small training of 4 epochs: about 1-3 s
def test_a_fit_learns_the_scale_and_records_it_each_epoch():
    samples = [extract_samples([synthetic_run(seed, poses=200) for seed in seeds], channels=CHANNELS, window=8,
                               cost="velocity") for seeds in ((0, 1), (2,))]
    torch.manual_seed(0)
    network = CostNet(feature_channels(CHANNELS))
    history = fit(network, samples[0], samples[1], epochs=4, batch_size=64, seed=3, lr=1e-2, loss="student_t")
    scales = [entry["scale"] for entry in history]
    start = target_scale(torch.from_numpy(samples[0].costs))
    assert all(math.isfinite(scale) and scale > 0 for scale in scales)
    assert scales[-1] != pytest.approx(start, rel=1e-3)         # learned, not fixed
    assert all(math.isfinite(entry["val_rmse"]) for entry in history)
