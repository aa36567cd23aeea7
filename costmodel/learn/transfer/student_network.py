"""The student's network: a copy of the teacher's (``terrex-cnn-v1``, the heading-aware
``terrex-fourier-v1``, or a ``terrex-residual-v1`` teacher's ``terrex-cnn-v1`` network: the student's
network is the teacher's kind), with a name-aware 1 × 1 adapter in front when the student
observes other feature channels (thesis §5.3, docs/transfer.md)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import torch

from costmodel.core.errors import TerrexError
from costmodel.learn.training import TrainedModel
from costmodel.model.network import TrunkNet, name_aware_adapter


def teacher_reference(teacher: TrainedModel) -> dict:
    """What a student's card records of its teacher: ``name@version``, weights digest, and
    what the teacher was (robot, cost, channels, window, architecture)."""
    card = teacher.card
    return {"ref": f"{card['name']}@{card['version']}", "name": card["name"], "version": card["version"],
            "weights_sha256": card["weights_sha256"], "robot": card["robot"], "cost_method": card["cost_method"],
            "channels": card["channels"], "window": card["window"], "architecture": card["architecture"]["id"]}


def student_network(teacher: TrainedModel, student_features: Sequence[str], c_max: float | None = None) -> TrunkNet:
    """A copy of the teacher's network (of its type) that takes ``student_features``.

    The body (layers 1-13, batch-norm statistics included) is the teacher's. When the student's
    feature channels are not exactly the ones the teacher's body takes, a 1 × 1 adapter
    ``student → body`` is put in front: the name-aware map ``student → teacher input``
    (identity between equal names, zero elsewhere), composed with the teacher's own adapter
    when the teacher had one (two 1 × 1 convolutions are one), so the student starts from
    exactly the teacher's function on the channels they share. ``c_max``: the output ceiling
    (Eq. 9) of the student's costs, when it differs from the teacher's.
    """
    if teacher.members > 1:
        raise TerrexError(f"teacher {teacher.name!r} is an ensemble of {teacher.members}; transfer from one "
                          "network (train the teacher without --ensemble)")
    source = teacher.network
    kind = type(source)
    body_features = list(source.features)
    student_features = list(student_features)
    architecture = source.architecture if c_max is None else replace(source.architecture, c_max=c_max)
    if student_features == body_features and source.adapter is None:
        network = kind(body_features, architecture)
        network.load_state_dict(source.state_dict())
        return network
    network = kind(body_features, architecture, adapter_from=student_features)
    network.body.load_state_dict(source.body.state_dict())
    names = name_aware_adapter(student_features, source.input_channels)
    with torch.no_grad():
        weight = names.weight[:, :, 0, 0]                                # [teacher in, student]
        bias = names.bias.clone()
        if source.adapter is not None:
            outer = source.adapter.weight[:, :, 0, 0]                    # [body, teacher in]
            weight, bias = outer @ weight, outer @ bias + source.adapter.bias
        network.adapter.weight.copy_(weight[:, :, None, None])
        network.adapter.bias.copy_(bias)
    return network
