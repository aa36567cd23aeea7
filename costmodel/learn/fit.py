"""The training loop: Adam(W) on MAPE (thesis Eq. 11) or MSE over window samples, with
validation each epoch, early stopping and the window symmetries (``costmodel.learn.augment``).

Determinism: for a seed, the order of batches, dropout and the augmentation draws are fixed,
so a fit on the CPU repeats bit for bit (with the same torch build and thread count).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from costmodel.core.errors import TerrexError
from costmodel.learn.augment import augment_with_yaw, check_group
from costmodel.learn.crops import GROUP_POSES, crop_batch, crop_costs, crop_ready, epoch_groups, group_choice
from costmodel.learn.metrics import (as_tensor, heading_inputs, mape, network_costs, network_predictions, rmse,
                                     unique_windows)
from costmodel.learn.recipe import HUBER_DELTA, LOSSES, LR_PLATEAU_FACTOR, STUDENT_T_DOF, Progress
from costmodel.model.torch_threads import torch_threads
from costmodel.model.fourier import FourierNet
from costmodel.model.network import TrunkNet, check_window
from costmodel.model.samples import SampleSet


def fit(network: TrunkNet, train_samples: SampleSet, val_samples: SampleSet | None = None, *, epochs: int,
        lr: float = 1e-3, batch_size: int = 256, seed: int = 0, frozen_layers: int = 0,
        progress: Progress | None = None, threads: int | None = 1, weight_decay: float = 0.0,
        loss: str = "mape", patience: int | None = None, augmentation: str | None = None,
        crop_group: int | None = GROUP_POSES, positive_weight: float = 1.0,
        average_epochs: float | None = None, lr_plateau: int | None = None,
        stop_smoothing: int = 1) -> list[dict]:
    """Train ``network`` in place with Adam on MAPE; returns the history, one dict per epoch:
    ``{"epoch": k (1-based), "epochs": E, "loss": mean training loss over the epoch's batches,
    "val_loss": validation MAPE, "val_rmse": validation RMSE}`` (val keys None without
    validation samples), also passed to ``progress`` after each epoch.

    ``frozen_layers``: layers 1..l (thesis numbering, :meth:`CostNet.layer_list`) are frozen
    for the whole fit; the adapter, when present, always trains. The samples' feature channels
    must be the network's input channels, by name.

    The defaults are the thesis's loop; :class:`Recipe` adds: ``weight_decay`` (AdamW's
    decoupled decay; 0 is Adam), ``loss`` (``"mape"``, Eq. 11, ``"mse"``, ``"huber"`` (squared
    below ``HUBER_DELTA`` cost units, linear above), ``"student_t"`` (:func:`student_t_nll`, its
    scale learned with the network from :func:`target_scale`, each epoch's in the history as
    ``"scale"``), or ``"bce"`` for a
    classifier's probabilities against 0/1 labels: its validation RMSE is the Brier score's root), ``patience``
    (with validation samples: stop after that many epochs without a lower validation RMSE and
    restore the weights of the best epoch; the history ends at the last epoch run; with
    ``stop_smoothing`` k > 1 "lower" and "best" are of the mean validation RMSE of the last k
    epochs, the first k - 1 epochs are no candidates, and the weights kept are those of the
    epoch that ends the best such mean: :func:`best_epoch`; k is at most ``epochs``) and
    ``augmentation`` (each epoch, every training window under a random element of that
    symmetry group, ``costmodel.learn.augment``). A heading-aware network
    (``costmodel.model.fourier``) is fit at each sample's yaw, moved with its window, and on
    map-frame samples that know their cells its trunk runs on map crops
    (``costmodel.learn.crops``): batches of groups of ``crop_group`` consecutive samples of one
    run, the symmetry drawn per group (None: every window alone, in random batches).
    ``average_epochs``: an exponential moving average of the weights (and the batch
    normalisations' statistics) with a time constant of that many epochs
    (``torch.optim.swa_utils.AveragedModel``) is the network that is validated, stopped on and
    kept, so the noise of the last steps does not decide the model. ``lr_plateau`` (with
    validation samples): when more than that many epochs in a row have not lowered the
    validation RMSE, the learning rate is cut to ``LR_PLATEAU_FACTOR`` of itself and the count
    starts again (``torch.optim.lr_scheduler.ReduceLROnPlateau``, strictly lower as for ``patience``),
    so that the steps shrink as the fit settles instead of kicking the weights at the rate of
    the start (a rare stall's squared error moves a batch's gradient far).

    ``threads``: torch intra-op threads while fitting (None: torch's setting as it is). The
    default is one: the network is small, every op of a batch ends in a thread barrier, and on
    a machine shared with other work those barriers stall — measured on the 2-core VM under
    load, an epoch over 20 simulated runs took 0.6 s with one thread and 1.5-30 s with two.
    (Run several fits in parallel processes to use more cores.)
    """
    if list(train_samples.channels) != network.input_channels:
        raise TerrexError(f"samples have feature channels {train_samples.channels}, "
                          f"the network takes {network.input_channels}")
    if val_samples is not None and list(val_samples.channels) != network.input_channels:
        raise TerrexError(f"validation samples have feature channels {val_samples.channels}, "
                          f"the network takes {network.input_channels}")
    check_window(train_samples.window)
    if not _is_count(epochs):
        raise TerrexError(f"epochs must be a positive integer, got {epochs!r}")
    if not _is_count(batch_size, 2):
        raise TerrexError(f"batch size must be an integer of at least 2, got {batch_size!r}")
    if not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr > 0):
        raise TerrexError(f"learning rate must be a positive number, got {lr!r}")
    if not (isinstance(weight_decay, (int, float)) and math.isfinite(weight_decay) and weight_decay >= 0):
        raise TerrexError(f"weight decay must be a number of at least 0, got {weight_decay!r}")
    if loss not in LOSSES:
        raise TerrexError(f"unknown loss {loss!r} (known: {', '.join(LOSSES)})")
    if patience is not None and not _is_count(patience):
        raise TerrexError(f"patience must be a positive number of epochs or None, got {patience!r}")
    check_group(augmentation)
    if not (isinstance(positive_weight, (int, float)) and math.isfinite(positive_weight) and positive_weight > 0):
        raise TerrexError(f"positive weight must be a positive number, got {positive_weight!r}")
    if len(train_samples) < 2:
        raise TerrexError(f"training needs at least 2 samples, got {len(train_samples)}")
    if crop_group is not None and not _is_count(crop_group):
        raise TerrexError(f"crop group must be a positive number of samples or None, got {crop_group!r}")
    if average_epochs is not None and not (isinstance(average_epochs, (int, float)) and not isinstance(average_epochs, bool)
                                           and math.isfinite(average_epochs) and average_epochs > 0):
        raise TerrexError(f"average epochs must be a positive number of epochs or None, got {average_epochs!r}")
    if not _is_count(stop_smoothing):
        raise TerrexError(f"stop smoothing must be a positive number of epochs, got {stop_smoothing!r}")
    if lr_plateau is not None and not _is_count(lr_plateau):
        raise TerrexError(f"lr plateau must be a positive number of epochs or None, got {lr_plateau!r}")

    with torch_threads(threads):
        return _fit(network, train_samples, val_samples, epochs=epochs, lr=lr, batch_size=batch_size,
                    seed=seed, frozen_layers=frozen_layers, progress=progress, weight_decay=weight_decay,
                    loss=loss, patience=patience, augmentation=augmentation,
                    crop_group=crop_group if crop_ready(network, train_samples) else None,
                    positive_weight=float(positive_weight), average_epochs=average_epochs, lr_plateau=lr_plateau,
                    stop_smoothing=stop_smoothing)


def _is_count(value: object, least: int = 1) -> bool:
    """Whether ``value`` is an integer (not a bool) of at least ``least``."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= least


def _loss(predicted: torch.Tensor, target: torch.Tensor, kind: str, positive_weight: float,
          log_scale: torch.Tensor | None = None) -> torch.Tensor:
    if kind == "bce":
        return bce(predicted, target, positive_weight)
    if kind == "student_t":
        assert log_scale is not None
        return student_t_nll(predicted - target, log_scale)
    if kind == "mse":
        return ((target - predicted) ** 2).mean()
    if kind == "huber":
        return torch.nn.functional.huber_loss(predicted, target, delta=HUBER_DELTA)
    return 100.0 * ((target - predicted).abs() / target).mean()


def student_t_nll(residual: torch.Tensor, log_scale: torch.Tensor, dof: float = STUDENT_T_DOF) -> torch.Tensor:
    """The mean negative log-likelihood of ``residual`` (cost units) under a Student-t of ``dof``
    degrees of freedom and scale ``exp(log_scale)``, without its constant terms: a residual of a few
    scales weighs about as under the squared error, a far one only logarithmically."""
    return (0.5 * (dof + 1.0) * torch.log1p((residual / log_scale.exp()) ** 2 / dof) + log_scale).mean()


def target_scale(costs: torch.Tensor) -> float:
    """A start for the Student-t's scale: the costs' median absolute deviation as a normal SD
    (× 1.4826), at least 1e-3 of their mean magnitude."""
    spread = 1.4826 * float((costs - costs.median()).abs().median())
    return max(spread, 1e-3 * float(costs.abs().mean()), 1e-6)


def bce(probability: torch.Tensor, label: torch.Tensor, positive_weight: float = 1.0) -> torch.Tensor:
    """Binary cross-entropy of probabilities (a network with ``c_max`` 1) against labels in
    [0, 1] (cell means of 0/1 labels), the positive term ``label · log p`` weighted by
    ``positive_weight``; the probabilities clipped to [1e-6, 1 - 1e-6] so that a confident miss
    stays finite."""
    p = probability.clamp(1e-6, 1.0 - 1e-6)
    if positive_weight == 1.0:
        return torch.nn.functional.binary_cross_entropy(p, label)
    return -(positive_weight * label * torch.log(p) + (1.0 - label) * torch.log1p(-p)).mean()


def _fit(network: TrunkNet, train_samples: SampleSet, val_samples: SampleSet | None, *, epochs: int,
         lr: float, batch_size: int, seed: int, frozen_layers: int, progress: Progress | None,
         weight_decay: float, loss: str, patience: int | None, augmentation: str | None,
         crop_group: int | None, positive_weight: float,
         average_epochs: float | None, lr_plateau: int | None, stop_smoothing: int) -> list[dict]:
    torch.manual_seed(seed)
    shuffle = torch.Generator().manual_seed(seed)
    mirrors = torch.Generator().manual_seed(seed + 1)
    network.freeze_first(frozen_layers)
    x_all, y_train = as_tensor(train_samples), torch.from_numpy(train_samples.costs)
    # the samples' headings, for a network that takes them (None otherwise)
    yaw_all = None if heading_inputs(network, train_samples.yaw) is None else torch.from_numpy(train_samples.yaw)
    has_val = val_samples is not None and len(val_samples) > 0
    if has_val:
        x_val, basis_val = as_tensor(val_samples), heading_inputs(network, val_samples.yaw)
        val_windows = unique_windows(x_val)     # found once, scored every epoch
    trainable = [p for p in network.parameters() if p.requires_grad]
    # the Student-t's log-scale, learned with the network (no weight decay: decay would pull it to scale 1)
    log_scale = torch.nn.Parameter(torch.tensor(math.log(target_scale(y_train)))) if loss == "student_t" else None
    groups = [{"params": trainable}] + ([{"params": [log_scale], "weight_decay": 0.0}] if log_scale is not None else [])
    optimizer = (torch.optim.AdamW(groups, lr=lr, weight_decay=weight_decay) if weight_decay > 0
                 else torch.optim.Adam(groups, lr=lr))
    schedule = (torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, factor=LR_PLATEAU_FACTOR, patience=lr_plateau,
                                                           threshold=0.0)
                if lr_plateau is not None and has_val else None)
    count = len(train_samples)
    # the averaged weights: a decay per step whose time constant is average_epochs epochs of steps
    averaged = None if average_epochs is None else AveragedModel(
        network, multi_avg_fn=get_ema_multi_avg_fn(math.exp(-1.0 / (average_epochs * math.ceil(count / batch_size)))),
        use_buffers=True)
    judged: TrunkNet = network if averaged is None else averaged.module
    history: list[dict] = []
    best_rmse, best_state, since_best = math.inf, None, 0
    smoothing = min(stop_smoothing, epochs)     # a training shorter than the window: the mean of all its epochs
    for epoch in range(1, epochs + 1):
        network.train()
        if crop_group is None:
            order, choice = torch.randperm(count, generator=shuffle), None
        else:
            order, group = epoch_groups(train_samples.runs, crop_group, shuffle)
            choice = group_choice(group, augmentation, mirrors) if augmentation else None
        x_train, yaw_train = (augment_with_yaw(x_all, yaw_all, train_samples.channels, augmentation, mirrors,
                                               choice=choice) if augmentation else (x_all, yaw_all))
        basis = heading_inputs(network, yaw_train)
        if count % batch_size == 1:
            order = order[:-1]       # a batch of one sample has no batch statistics
        total = 0.0
        for start in range(0, order.shape[0], batch_size):
            index = order[start:start + batch_size]
            if crop_group is None:
                costs = network_costs(network, x_train[index], None if basis is None else basis[index])
            else:
                assert isinstance(network, FourierNet) and basis is not None and train_samples.cells is not None
                batch = crop_batch(x_train[index], train_samples.cells[index.numpy()], group[index].numpy(),
                                   None if choice is None else choice[index].numpy(), augmentation)
                costs = crop_costs(network, batch, basis[index])
            batch_loss = _loss(costs, y_train[index], loss, positive_weight, log_scale)
            optimizer.zero_grad(set_to_none=True)
            batch_loss.backward()
            optimizer.step()
            if averaged is not None:
                averaged.update_parameters(network)
            total += float(batch_loss.detach()) * index.shape[0]
        entry = {"epoch": epoch, "epochs": epochs, "loss": total / order.shape[0], "val_loss": None, "val_rmse": None}
        if log_scale is not None:
            entry["scale"] = float(log_scale.detach().exp())
        if has_val:
            predicted = network_predictions(judged, x_val, basis_val, windows=val_windows)
            entry["val_loss"] = (float(bce(torch.from_numpy(predicted), torch.from_numpy(val_samples.costs)))
                                 if loss == "bce" else mape(predicted, val_samples.costs))
            entry["val_rmse"] = rmse(predicted, val_samples.costs)
            if schedule is not None:
                schedule.step(entry["val_rmse"])
        history.append(entry)
        if progress is not None:
            progress(dict(entry))
        if patience is not None and has_val and epoch >= smoothing:
            score = sum(e["val_rmse"] for e in history[-smoothing:]) / smoothing
            if score < best_rmse:
                best_rmse, best_state, since_best = score, copy.deepcopy(judged.state_dict()), 0
            else:
                since_best += 1
                if since_best >= patience:
                    break
    if best_state is None and averaged is not None:
        best_state = averaged.module.state_dict()
    if best_state is not None:
        network.load_state_dict(best_state)
    network.eval()
    return history


def best_epoch(history: Sequence[dict], smoothing: int = 1) -> int | None:
    """The epoch with the lowest validation RMSE (the first of equals) — with ``smoothing`` k, the
    lowest mean over it and the k - 1 epochs before it, from epoch k on (k at most the epochs
    run) — None without validation: the epoch whose weights :func:`fit` restores when it stops early."""
    values = [entry["val_rmse"] for entry in history]
    if not values or any(value is None for value in values):
        return None
    smoothing = min(smoothing, len(values))
    scored = [(sum(values[end - smoothing:end]) / smoothing, history[end - 1]["epoch"])
              for end in range(smoothing, len(values) + 1)]
    return min(scored)[1]


def learning_curve(history: Sequence[dict]) -> dict[str, list]:
    """A fit's history as the card's ``learning_curve``: parallel lists per key."""
    return {key: [entry[key] for entry in history] for key in ("epoch", "loss", "val_loss", "val_rmse")}
