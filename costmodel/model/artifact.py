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
import math
import os
import struct
from collections.abc import Callable
from pathlib import Path
from typing import cast

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from costmodel.io.atomic import write_atomically
from costmodel.core.errors import MapError, ModelError
from costmodel.model.features import ELEVATION_FEATURES, FEATURES_ID, feature_channels, normalisation
from costmodel.io.json_input import parse_json
from costmodel.model.fourier import FOURIER_ID, FOURIER_OUTPUT, FourierArchitecture, FourierNet
from costmodel.model.network import ARCHITECTURE_ID, LAYERS, Architecture, CostNet, TrunkNet, check_window
from costmodel.model.oriented import DEFAULT_HEADINGS, MAX_HEADINGS
from costmodel.core.robots import check_frame
from costmodel.core.terrain_map import MAX_RESOLUTION, MIN_RESOLUTION, check_name
from costmodel.io.model_files import CARD_FILE, WEIGHTS_FILE

CARD_FORMAT = "terrex-model-card"
CARD_FORMAT_VERSION = 1
REQUIRED_FIELDS = {
    "format": str, "format_version": int, "name": str, "version": int, "architecture": dict,
    "robot": str, "channels": list, "window": int, "resolution": (int, float), "normalisation": dict,
    "max_unknown_fraction": (int, float), "cost_method": str, "lineage": (dict, type(None)),
    "datasets": list, "metrics": dict, "learning_curve": dict, "frameworks": dict, "weights_sha256": str,
}
# Bounds on what a card may declare (docs/model.md); the network's are in costmodel.model.network.
MAX_CARD_BYTES = 8 * 1024 * 1024
MAX_CHANNELS = 32
MAX_FEATURES = len(ELEVATION_FEATURES) * MAX_CHANNELS   # an adapter's output channels
MAX_SCALE = 1e6
MAX_VERSION = 2**31 - 1
MAX_HEADER_BYTES = 1024 * 1024   # a safetensors header of this network holds ~20 entries (~2 KB)
# the architectures a card may name: id → (widths, network, output formula)
ARCHITECTURES: dict[str, tuple[type[Architecture], Callable[..., TrunkNet], str]] = {
    ARCHITECTURE_ID: (Architecture, CostNet, "c_max*tanh(exp(z)/c_max)"),
    FOURIER_ID: (FourierArchitecture, FourierNet, FOURIER_OUTPUT),
}
SAFETENSORS_DTYPES = {torch.float32: "F32", torch.float64: "F64", torch.float16: "F16", torch.bfloat16: "BF16",
                      torch.int64: "I64", torch.int32: "I32"}


def weights_bytes(network: torch.nn.Module) -> bytes:
    """The network's state as safetensors bytes (deterministic for equal weights)."""
    return save_safetensors({name: tensor.detach().cpu().contiguous() for name, tensor in network.state_dict().items()})


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def parse_card(data: bytes | str, what: str = "model card") -> dict:
    """A model card from JSON text (at most :data:`MAX_CARD_BYTES`, nesting bounded by
    ``costmodel.io.json_input``), not yet validated; a ModelError naming ``what`` otherwise."""
    if len(data) > MAX_CARD_BYTES:
        raise ModelError(f"{what}: {len(data)} bytes, more than a card may have ({MAX_CARD_BYTES})")
    card = parse_json(data, what, error=ModelError)
    if not isinstance(card, dict):
        raise ModelError(f"{what}: must be a JSON object")
    return card


def _number(card: dict, key: str, low: float, high: float) -> None:
    value = card[key]
    if not low <= value <= high:  # also NaN
        raise ModelError(f"model card {key} must be in [{low:g}, {high:g}], got {value!r}")


def validate_card(card: object) -> dict:
    """Check the card's fields, their types and bounds; returns it. A clear ModelError otherwise."""
    if not isinstance(card, dict):
        raise ModelError("model card must be a JSON object")
    for key, kind in REQUIRED_FIELDS.items():
        if key not in card:
            raise ModelError(f"model card lacks field {key!r}")
        value = card[key]
        if isinstance(value, bool) or not isinstance(value, kind):
            raise ModelError(f"model card field {key!r} has the wrong type ({type(value).__name__})")
    if card["format"] != CARD_FORMAT or card["format_version"] != CARD_FORMAT_VERSION:
        raise ModelError(f"not a Terrex model card (format {card['format']!r} version {card['format_version']!r}; "
                         f"expected {CARD_FORMAT!r} version {CARD_FORMAT_VERSION})")
    architecture = card["architecture"]
    if architecture.get("id") not in ARCHITECTURES:
        raise ModelError(f"unknown architecture id {architecture.get('id')!r} "
                         f"(this Terrex knows {', '.join(map(repr, ARCHITECTURES))})")
    widths = architecture_of(card)
    channels = card["channels"]
    if not channels or not all(isinstance(name, str) for name in channels):
        raise ModelError("model card channels must be a non-empty list of layer names")
    if len(channels) > MAX_CHANNELS:
        raise ModelError(f"model card declares {len(channels)} channels, at most {MAX_CHANNELS} are supported")
    try:
        for name in channels:
            check_name(name, "model card channel")
    except MapError as exc:
        raise ModelError(str(exc)) from None
    _number(card, "version", 1, MAX_VERSION)
    check_window(card["window"])
    if isinstance(widths, FourierArchitecture) and card["window"] < widths.min_window():
        raise ModelError(f"model card window {card['window']} is too narrow for a readout reach of {widths.reach} "
                         f"cells (at least {widths.min_window()} cells)")
    _number(card, "resolution", MIN_RESOLUTION, MAX_RESOLUTION)
    _number(card, "max_unknown_fraction", 0.0, 1.0)
    norm = card["normalisation"]
    if norm.get("features") != FEATURES_ID:
        raise ModelError(f"unknown feature definition {norm.get('features')!r} (this Terrex knows {FEATURES_ID!r})")
    if norm.get("feature_channels") != feature_channels(channels):
        raise ModelError("model card normalisation.feature_channels do not follow from its channels")
    scales = norm.get("scales")
    if (not isinstance(scales, dict) or set(scales) != {name for name in channels if name != "elevation"}
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) <= MAX_SCALE
                       for v in scales.values())):
        raise ModelError(f"model card normalisation.scales must give one scale within ±{MAX_SCALE:g} per "
                         f"non-elevation channel")
    _adapter(card)
    window_geometry(card)
    _ensemble_members(card)
    return card


def window_geometry(card: dict) -> tuple[str, int, int]:
    """``(window_frame, window_ahead, headings)`` of a card; cards without them (older ones)
    are map-frame models with one heading bin. A ``terrex-fourier-v1`` model's windows are on
    the map's grid and its costmaps have ``headings`` bins (default :data:`DEFAULT_HEADINGS`).
    A clear ModelError for values that do not fit."""
    fourier = card["architecture"].get("id") == FOURIER_ID
    frame, ahead = card.get("window_frame", "map"), card.get("window_ahead", 0)
    headings = card.get("headings", 1 if frame == "map" and not fourier else DEFAULT_HEADINGS)
    check_frame(frame, ahead, card["window"])
    if isinstance(headings, bool) or not isinstance(headings, int) or not 1 <= headings <= MAX_HEADINGS:
        raise ModelError(f"model card headings must be an integer in 1..{MAX_HEADINGS}, got {headings!r}")
    if fourier and frame != "map":
        raise ModelError(f"a {FOURIER_ID} model sees every heading from map-frame windows: its card's "
                         "window_frame must be 'map'")
    if frame == "map" and headings != 1 and not fourier:
        raise ModelError("a map-frame model's costs do not depend on the heading: its card's headings must be 1")
    return frame, ahead, headings


def architecture_of(card: dict) -> Architecture:
    """The widths a card's ``architecture`` declares, as its id's dataclass (bounded:
    ``costmodel.model.network``, ``costmodel.model.fourier``)."""
    widths, _, _ = ARCHITECTURES[card["architecture"]["id"]]
    return widths.from_dict(card["architecture"].get("layers"))


MAX_ENSEMBLE_MEMBERS = 64


def _ensemble_members(card: dict) -> int | None:
    """The card's ensemble size (``ensemble.members``, 2..64; ``costmodel.model.ensemble``) or None
    for a single model."""
    ensemble = card.get("ensemble")
    if ensemble is None:
        return None
    if card["architecture"]["id"] != ARCHITECTURE_ID:
        raise ModelError(f"model card ensemble: ensembles of {card['architecture']['id']} networks are not "
                         "supported yet")
    members = ensemble.get("members") if isinstance(ensemble, dict) else None
    if isinstance(members, bool) or not isinstance(members, int) or not 2 <= members <= MAX_ENSEMBLE_MEMBERS:
        raise ModelError(f"model card ensemble.members must be an integer in 2..{MAX_ENSEMBLE_MEMBERS}")
    floor = ensemble.get("sigma_floor")
    if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not math.isfinite(floor) or floor < 0:
        raise ModelError("model card ensemble.sigma_floor must be a finite number of at least 0")
    return members


def _adapter(card: dict) -> dict | None:
    """The card's adapter ``{"from": [...], "to": [...]}`` (feature channels) or None."""
    lineage = card["lineage"]
    if lineage is None:
        return None
    for key in ("teacher", "adapter", "frozen_layers"):
        if key not in lineage:
            raise ModelError(f"model card lineage lacks field {key!r}")
    frozen = lineage["frozen_layers"]
    if isinstance(frozen, bool) or not isinstance(frozen, int) or not 0 <= frozen <= LAYERS:
        raise ModelError(f"model card lineage.frozen_layers must be an integer in 0..{LAYERS}, got {frozen!r}")
    adapter = lineage["adapter"]
    if adapter is None:
        return None
    if (not isinstance(adapter, dict) or not isinstance(adapter.get("from"), list)
            or not isinstance(adapter.get("to"), list) or not adapter["to"]):
        raise ModelError("model card lineage.adapter must be null or {\"from\": [...], \"to\": [...]}")
    if adapter["from"] != feature_channels(card["channels"]):
        raise ModelError("model card adapter input channels do not match the card's feature channels")
    if len(adapter["to"]) > MAX_FEATURES or not all(isinstance(name, str) for name in adapter["to"]):
        raise ModelError(f"model card lineage.adapter.to must be a list of at most {MAX_FEATURES} feature channel names")
    return adapter


def build_network(card: dict, device: str | torch.device = "cpu") -> torch.nn.Module:
    """The (untrained) network a validated card describes (an ensemble of such networks when
    the card has ``ensemble``); on ``device="meta"`` shapes only, nothing allocated."""
    architecture = architecture_of(card)
    network_type = ARCHITECTURES[card["architecture"]["id"]][1]
    adapter = _adapter(card)
    members = _ensemble_members(card)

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
                         + (" (a heading-aware model: load it with costmodel.model.heading_model)"
                            if card["architecture"]["id"] == FOURIER_ID else ""))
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
    norm = normalisation(channels)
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
