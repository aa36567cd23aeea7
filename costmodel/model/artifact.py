"""Model artifacts: ``MODEL_DIR/model.safetensors`` (weights) + ``MODEL_DIR/card.json`` (card).

Uploaded models are data, never code: weights are read with safetensors only (a pickle, or
anything else, is refused), and the card names an architecture that ships with Terrex
(``terrex-cnn-v1``). Loading parses the card with a depth bound, validates its fields and
their bounds (widths, channels, window, every number: docs/model.md), compares the tensor
names, shapes and dtypes in the safetensors header with the network the card describes
(built on torch's ``meta`` device: nothing allocated) and the weights with the card's
``weights_sha256``, and only then builds the network and reads the tensors (finite values
required). docs/model.md documents every field.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from pathlib import Path
from typing import cast

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from costmodel.io.atomic import write_atomically
from costmodel.core.errors import ModelError
from costmodel.model.derived import derived_of
from costmodel.model.features import feature_channels, normalisation
from costmodel.io.json_input import parse_json
from costmodel.model.network import ARCHITECTURE_ID, CostNet, TrunkNet
from costmodel.model.oriented import DEFAULT_HEADINGS
from costmodel.io.model_files import CARD_FILE, WEIGHTS_FILE
from costmodel.model.card_checks import (ARCHITECTURES, CARD_FORMAT, CARD_FORMAT_VERSION, HEADING_AWARE, MAX_CARD_BYTES,
                                         adapter_of, architecture_of, ensemble_members, parse_card, validate_card)

MAX_HEADER_BYTES = 1024 * 1024   # a safetensors header of this network holds ~20 entries (~2 KB)
SAFETENSORS_DTYPES = {torch.float32: "F32", torch.float64: "F64", torch.float16: "F16", torch.bfloat16: "BF16",
                      torch.int64: "I64", torch.int32: "I32"}


def weights_bytes(network: torch.nn.Module) -> bytes:
    """The network's state as safetensors bytes (deterministic for equal weights)."""
    return save_safetensors({name: tensor.detach().cpu().contiguous() for name, tensor in network.state_dict().items()})


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def build_network(card: dict, device: str | torch.device = "cpu") -> torch.nn.Module:
    """The (untrained) network a validated card describes (an ensemble of such networks when
    the card has ``ensemble``); on ``device="meta"`` shapes only, nothing allocated."""
    architecture = architecture_of(card)
    network_type = ARCHITECTURES[card["architecture"]["id"]][1]
    adapter = adapter_of(card)
    members = ensemble_members(card)

    def single() -> TrunkNet:
        if adapter is None:
            return network_type(feature_channels(card["channels"]), architecture)
        return network_type(adapter["to"], architecture, adapter_from=adapter["from"])

    if members is not None:
        from costmodel.model.ensemble import EnsembleNet

        with torch.device(device):
            return EnsembleNet([single() for _ in range(members)])
    with torch.device(device):
        return single()


def safetensors_header(weights: bytes) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Name → (safetensors dtype, shape) of each tensor in safetensors bytes ``weights``,
    read from the header alone; a ModelError when it is not a safetensors header."""
    refused = "model weights are not a safetensors file (pickled or other formats are refused)"
    if len(weights) < 8:
        raise ModelError(refused)
    (size,) = struct.unpack("<Q", weights[:8])
    if not 2 <= size <= min(len(weights) - 8, MAX_HEADER_BYTES):
        raise ModelError(refused)
    try:
        header = parse_json(bytes(weights[8:8 + size]), "safetensors header", error=ModelError)
    except ModelError:
        raise ModelError(refused) from None
    if not isinstance(header, dict):
        raise ModelError(refused)
    tensors = {}
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if (not isinstance(shape, list) or not all(isinstance(n, int) and not isinstance(n, bool) for n in shape)
                or not isinstance(entry.get("dtype"), str)):
            raise ModelError(refused)
        tensors[name] = (entry["dtype"], tuple(shape))
    return tensors


def _check_tensors(declared: dict[str, tuple[str, tuple[int, ...]]], network: torch.nn.Module) -> None:
    """The declared tensors must be exactly ``network``'s (names, dtypes, shapes)."""
    expected = {name: (SAFETENSORS_DTYPES.get(t.dtype, str(t.dtype)), tuple(t.shape))
                for name, t in network.state_dict().items()}
    if set(declared) != set(expected):
        missing = sorted(set(expected) - set(declared))
        extra = sorted(set(declared) - set(expected))
        raise ModelError(f"model weights do not fit the card's architecture (missing {missing}, unexpected {extra})")
    for name, (dtype, shape) in declared.items():
        if (dtype, shape) != expected[name]:
            raise ModelError(f"model tensor {name!r} is {dtype} {shape}, the card's architecture needs "
                             f"{expected[name][0]} {expected[name][1]}")


def network_from_bytes(weights: bytes, card: object) -> tuple[CostNet, dict]:
    """:func:`load_network` of a ``terrex-cnn-v1`` card (what ``CostModel`` scores)."""
    network, card = load_network(weights, card, (ARCHITECTURE_ID,))
    return cast(CostNet, network), card


def load_network(weights: bytes, card: object, architectures: tuple[str, ...]) -> tuple[torch.nn.Module, dict]:
    """Validate ``card`` and ``weights`` (safetensors bytes) against each other; the loaded
    network in inference mode and the card. Anything that does not match is a ModelError, so
    is a card of an architecture not in ``architectures`` (the caller's: ``CostModel`` scores
    ``terrex-cnn-v1``, ``costmodel.model.heading_model`` ``terrex-fourier-v1``).

    Nothing of the size the card or the weights declare is allocated before both are
    checked: the card's bounds, the header's tensor shapes against the card's network
    (built on the meta device), the sha256."""
    card = validate_card(card)
    if card["architecture"]["id"] not in architectures:
        raise ModelError(f"model card architecture {card['architecture']['id']!r} is not "
                         f"{' or '.join(map(repr, architectures))}"
                         + (f" (a heading-aware model: load it with costmodel.load_model or "
                            f"{HEADING_AWARE[card['architecture']['id']]})"
                            if card["architecture"]["id"] in HEADING_AWARE else ""))
    declared = safetensors_header(weights)
    if sha256(weights) != card["weights_sha256"]:
        raise ModelError("model weights do not match the card's weights_sha256 (tampered or mismatched files)")
    _check_tensors(declared, build_network(card, device="meta"))
    try:
        tensors = load_safetensors(bytes(weights))
    except (SafetensorError, ValueError, RuntimeError):
        raise ModelError("model weights are not a safetensors file (pickled or other formats are refused)") from None
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise ModelError(f"model tensor {name!r} holds non-finite values")
    network = build_network(card)
    network.load_state_dict(tensors, strict=True)
    return network.eval(), card


def read_artifact(directory: str | os.PathLike) -> tuple[CostNet, dict]:
    """Load and validate ``directory/model.safetensors`` + ``directory/card.json`` of a
    ``terrex-cnn-v1`` model."""
    network, card = read_network(directory, (ARCHITECTURE_ID,))
    return cast(CostNet, network), card


def read_network(directory: str | os.PathLike, architectures: tuple[str, ...]) -> tuple[torch.nn.Module, dict]:
    """Load and validate ``directory/model.safetensors`` + ``directory/card.json`` (a card of one
    of ``architectures``, as :func:`load_network`)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ModelError(f"{directory}: not a model directory (expected {WEIGHTS_FILE} and {CARD_FILE} in it)")
    for name in (WEIGHTS_FILE, CARD_FILE):
        if not (directory / name).is_file():
            raise ModelError(f"{directory}: missing {name}")
    card_path = directory / CARD_FILE
    if card_path.stat().st_size > MAX_CARD_BYTES:
        raise ModelError(f"{card_path}: {card_path.stat().st_size} bytes, more than a card may have ({MAX_CARD_BYTES})")
    card = parse_card(card_path.read_bytes(), str(card_path))
    return load_network((directory / WEIGHTS_FILE).read_bytes(), card, architectures)


def write_artifact(directory: str | os.PathLike, network: TrunkNet, card: dict) -> tuple[Path, dict]:
    """Write weights and card (with the weights' sha256 filled in) atomically; returns the
    directory and the card as written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    weights = weights_bytes(network)
    card = dict(card, weights_sha256=sha256(weights))
    validate_card(card)
    write_atomically(directory / WEIGHTS_FILE, lambda tmp: tmp.write_bytes(weights))
    text = json.dumps(card, indent=2) + "\n"
    write_atomically(directory / CARD_FILE, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return directory, card


def frameworks() -> dict[str, str]:
    """Versions of the software that produced an artifact."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    import numpy
    import safetensors

    try:
        terrex = version("terrex")
    except PackageNotFoundError:
        terrex = "unknown"
    return {"terrex": terrex, "python": platform.python_version(), "torch": torch.__version__,
            "numpy": numpy.__version__, "safetensors": safetensors.__version__}


def make_card(network: TrunkNet, *, name: str, robot: str, channels: list[str], window: int,
              resolution: float, cost_method: str, max_unknown_fraction: float,
              scales: dict[str, float] | None = None, lineage: dict | None = None, datasets: list[dict] | None = None,
              metrics: dict | None = None, learning_curve: dict | None = None,
              training: dict | None = None, version: int = 1, window_frame: str = "map",
              window_ahead: int = 0, headings: int | None = None) -> dict:
    """A complete, validated card for ``network`` (its weights' sha256 included; its
    architecture id from its type: ``terrex-cnn-v1`` or ``terrex-fourier-v1``).

    ``window_frame`` ``"map"`` or ``"robot"``, ``window_ahead`` (cells), ``headings`` K of its
    oriented costmaps (default: 1 for a map-frame ``terrex-cnn-v1`` model,
    :data:`DEFAULT_HEADINGS` otherwise).

    ``lineage`` is None for a directly trained model; a transferred one gives
    ``{"teacher": {...}, "adapter": {"from": [...], "to": [...]} or None, "frozen_layers": l}``
    (further keys are kept). ``scales``: colour scales of the features (default: the fixed
    ones of ``costmodel.model.features``)."""
    architecture_id = next(key for key, (_, kind, _) in ARCHITECTURES.items() if type(network) is kind)
    if headings is None:
        headings = 1 if window_frame == "map" and architecture_id == ARCHITECTURE_ID else DEFAULT_HEADINGS
    norm = normalisation(channels, derived_of(channels))
    if scales is not None:
        norm["scales"] = {name: float(scales[name]) for name in norm["scales"]}
    card = {
        "format": CARD_FORMAT,
        "format_version": CARD_FORMAT_VERSION,
        "name": name,
        "version": version,
        "architecture": {"id": architecture_id, "layers": network.architecture.to_dict(),
                         "output": ARCHITECTURES[architecture_id][2]},
        "robot": robot,
        "channels": list(channels),
        "window": window,
        "window_frame": window_frame,
        "window_ahead": window_ahead,
        "headings": headings,
        "resolution": float(resolution),
        "normalisation": norm,
        "max_unknown_fraction": float(max_unknown_fraction),
        "cost_method": cost_method,
        "lineage": lineage,
        "training": training or {},
        "datasets": datasets or [],
        "metrics": metrics or {},
        "learning_curve": learning_curve or {},
        "frameworks": frameworks(),
        "weights_sha256": sha256(weights_bytes(network)),
    }
    return validate_card(card)


def make_card_like(network: torch.nn.Module, card: dict) -> dict:
    """``card`` (a complete card of another network) for ``network``: its weights' sha256
    filled in, validated."""
    return validate_card({**card, "weights_sha256": sha256(weights_bytes(network))})
