"""Window symmetries for data augmentation: a mirrored or rotated window is another valid sample.

A robot that is left-right symmetric feels the mirror image of a terrain, driven along the
mirror image of its path, exactly as it felt the original; and physics does not change when
the world is turned about the vertical. So for a model whose window is cut in the map frame
(it never sees the heading), every element of the square's symmetry group D4 — the
transposition and the flips of x and of y, and their compositions: four rotations, four
reflections — turns a training window into another one with the same cost (``"dihedral"``).
A window cut in the robot's frame (x forward, y to the left) keeps its forward direction,
so only the left-right mirror, the flip of y, applies (``"mirror_y"``).

The transforms act on corner features (``costmodel.model.features``) exactly: with ``z`` mirrored,
the features of the mirrored cells are the mirrored features with signs changed —

* flip of x (columns reversed): ``dx → -dx``, ``dy → dy``, ``dxy → -dxy``;
* flip of y (rows reversed):    ``dx → dx``, ``dy → -dy``, ``dxy → -dxy``;
* transposition (x ↔ y):        ``dx ↔ dy``, ``dxy → dxy``;

other layers (colour) are only moved. A heading θ (radians from +x, counter-clockwise) that
the window is scored at — a heading-aware model's (``costmodel.model.fourier``) — moves with
its window: its direction ``(cos θ, sin θ)`` transforms like the slope ``(dx, dy)``, so

* flip of x: θ → π − θ;   flip of y: θ → −θ;   transposition: θ → π/2 − θ

(:func:`transform_yaw`, applied in the same order as the window's: transposition first).
For even windows the pose's cell is not the window's
centre (``costmodel.model.samples``: the upper-right of the four middle cells), so a mirrored
window is centred half a cell to either side of the original: a shift of 3.75 cm at
0.075 m, well inside the uncertainty of where in its cell a pose lies.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from costmodel.core.errors import TerrexError

# name -> the (transpose, flip x, flip y) triples of the group, the identity first
GROUPS: dict[str, tuple[tuple[bool, bool, bool], ...]] = {
    "dihedral": tuple((t, fx, fy) for t in (False, True) for fx in (False, True) for fy in (False, True)),
    "mirror_y": ((False, False, False), (False, False, True)),
}


def check_group(name: str | None) -> str | None:
    """``name`` if it is None or one of :data:`GROUPS`; a clear error otherwise."""
    if name is not None and name not in GROUPS:
        raise TerrexError(f"unknown augmentation {name!r} (known: {', '.join(GROUPS)}, or none)")
    return name


def _channel_index(channels: Sequence[str], suffix: str) -> list[int]:
    return [i for i, name in enumerate(channels) if name.endswith(f".{suffix}")]


def transform(x: torch.Tensor, channels: Sequence[str], transpose: bool, flip_x: bool, flip_y: bool) -> torch.Tensor:
    """Windows ``x`` ``[N, C, h, w]`` (rows y, columns x; feature ``channels``) transposed,
    then flipped along x and y as asked, with the signs of the slope features changed to
    match (module docstring). Returns a new tensor."""
    dx, dy, dxy = (_channel_index(channels, s) for s in ("dx", "dy", "dxy"))
    y = x
    if transpose:
        y = y.transpose(2, 3)
        order = list(range(len(channels)))
        for a, b in zip(dx, dy):
            order[a], order[b] = b, a
        y = y[:, order]
    dims = [d for d, on in ((3, flip_x), (2, flip_y)) if on]
    y = torch.flip(y, dims) if dims else y.clone()
    sign = torch.ones(len(channels), dtype=x.dtype)
    if flip_x:
        sign[dx + dxy] *= -1
    if flip_y:
        sign[dy + dxy] *= -1
    return y * sign.view(1, -1, 1, 1)


def transform_yaw(yaw: torch.Tensor, transpose: bool, flip_x: bool, flip_y: bool) -> torch.Tensor:
    """Headings ``yaw`` (radians) of windows transformed as :func:`transform` transforms them:
    transposed (θ → π/2 − θ), then flipped along x (θ → π − θ) and y (θ → −θ)."""
    out = yaw.clone()
    if transpose:
        out = math.pi / 2 - out
    if flip_x:
        out = math.pi - out
    if flip_y:
        out = -out
    return out


def group_elements(count: int, group: str, generator: torch.Generator) -> torch.Tensor:
    """``count`` element indices of ``group`` (into :data:`GROUPS`), drawn uniformly."""
    return torch.randint(len(GROUPS[group]), (count,), generator=generator)


def augment(x: torch.Tensor, channels: Sequence[str], group: str, generator: torch.Generator) -> torch.Tensor:
    """Each window of ``x`` under an element of ``group`` drawn uniformly (``generator``)."""
    return augment_with_yaw(x, None, channels, group, generator)[0]


def augment_with_yaw(x: torch.Tensor, yaw: torch.Tensor | None, channels: Sequence[str], group: str,
                     generator: torch.Generator | None,
                     choice: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """:func:`augment`, each window's heading ``yaw`` ``[N]`` (radians; None: none) moved with
    it (:func:`transform_yaw`); the same draws as :func:`augment` for the same generator.
    ``choice``: the element index of ``group`` of each window, drawn by the caller (then
    ``generator`` is not used)."""
    elements = GROUPS[group]
    if choice is None:
        if generator is None:
            raise TerrexError("augment_with_yaw needs a generator or each window's element")
        choice = group_elements(x.shape[0], group, generator)
    out = x.clone()
    turned = None if yaw is None else yaw.clone()
    for index, element in enumerate(elements[1:], start=1):
        where = choice == index
        if where.any():
            out[where] = transform(x[where], channels, *element)
            if turned is not None and yaw is not None:
                turned[where] = transform_yaw(yaw[where], *element)
    return out, turned
