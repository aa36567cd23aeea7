"""What a model card may declare (docs/model.md): its required fields and their types, the
bounds on every number, the architectures it may name (``terrex-cnn-v1``,
``terrex-fourier-v1``, ``terrex-residual-v1`` with its linear block:
``costmodel.model.linear_head``), window frames and heading bins, ensembles and adapters.
Checked before any weight is read (:mod:`costmodel.model.artifact`)."""

from __future__ import annotations

import math
from collections.abc import Callable

from costmodel.core.errors import MapError, ModelError
from costmodel.core.robots import check_frame
from costmodel.core.terrain_map import MAX_RESOLUTION, MIN_RESOLUTION, check_name
from costmodel.io.json_input import parse_json
from costmodel.model.derived import RELIEF, check_derived
from costmodel.model.features import ELEVATION_FEATURES, FEATURES_ID, feature_channels
from costmodel.model.fourier import FOURIER_ID, FOURIER_OUTPUT, FourierArchitecture, FourierNet
from costmodel.model.linear_head import RESIDUAL_ID, RESIDUAL_OUTPUT, LinearHead
from costmodel.model.network import ARCHITECTURE_ID, LAYERS, Architecture, CostNet, TrunkNet, check_window
from costmodel.model.oriented import DEFAULT_HEADINGS, MAX_HEADINGS

CARD_FORMAT = "terrex-model-card"
CARD_FORMAT_VERSION = 1
REQUIRED_FIELDS: dict[str, type | tuple[type, ...]] = {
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
# the architectures a card may name: id → (widths, network, output formula)
ARCHITECTURES: dict[str, tuple[type[Architecture], Callable[..., TrunkNet], str]] = {
    ARCHITECTURE_ID: (Architecture, CostNet, "c_max*tanh(exp(z)/c_max)"),
    FOURIER_ID: (FourierArchitecture, FourierNet, FOURIER_OUTPUT),
    RESIDUAL_ID: (Architecture, CostNet, RESIDUAL_OUTPUT),   # a terrex-cnn-v1 network + its linear block
}
# the architectures whose costmaps have K heading bins from map-frame windows → their model's module
HEADING_AWARE = {FOURIER_ID: "costmodel.model.heading_model", RESIDUAL_ID: "costmodel.model.residual"}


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
    if architecture["id"] == RESIDUAL_ID:
        LinearHead.from_card(card)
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
    if isinstance(widths, FourierArchitecture) and widths.relief_readout and RELIEF not in channels:
        raise ModelError(f"model card architecture relief_readout reads the layer {RELIEF}: its channels must hold it")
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
    if "derived" in norm:
        try:
            check_derived(norm["derived"], channels)
        except ValueError as exc:
            raise ModelError(f"model card {exc}") from None
    adapter_of(card)
    window_geometry(card)
    ensemble_members(card)
    return card


def window_geometry(card: dict) -> tuple[str, int, int]:
    """``(window_frame, window_ahead, headings)`` of a card; cards without them (older ones)
    are map-frame models with one heading bin. A heading-aware model's (:data:`HEADING_AWARE`)
    windows are on the map's grid and its costmaps have ``headings`` bins (default
    :data:`DEFAULT_HEADINGS`). A clear ModelError for values that do not fit."""
    kind = card["architecture"].get("id")
    heading_aware = kind in HEADING_AWARE
    frame, ahead = card.get("window_frame", "map"), card.get("window_ahead", 0)
    headings = card.get("headings", 1 if frame == "map" and not heading_aware else DEFAULT_HEADINGS)
    check_frame(frame, ahead, card["window"])
    if isinstance(headings, bool) or not isinstance(headings, int) or not 1 <= headings <= MAX_HEADINGS:
        raise ModelError(f"model card headings must be an integer in 1..{MAX_HEADINGS}, got {headings!r}")
    if heading_aware and frame != "map":
        raise ModelError(f"a {kind} model sees every heading from map-frame windows: its card's "
                         "window_frame must be 'map'")
    if frame == "map" and headings != 1 and not heading_aware:
        raise ModelError("a map-frame model's costs do not depend on the heading: its card's headings must be 1")
    return frame, ahead, headings


def architecture_of(card: dict) -> Architecture:
    """The widths a card's ``architecture`` declares, as its id's dataclass (bounded:
    ``costmodel.model.network``, ``costmodel.model.fourier``)."""
    widths, _, _ = ARCHITECTURES[card["architecture"]["id"]]
    return widths.from_dict(card["architecture"].get("layers"))


MAX_ENSEMBLE_MEMBERS = 64


def ensemble_members(card: dict) -> int | None:
    """The card's ensemble size (``ensemble.members``, 2..64; ``costmodel.model.ensemble``) or None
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


def adapter_of(card: dict) -> dict | None:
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
