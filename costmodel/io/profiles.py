"""Custom robot profiles: validation, the profiles folder, and the profile in a model card.

A profile is what :class:`costmodel.core.robots.RobotProfile` holds, as JSON (the body of the
service's ``PUT /v1/robots/{name}``, less ``default_model``)::

    {"kind": "wheeled", "window": 8, "channels": ["elevation"], "cost_methods": ["velocity", "slope"],
     "default_cost": "velocity", "footprint": [0.6, 0.45], "mass": 20.0, "resolution": 0.075,
     "window_frame": "robot", "window_ahead": "0.3m", "mirror_symmetric": true}

``window`` and ``window_ahead`` may be cells or ``"<metres>m"``; ``window_m`` and
``window_ahead_m`` (metres, as :meth:`RobotProfile.to_dict` writes them) are accepted too
and must agree with them.

The CLI keeps one file per robot, ``NAME.json``, in a profiles folder (``--profiles DIR``,
default :func:`default_profiles_dir`); :func:`find_robot` gives a robot's profile, which
training and transfer take as a value (``robot=profile``); :func:`with_profile` records it in
a model's card (``robot_profile``).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from costmodel.io.atomic import write_atomically
from costmodel.core.errors import TerrexError
from costmodel.core.robots import DEFAULT_RESOLUTION, MIN_WINDOW, ROBOTS, RobotProfile
from costmodel.core.run import COST_METHODS

# robot names: what the service's routes accept (app.refs.NAME_PATTERN), and safe as file names
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}"
LAYER_PATTERN = r"[A-Za-z_][A-Za-z0-9_.-]{0,63}"
FIELDS = ("kind", "window", "window_m", "channels", "cost_methods", "default_cost", "footprint", "mass",
          "resolution", "mirror_symmetric", "window_frame", "window_ahead", "window_ahead_m")
_WHOLE = 1e-6      # a window in metres must be this close to a whole number of cells


class ProfileError(TerrexError):
    """A robot profile that is malformed or does not fit together."""


def default_profiles_dir() -> Path:
    """``$XDG_CONFIG_HOME/terrex/robots`` (``~/.config/terrex/robots`` without it)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "terrex" / "robots"


def check_name(name: str) -> str:
    """``name`` when it is a valid robot name; a ProfileError otherwise."""
    if not isinstance(name, str) or not re.fullmatch(NAME_PATTERN, name):
        raise ProfileError(f"robot name {name!r} must be 1-64 letters, digits, '_', '.' or '-', "
                           f"starting with a letter or digit")
    return name


def window_cells(window: int | float | str, resolution: float, field: str = "window") -> int:
    """A length given in cells (an integer, or ``"16"``) or metres (``"1.2m"``) as cells of
    ``resolution`` m; metres must make a whole number of cells. ``field`` names it in errors."""
    text = str(window).strip()
    try:
        if text.endswith("m"):
            return _metres_to_cells(float(text[:-1]), resolution, field)
        value = float(text)
    except ValueError:
        raise ProfileError(f"{field} must be a number of cells (e.g. 8) or of metres (e.g. 0.6m), "
                           f"got {window!r}") from None
    if not value.is_integer():
        raise ProfileError(f"{field}: {value:g} cells is not a whole number of cells")
    return int(value)


def _metres_to_cells(metres: float, resolution: float, field: str) -> int:
    cells = metres / resolution
    if not (math.isfinite(cells) and abs(cells - round(cells)) <= _WHOLE * max(1.0, cells)):
        raise ProfileError(f"{field}: {metres:g} m is {cells:.4g} cells of {resolution:g} m, not a whole "
                           f"number of cells; give it in cells or a multiple of the resolution")
    return int(round(cells))


def _cells_field(data: Mapping[str, Any], field: str, resolution: float) -> int | None:
    """``field`` (cells or ``"<m>m"``) and/or ``field_m`` (metres) as cells; None when neither
    is given; a ProfileError when both are and disagree."""
    cells = None if data.get(field) is None else window_cells(data[field], resolution, field)
    if data.get(f"{field}_m") is not None:
        metres = _metres_to_cells(_number(data[f"{field}_m"], f"{field}_m"), resolution, f"{field}_m")
        if cells is not None and cells != metres:
            raise ProfileError(f"{field} ({cells} cells) and {field}_m ({metres} cells) disagree")
        cells = metres
    return cells


def profile_from_dict(name: str, data: Mapping[str, Any]) -> RobotProfile:
    """A validated profile from its JSON fields (module docstring); errors name the field.

    ``window`` may be cells or ``"<metres>m"`` (:func:`window_cells`); left out it is the
    fewest cells covering the footprint's longer side (at least the network's minimum). The
    window must cover the footprint's longer side; ``default_cost`` defaults to the first
    cost method, ``resolution`` to 0.075 m, ``kind`` to ``"custom"``, ``mass`` to none.
    """
    check_name(name)
    if not isinstance(data, Mapping):
        raise ProfileError(f"robot {name!r}: a profile must be a JSON object")
    unknown = sorted(set(data) - set(FIELDS) - {"name", "default_model"})
    if unknown:
        raise ProfileError(f"robot {name!r}: unknown profile field {unknown[0]!r} (fields: {', '.join(FIELDS)})")
    if data.get("name", name) != name:
        raise ProfileError(f"robot {name!r}: the profile names robot {data['name']!r}")
    resolution = _positive(data.get("resolution", DEFAULT_RESOLUTION), "resolution")
    footprint = data.get("footprint")
    if not (isinstance(footprint, (list, tuple)) and len(footprint) == 2):
        raise ProfileError("footprint must be [length, width] in metres")
    footprint = (_positive(footprint[0], "footprint length"), _positive(footprint[1], "footprint width"))
    covering = max(MIN_WINDOW, math.ceil(max(footprint) / resolution - _WHOLE))
    given = _cells_field(data, "window", resolution)
    window = covering if given is None else given
    if window < MIN_WINDOW:
        raise ProfileError(f"window must be at least {MIN_WINDOW} cells, got {window}")
    if window * resolution < max(footprint) - _WHOLE:
        raise ProfileError(f"window: {window} cells of {resolution:g} m ({window * resolution:g} m) do not cover the "
                           f"footprint's {max(footprint):g} m; at {resolution:g} m the window needs at least "
                           f"{covering} cells")
    channels = _names(data.get("channels"), "channels", LAYER_PATTERN)
    methods = _names(data.get("cost_methods"), "cost_methods", None)
    wrong = [m for m in methods if m not in COST_METHODS]
    if wrong:
        raise ProfileError(f"cost_methods: unknown cost method {wrong[0]!r} (known: {', '.join(COST_METHODS)})")
    default_cost = data.get("default_cost") or methods[0]
    if default_cost not in methods:
        raise ProfileError(f"default_cost {default_cost!r} is not one of the cost methods ({', '.join(methods)})")
    mass = data.get("mass")
    kind = data.get("kind") or "custom"
    if not isinstance(kind, str) or len(kind) > 64:
        raise ProfileError("kind must be a short text (e.g. wheeled, tracked, legged)")
    frame = data.get("window_frame") or "map"
    ahead = _cells_field(data, "window_ahead", resolution) or 0
    symmetric = data.get("mirror_symmetric", True)
    if not isinstance(symmetric, bool):
        raise ProfileError(f"mirror_symmetric must be true or false, got {symmetric!r}")
    try:
        return RobotProfile(name=name, kind=kind, window_m=window * resolution, channels=tuple(channels),
                            cost_methods=tuple(methods), default_cost=default_cost, footprint=footprint,
                            mass=None if mass is None else _positive(mass, "mass"), resolution=resolution,
                            mirror_symmetric=symmetric, window_frame=frame, window_ahead_m=ahead * resolution)
    except TerrexError as exc:  # the window frame's rules (costmodel.core.robots.check_frame)
        raise ProfileError(f"robot {name!r}: {exc}") from None


def _number(value: Any, field: str) -> float:
    if not isinstance(value, bool):
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = math.nan
        if math.isfinite(number) and number >= 0:
            return number
    raise ProfileError(f"{field} must be a number of metres, at least 0, got {value!r}")


def _positive(value: Any, field: str) -> float:
    if isinstance(value, bool):
        raise ProfileError(f"{field} must be a positive number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ProfileError(f"{field} must be a positive number, got {value!r}") from None
    if not (math.isfinite(number) and number > 0):
        raise ProfileError(f"{field} must be a positive number, got {value!r}")
    return number


def _names(values: Any, field: str, pattern: str | None) -> list[str]:
    if not isinstance(values, (list, tuple)) or not values or not all(isinstance(v, str) for v in values):
        raise ProfileError(f"{field} must be a non-empty list of names")
    if len(set(values)) != len(values):
        raise ProfileError(f"{field} must not repeat a name: {', '.join(values)}")
    if pattern is not None:
        bad = [v for v in values if not re.fullmatch(pattern, v)]
        if bad:
            raise ProfileError(f"{field}: {bad[0]!r} is not a valid layer name")
    return list(values)


class ProfileStore:
    """The profiles folder: one ``NAME.json`` per custom robot (written atomically)."""

    def __init__(self, folder: str | os.PathLike | None = None) -> None:
        self.folder = Path(folder) if folder is not None else default_profiles_dir()

    def path(self, name: str) -> Path:
        return self.folder / f"{check_name(name)}.json"

    def add(self, profile: RobotProfile, *, replace: bool = False) -> Path:
        """Store ``profile``; an existing one is replaced only with ``replace``."""
        if profile.name in ROBOTS:
            raise ProfileError(f"{profile.name!r} is a built-in robot; choose another name")
        path = self.path(profile.name)
        if path.exists() and not replace:
            raise ProfileError(f"robot {profile.name!r} exists already ({path}); pass --replace to replace it")
        self.folder.mkdir(parents=True, exist_ok=True)
        body = {key: value for key, value in profile.to_dict().items() if key != "name"}
        text = json.dumps(body, indent=2) + "\n"
        write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
        return path

    def get(self, name: str) -> RobotProfile:
        """Robot ``name``: a built-in one or the profile in the folder."""
        if name in ROBOTS:
            return ROBOTS[name]
        path = self.path(name)
        if not path.is_file():
            raise ProfileError(f"unknown robot {name!r} (built-in: {', '.join(ROBOTS)}; custom robots in "
                               f"{self.folder}: {', '.join(self.names()) or 'none'}; add one with terrex robot add)")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ProfileError(f"{path}: not a readable JSON profile ({exc})") from None
        try:
            return profile_from_dict(name, data)
        except ProfileError as exc:
            raise ProfileError(f"{path}: {exc}") from None

    def names(self) -> list[str]:
        """The custom robots in the folder, by name."""
        if not self.folder.is_dir():
            return []
        return sorted(p.stem for p in self.folder.glob("*.json") if re.fullmatch(NAME_PATTERN, p.stem))

    def remove(self, name: str) -> Path:
        """Delete custom robot ``name``'s profile file."""
        if name in ROBOTS:
            raise ProfileError(f"{name!r} is a built-in robot and cannot be removed")
        path = self.path(name)
        if not path.is_file():
            raise ProfileError(f"no custom robot {name!r} in {self.folder}")
        path.unlink()
        return path


def find_robot(name: str, folder: str | os.PathLike | None = None) -> RobotProfile:
    """Robot ``name``'s profile: a built-in robot's, or the one in the profiles ``folder``."""
    return ProfileStore(folder).get(name)


def with_profile(model, profile: RobotProfile):
    """``model`` with the robot's profile in its card (``robot_profile``, the profile's JSON
    with its name); the card's ``robot`` names the same robot."""
    card = model.card
    if card["robot"] != profile.name:
        raise ProfileError(f"model {card['name']!r} is for robot {card['robot']!r}, not {profile.name!r}")
    card["robot_profile"] = profile.to_dict()
    return type(model)(model.network, card)
