"""Model artifacts: ``MODEL_DIR/model.safetensors`` (weights) + ``MODEL_DIR/card.json`` (card).

Uploaded models are data, never code: weights are read with safetensors only (a pickle, or
anything else, is refused), and the card names an architecture that ships with Terrex
(``terrex-cnn-v1``). Loading validates the card's fields, rebuilds the network the card
describes and requires the weights to hold exactly its tensors (names, shapes, dtypes, finite
values) and to match the card's ``weights_sha256``. docs/model.md documents every field.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors

from costmodel.errors import ModelError
from costmodel.features import FEATURES_ID, feature_channels, normalisation
from costmodel.network import ARCHITECTURE_ID, Architecture, CostNet, check_window
from costmodel.oriented import DEFAULT_HEADINGS, MAX_HEADINGS
from costmodel.robots import check_frame

CARD_FORMAT = "terrex-model-card"
CARD_FORMAT_VERSION = 1
WEIGHTS_FILE = "model.safetensors"
CARD_FILE = "card.json"
REQUIRED_FIELDS = {
    "format": str, "format_version": int, "name": str, "version": int, "architecture": dict,
    "robot": str, "channels": list, "window": int, "resolution": (int, float), "normalisation": dict,
    "max_unknown_fraction": (int, float), "cost_method": str, "lineage": (dict, type(None)),
    "datasets": list, "metrics": dict, "learning_curve": dict, "frameworks": dict, "weights_sha256": str,
}


def weights_bytes(network: CostNet) -> bytes:
    """The network's state as safetensors bytes (deterministic for equal weights)."""
    return save_safetensors({name: tensor.detach().cpu().contiguous() for name, tensor in network.state_dict().items()})


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def validate_card(card: object) -> dict:
    """Check the card's fields and their types; returns it. A clear ModelError otherwise."""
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
    if architecture.get("id") != ARCHITECTURE_ID:
        raise ModelError(f"unknown architecture id {architecture.get('id')!r} (this Terrex knows {ARCHITECTURE_ID!r})")
    Architecture.from_dict(architecture.get("layers"))
    channels = card["channels"]
    if not channels or not all(isinstance(name, str) for name in channels):
        raise ModelError("model card channels must be a non-empty list of layer names")
    check_window(card["window"])
    if not (math.isfinite(card["resolution"]) and card["resolution"] > 0):
        raise ModelError(f"model card resolution must be a positive number of metres, got {card['resolution']}")
    if not 0.0 <= card["max_unknown_fraction"] <= 1.0:
        raise ModelError("model card max_unknown_fraction must be in [0, 1]")
    norm = card["normalisation"]
    if norm.get("features") != FEATURES_ID:
        raise ModelError(f"unknown feature definition {norm.get('features')!r} (this Terrex knows {FEATURES_ID!r})")
    if norm.get("feature_channels") != feature_channels(channels):
        raise ModelError("model card normalisation.feature_channels do not follow from its channels")
    scales = norm.get("scales")
    if (not isinstance(scales, dict) or set(scales) != {name for name in channels if name != "elevation"}
            or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in scales.values())):
        raise ModelError("model card normalisation.scales must give one finite scale per non-elevation channel")
    _adapter(card)
    window_geometry(card)
    _ensemble_members(card)
    return card


def window_geometry(card: dict) -> tuple[str, int, int]:
    """``(window_frame, window_ahead, headings)`` of a card; cards without them (older ones)
    are map-frame models with one heading bin. A clear ModelError for values that do not fit."""
    frame, ahead = card.get("window_frame", "map"), card.get("window_ahead", 0)
    headings = card.get("headings", 1 if frame == "map" else DEFAULT_HEADINGS)
    check_frame(frame, ahead, card["window"])
    if isinstance(headings, bool) or not isinstance(headings, int) or not 1 <= headings <= MAX_HEADINGS:
        raise ModelError(f"model card headings must be an integer in 1..{MAX_HEADINGS}, got {headings!r}")
    if frame == "map" and headings != 1:
        raise ModelError("a map-frame model's costs do not depend on the heading: its card's headings must be 1")
    return frame, ahead, headings


MAX_ENSEMBLE_MEMBERS = 64


def _ensemble_members(card: dict) -> int | None:
    """The card's ensemble size (``ensemble.members``, 2..64; ``costmodel.ensemble``) or None
    for a single model."""
    ensemble = card.get("ensemble")
    if ensemble is None:
        return None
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
    adapter = lineage["adapter"]
    if adapter is None:
        return None
    if (not isinstance(adapter, dict) or not isinstance(adapter.get("from"), list)
            or not isinstance(adapter.get("to"), list) or not adapter["to"]):
        raise ModelError("model card lineage.adapter must be null or {\"from\": [...], \"to\": [...]}")
    if adapter["from"] != feature_channels(card["channels"]):
        raise ModelError("model card adapter input channels do not match the card's feature channels")
    return adapter


def build_network(card: dict) -> CostNet:
    """The (untrained) network a validated card describes (an ensemble of such networks when
    the card has ``ensemble``)."""
    architecture = Architecture.from_dict(card["architecture"]["layers"])
    adapter = _adapter(card)
    members = _ensemble_members(card)

    def single() -> CostNet:
        if adapter is None:
            return CostNet(feature_channels(card["channels"]), architecture)
        return CostNet(adapter["to"], architecture, adapter_from=adapter["from"])

    if members is not None:
        from costmodel.ensemble import EnsembleNet

        return EnsembleNet([single() for _ in range(members)])
    return single()


def network_from_bytes(weights: bytes, card: object) -> tuple[CostNet, dict]:
    """Validate ``card`` and ``weights`` (safetensors bytes) against each other; the loaded
    network in inference mode and the card. Anything that does not match is a ModelError."""
    card = validate_card(card)
    try:
        tensors = load_safetensors(bytes(weights))
    except (SafetensorError, ValueError, RuntimeError):
        raise ModelError("model weights are not a safetensors file (pickled or other formats are refused)") from None
    if sha256(weights) != card["weights_sha256"]:
        raise ModelError("model weights do not match the card's weights_sha256 (tampered or mismatched files)")
    network = build_network(card)
    expected = network.state_dict()
    if set(tensors) != set(expected):
        missing = sorted(set(expected) - set(tensors))
        extra = sorted(set(tensors) - set(expected))
        raise ModelError(f"model weights do not fit the card's architecture (missing {missing}, unexpected {extra})")
    for name, tensor in tensors.items():
        want = expected[name]
        if tensor.shape != want.shape or tensor.dtype != want.dtype:
            raise ModelError(f"model tensor {name!r} is {tensor.dtype} {tuple(tensor.shape)}, "
                             f"the card's architecture needs {want.dtype} {tuple(want.shape)}")
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise ModelError(f"model tensor {name!r} holds non-finite values")
    network.load_state_dict(tensors, strict=True)
    return network.eval(), card


def read_artifact(directory: str | os.PathLike) -> tuple[CostNet, dict]:
    """Load and validate ``directory/model.safetensors`` + ``directory/card.json``."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ModelError(f"{directory}: not a model directory (expected {WEIGHTS_FILE} and {CARD_FILE} in it)")
    for name in (WEIGHTS_FILE, CARD_FILE):
        if not (directory / name).is_file():
            raise ModelError(f"{directory}: missing {name}")
    try:
        card = json.loads((directory / CARD_FILE).read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"{directory / CARD_FILE}: not valid JSON ({exc})") from None
    return network_from_bytes((directory / WEIGHTS_FILE).read_bytes(), card)


def write_artifact(directory: str | os.PathLike, network: CostNet, card: dict) -> tuple[Path, dict]:
    """Write weights and card (with the weights' sha256 filled in) atomically; returns the
    directory and the card as written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    weights = weights_bytes(network)
    card = dict(card, weights_sha256=sha256(weights))
    validate_card(card)
    _write_atomically(directory / WEIGHTS_FILE, weights)
    _write_atomically(directory / CARD_FILE, (json.dumps(card, indent=2) + "\n").encode("utf-8"))
    return directory, card


def _write_atomically(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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


def make_card(network: CostNet, *, name: str, robot: str, channels: list[str], window: int,
              resolution: float, cost_method: str, max_unknown_fraction: float,
              scales: dict[str, float] | None = None, lineage: dict | None = None, datasets: list[dict] | None = None,
              metrics: dict | None = None, learning_curve: dict | None = None,
              training: dict | None = None, version: int = 1, window_frame: str = "map",
              window_ahead: int = 0, headings: int | None = None) -> dict:
    """A complete, validated card for ``network`` (its weights' sha256 included).

    ``window_frame`` ``"map"`` or ``"robot"``, ``window_ahead`` (cells), ``headings`` K of its
    oriented costmaps (default: 1 for a map-frame model, :data:`DEFAULT_HEADINGS` otherwise).

    ``lineage`` is None for a directly trained model; a transferred one gives
    ``{"teacher": {...}, "adapter": {"from": [...], "to": [...]} or None, "frozen_layers": l}``
    (further keys are kept). ``scales``: colour scales of the features (default: the fixed
    ones of ``costmodel.features``)."""
    norm = normalisation(channels)
    if scales is not None:
        norm["scales"] = {name: float(scales[name]) for name in norm["scales"]}
    card = {
        "format": CARD_FORMAT,
        "format_version": CARD_FORMAT_VERSION,
        "name": name,
        "version": version,
        "architecture": {"id": ARCHITECTURE_ID, "layers": network.architecture.to_dict(), "output": "c_max*tanh(exp(z)/c_max)"},
        "robot": robot,
        "channels": list(channels),
        "window": window,
        "window_frame": window_frame,
        "window_ahead": window_ahead,
        "headings": headings if headings is not None else (1 if window_frame == "map" else DEFAULT_HEADINGS),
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


def make_card_like(network: CostNet, card: dict) -> dict:
    """``card`` (a complete card of another network) for ``network``: its weights' sha256
    filled in, validated."""
    return validate_card({**card, "weights_sha256": sha256(weights_bytes(network))})
