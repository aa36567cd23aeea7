"""The heading-aware model terrex-fourier-v1: every heading bin of its costmap equals the
model at that yaw on that cell alone, continuous yaws, its card, and the yaw under the
window's symmetries."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from tests.testkit.heading import CHANNELS, RESOLUTION, random_heading_model, random_map

from costmodel.core.errors import ModelError
from costmodel.core.terrain_map import TerrainMap
from costmodel.learn.augment import GROUPS, augment, augment_with_yaw, transform, transform_yaw
from costmodel.model.card_checks import validate_card
from costmodel.model.cost_model import load_cost_model
from costmodel.model.derived import RELIEF
from costmodel.model.loading import load_model
from costmodel.model.features import compute_features, feature_channels
from costmodel.model.fourier import FOURIER_ID, heading_basis, readout_kernels
from costmodel.model.heading_model import HeadingModel, load_heading_model
from costmodel.model.network import LAYER_NAMES
from costmodel.model.oriented import bin_heading
from costmodel.model.samples import corner_windows


def relative_error(dense: np.ndarray, reference: np.ndarray) -> float:
    assert np.array_equal(np.isnan(dense), np.isnan(reference)), "scored cells differ"
    scored = np.isfinite(reference)
    return float(np.max(np.abs(dense[scored] - reference[scored]) / reference[scored]))


@pytest.fixture(autouse=True)
def tiles_of_128(monkeypatch):
    """Tiles of 128 outputs a side (the default is larger), so that the 142-row maps below hold
    a seam of two."""
    import costmodel.model.dense

    monkeypatch.setattr(costmodel.model.dense, "DEFAULT_TILE", 128)


# the derived relief layer (costmodel.model.derived) beside the map's own layers
RELIEF_CHANNELS = [*CHANNELS, RELIEF]
# the relief readout (costmodel.model.fourier.relief_terms) at three scales, metres
READOUT = (0.025, 0.05, 0.1)
VARIANTS = {"map_layers": (CHANNELS, (), "dense2", True), "relief": (RELIEF_CHANNELS, (), "dense2", True),
            "relief_readout": (RELIEF_CHANNELS, READOUT, "dense2", True),
            "relief_into_dense1": (RELIEF_CHANNELS, READOUT, "dense1", True),
            "readout_alone": (RELIEF_CHANNELS, READOUT, "dense1", False)}


# K = 16 and the widest design (about 6 s) in the slow tier; K = 1 and 5 in the fast one; each
# with and without the relief layer (computed on the whole map, then cut like the others), and
# with the relief readout (13 cells: an odd footprint window, its centre a 2 × 2 of corners)
@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("window,harmonics,reach,count", [pytest.param(14, 4, 3, 16, marks=pytest.mark.slow), (14, 4, 3, 1),
                                                           (8, 2, 0, 5), pytest.param(13, 8, 2, 5, marks=pytest.mark.slow)])
def test_every_bin_equals_the_model_at_its_heading_on_the_cell_alone(window, harmonics, reach, count, variant):
    """Bin k of the costmap = score_cells at yaw 2πk/K on every cell: borders, unknown cells
    and the seam of two 128-output tiles (the map has 142 rows) included."""
    channels, readout, into, trunk = VARIANTS[variant]
    model = random_heading_model(window, harmonics, reach, channels=channels, relief_readout=readout, relief_into=into,
                                 relief_trunk=trunk)
    terrain = random_map((142, 40))
    stack = model.costmap(terrain, heading="all", headings=count)
    assert stack.shape == (count, 142, 40) and stack.dtype == np.float32
    rows, cols = (grid.ravel() for grid in np.indices(terrain.shape))
    worst = 0.0
    for k in range(count):
        reference = model.score_cells(terrain, rows, cols, bin_heading(k, count)).reshape(terrain.shape)
        worst = max(worst, relative_error(stack[k], reference))
    assert worst <= 1e-4
    scored = np.isfinite(stack[0])
    assert scored.sum() > 0.5 * scored.size and not scored[23:25, 33:35].any()
    # the NaN border of a map-frame window, on every side
    lower, upper = window // 2, window - 1 - window // 2
    assert not scored[:lower].any() and not scored[-upper:].any() and not scored[:, :lower].any()
    assert scored[lower:-upper, lower:-upper].mean() > 0.6
    if count > 1:     # the heading matters
        spread = stack[:, scored].max(axis=0) / stack[:, scored].min(axis=0)
        assert np.median(spread) > 1.5


@pytest.mark.slow  # a 64-bin costmap of 142 × 40 cells and every cell scored alone (about 0.4 s of CPU)
@pytest.mark.parametrize("readout,into", [((), "dense2"), (READOUT, "dense2"), (READOUT, "dense1")],
                         ids=["relief", "relief_readout", "relief_into_dense1"])
def test_sixty_four_bins_and_the_selections(readout, into):
    """K = 64: each cell checked at one of the bins (all bins used); "min" is the least of
    "all" per cell, a bin index that bin, without scoring the others differently (a model that
    reads the relief layer too, and one with the relief readout)."""
    model = random_heading_model(channels=RELIEF_CHANNELS, relief_readout=readout, relief_into=into)
    terrain = random_map((142, 40), seed=3)
    stack = model.costmap(terrain, heading="all", headings=64)
    rows, cols = (grid.ravel() for grid in np.indices(terrain.shape))
    k = (rows * 7 + cols * 3) % 64
    reference = model.score_cells(terrain, rows, cols, 2 * math.pi * k / 64)
    assert relative_error(stack[k, rows, cols], reference) <= 1e-4
    least = model.costmap(terrain, headings=64)
    np.testing.assert_allclose(least, np.fmin.reduce(stack, axis=0), rtol=1e-6)
    assert np.array_equal(np.isnan(least), np.isnan(stack[0]))
    np.testing.assert_allclose(model.costmap(terrain, heading=9, headings=64), stack[9], rtol=1e-6)
    assert model.costmap(terrain).shape == (142, 40)                 # the card's K = 16
    np.testing.assert_array_equal(model.costmap(terrain, heading="all"),
                                  model.costmap(terrain, heading="all", headings=16))


def test_a_continuous_yaw_is_the_series_of_the_cell_and_turns_are_periodic():
    model = random_heading_model(window=11, harmonics=3, reach=2)
    terrain = random_map((60, 60), seed=1)
    rng = np.random.default_rng(2)
    rows, cols = rng.integers(0, 60, 400), rng.integers(0, 60, 400)
    yaw = rng.uniform(-4 * math.pi, 4 * math.pi, 400)
    got = model.score_cells(terrain, rows, cols, yaw)
    np.testing.assert_allclose(model.score_cells(terrain, rows, cols, yaw + 2 * math.pi), got, rtol=1e-5)
    # the coefficient map holds the same series: evaluated at the yaw, adjusted
    coefficients = model.coefficient_map(terrain)[:, rows, cols].T.astype(np.float64)
    z = (coefficients * heading_basis(yaw, 3)).sum(axis=1)
    expected = model.network.architecture.adjust(torch.from_numpy(z)).numpy()
    scored = np.isfinite(got)
    assert scored.sum() > 200 and np.array_equal(scored, np.isfinite(expected))
    np.testing.assert_allclose(got[scored], expected[scored], rtol=1e-4)
    # between two bins the cost moves smoothly from one to the other
    cell = (np.array([30]), np.array([30]))
    path = [float(model.score_cells(terrain, *cell, t)[0]) for t in np.linspace(0, 2 * math.pi / 16, 9)]
    bins = model.costmap(terrain, heading="all")[:2, 30, 30]
    np.testing.assert_allclose([path[0], path[-1]], bins, rtol=1e-4)
    assert max(abs(b - a) for a, b in zip(path, path[1:])) <= abs(bins[1] - bins[0]) + 0.05 * max(path)


def test_without_harmonics_the_cost_does_not_depend_on_the_heading():
    model = random_heading_model(window=8, harmonics=0, reach=1)
    terrain = random_map((40, 40))
    stack = model.costmap(terrain, heading="all", headings=5)
    np.testing.assert_array_equal(stack[0], stack[3])


@pytest.mark.parametrize("readout,into,trunk", [((), "dense2", True), (READOUT, "dense2", True),
                                                (READOUT, "dense1", False)],
                         ids=["map_layers", "relief_readout", "readout_alone_into_dense1"])
def test_an_adapter_folds_into_the_trunk_exactly(readout, into, trunk):
    """A transfer adapter folded into conv1 (and, with the relief readout, its relief row read
    from the student's channels) scores each bin as the cell alone."""
    relief = [RELIEF] if readout else []
    model = random_heading_model(window=10, harmonics=2, reach=2, channels=["elevation", "a", *relief],
                                 adapter_from=["elevation", "b", *relief, "a"], relief_readout=readout,
                                 relief_into=into, relief_trunk=trunk)
    terrain = random_map((70, 50), channels=["elevation", "a", "b"])
    stack = model.costmap(terrain, heading="all", headings=4)
    rows, cols = (grid.ravel() for grid in np.indices(terrain.shape))
    for k in range(4):
        reference = model.score_cells(terrain, rows, cols, bin_heading(k, 4)).reshape(terrain.shape)
        assert relative_error(stack[k], reference) <= 1e-4


def test_the_readout_circles_project_what_lies_ahead_on_the_heading():
    """A readout map that is a plane, h = p·x + q·y (+ its bilinear-exact twist), is read at
    g·(cos θ, sin θ) by its circle's coefficients exactly, at any heading."""
    kernels = readout_kernels(3, 4)
    rows, cols = np.mgrid[-3:4, -3:4].astype(np.float64)
    h = 0.3 * cols - 0.2 * rows + 0.05 * cols * rows
    for g in (1, 2, 3):
        coefficients = np.einsum("jab,ab->j", kernels[:, g - 1], h)
        for theta in np.linspace(0.0, 2 * np.pi, 13):
            x, y = g * np.cos(theta), g * np.sin(theta)
            assert coefficients @ heading_basis(theta, 4) == pytest.approx(0.3 * x - 0.2 * y + 0.05 * x * y, abs=1e-9)
    # the mean of a constant map is the constant, and nothing outside radius g is read
    assert np.einsum("jab,ab->j", kernels[:, 1], np.ones((7, 7)))[0] == pytest.approx(1.0)
    assert not kernels[:, 0, [0, 1, 5, 6], :].any() and not kernels[:, 0, :, [0, 1, 5, 6]].any()


@pytest.mark.slow  # the window network at every footprint position (about 2 s)
def test_the_window_network_is_the_footprint_network_at_every_position_around_the_cell():
    """The readout's trunk at each of the (2G+1)² positions around the cell is the footprint
    window's own network: the coefficients of a wide window equal the centre's own plus the
    stencil over the footprint windows scored alone."""
    model = random_heading_model(window=12, harmonics=2, reach=2)
    net = model.network
    x = torch.randn(3, 5, 11, 11)

    def footprint(window: torch.Tensor) -> torch.Tensor:
        """The 13 layers on one footprint window (7 × 7 corners), as terrex-cnn-v1 runs them."""
        y = net.body[:8](window).mean(dim=(2, 3))
        for layer in net.body[9:]:
            y = layer(y)
        return y

    with torch.inference_mode():
        every = net.outputs(x)                                     # [3, 5 + 2, 5, 5]
        alone = torch.stack([torch.stack([footprint(x[:, :, a:a + 7, b:b + 7]) for b in range(5)], -1)
                             for a in range(5)], -2)
        torch.testing.assert_close(every, alone, rtol=1e-5, atol=1e-5)
        own = every[:, :5, 2, 2]
        readout = torch.einsum("ngab,jgab->nj", every[:, 5:], torch.from_numpy(readout_kernels(2, 2)).float())
        torch.testing.assert_close(net.coefficients(x), own + readout)


def test_layers_are_numbered_as_the_thesis_counts_them_and_freeze():
    net = random_heading_model().network
    assert [name for _, name, _ in net.layer_list()] == list(LAYER_NAMES)
    net.freeze_first(8)
    frozen = {name for number, name, layer in net.layer_list() for p in layer.parameters() if not p.requires_grad}
    assert frozen == {"conv1", "bn1", "prelu1", "conv2", "bn2", "prelu2"}
    net.train()
    assert not net.body.bn1.training and not net.body.bn2.training and net.body.dense1.training
    net.freeze_first(4)
    assert net.body.conv2.weight.requires_grad and not net.body.conv1.weight.requires_grad
    assert net.body.dense2.out_features == 9 + 3      # a0 and 4 harmonics, 3 readout maps
    assert "kernels" not in net.state_dict()          # a fixed stencil, not a weight of the artifact


def test_the_card_round_trips_and_loads_as_a_heading_model(tmp_path):
    model = random_heading_model(headings=24)
    terrain = random_map((50, 40))
    folder = model.save(tmp_path / "heading")
    card = json.loads((folder / "card.json").read_text())
    assert card["architecture"]["id"] == FOURIER_ID and card["architecture"]["layers"]["harmonics"] == 4
    assert card["architecture"]["layers"]["reach"] == 3
    assert (card["window_frame"], card["window_ahead"], card["headings"]) == ("map", 0, 24)
    loaded = load_heading_model(folder)
    assert loaded.headings == 24 and loaded.harmonics == 4 and loaded.window == 14
    np.testing.assert_array_equal(loaded.costmap(terrain, heading="all"), model.costmap(terrain, heading="all"))
    again = HeadingModel.from_bytes((folder / "model.safetensors").read_bytes(), card)
    np.testing.assert_array_equal(again.costmap(terrain), model.costmap(terrain))
    assert isinstance(load_model(folder), HeadingModel)       # the one loader gives the card's kind
    with pytest.raises(ModelError, match="heading_model"):
        load_cost_model(folder)                                # CostModel scores terrex-cnn-v1 only


@pytest.mark.parametrize("change,message", [
    (lambda c: c["architecture"]["layers"].update(harmonics=17), "harmonics"),
    (lambda c: c["architecture"]["layers"].update(harmonics=10**12), "harmonics"),
    (lambda c: c["architecture"]["layers"].update(reach=9), "reach"),
    (lambda c: c["architecture"]["layers"].update(reach=True), "reach"),
    (lambda c: c["architecture"]["layers"].pop("reach"), "layers"),
    (lambda c: c.update(window=11), "narrow"),
    (lambda c: c.update(window_frame="robot"), "window_frame"),
    (lambda c: c.update(headings=0), "headings"),
    (lambda c: c.update(headings=361), "headings"),
    (lambda c: c.update(ensemble={"members": 1, "sigma_floor": 0.1}), "ensemble.members"),   # ensembles: 2 or more
    (lambda c: c["architecture"].update(id="terrex-fourier-v2"), "unknown architecture"),
])
def test_cards_that_do_not_fit_are_refused_before_anything_is_built(change, message):
    card = random_heading_model().card
    change(card)
    with pytest.raises(ModelError, match=message):
        validate_card(card)


def test_weights_of_another_shape_are_refused(tmp_path):
    folder = random_heading_model(harmonics=4).save(tmp_path / "m")
    card = json.loads((folder / "card.json").read_text())
    card["architecture"]["layers"]["harmonics"] = 3
    with pytest.raises(ModelError, match="dense2"):
        HeadingModel.from_bytes((folder / "model.safetensors").read_bytes(), card)
    with pytest.raises(ModelError, match="yaw must be one heading or one per cell"):
        random_heading_model().score_cells(random_map((30, 30)), np.arange(3), np.arange(3), np.zeros(2))


# --- the yaw under the window's symmetries --------------------------------------------------

def along_heading_slope(features: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Mean slope of each window along its heading, ``dx cos θ + dy sin θ``."""
    dx, dy = features[:, 0].mean(dim=(1, 2)), features[:, 1].mean(dim=(1, 2))
    return dx * torch.cos(yaw) + dy * torch.sin(yaw)


@pytest.mark.parametrize("element", GROUPS["dihedral"])
def test_the_yaw_moves_with_its_window(element):
    """What lies ahead stays ahead: the slope along the heading of a transformed window at the
    transformed yaw is the original's, and a heading that lies along a window axis maps to the
    axis the transformed window has there."""
    rng = np.random.default_rng(4)
    cells = np.cumsum(rng.normal(size=(64, 3, 9, 9)), axis=3).astype(np.float32)
    features = torch.from_numpy(compute_features(cells, CHANNELS, RESOLUTION))
    yaw = torch.from_numpy(rng.uniform(-math.pi, math.pi, 64))
    moved = transform(features, feature_channels(CHANNELS), *element)
    turned = transform_yaw(yaw, *element)
    torch.testing.assert_close(along_heading_slope(moved, turned), along_heading_slope(features, yaw),
                               rtol=1e-5, atol=1e-5)
    # and the same for the window's own content: the mirrored map's window at the mirrored cell
    transpose, flip_x, flip_y = element
    east = torch.zeros(1, dtype=torch.float64)
    direction = (math.cos(float(transform_yaw(east, *element))), math.sin(float(transform_yaw(east, *element))))
    expected = (0.0, 1.0) if transpose else (1.0, 0.0)
    expected = (-expected[0] if flip_x else expected[0], -expected[1] if flip_y else expected[1])
    np.testing.assert_allclose(direction, expected, atol=1e-12)


def test_mirrored_world_gives_the_augmented_sample():
    """An odd window of a map flipped along x, at the mirrored cell, has the features the
    augmentation makes of the original window; the augmented yaw is the mirrored heading."""
    terrain = random_map((40, 40), seed=5)
    model = random_heading_model(window=11, harmonics=3, reach=2)
    flipped = TerrainMap({name: np.ascontiguousarray(layer[:, ::-1]) for name, layer in terrain.layers.items()},
                         RESOLUTION)
    rows, cols, yaw = np.array([15, 30, 33]), np.array([12, 20, 27]), np.array([0.3, -2.0, 1.2])
    features = corner_windows(compute_features(terrain.stack(CHANNELS), CHANNELS, RESOLUTION), rows, cols, 11)
    moved = transform(torch.from_numpy(features), feature_channels(CHANNELS), False, True, False).numpy()
    turned = transform_yaw(torch.from_numpy(yaw), False, True, False).numpy()
    np.testing.assert_allclose(model.predict(moved, turned),
                               model.score_cells(flipped, rows, 39 - cols, math.pi - yaw), rtol=1e-5)


def test_augmenting_with_yaw_draws_as_augmenting_does():
    x = torch.randn(200, 5, 7, 7)
    yaw = torch.rand(200, dtype=torch.float64) * 6.0
    names = feature_channels(CHANNELS)
    plain = augment(x, names, "dihedral", torch.Generator().manual_seed(3))
    with_yaw, turned = augment_with_yaw(x, yaw, names, "dihedral", torch.Generator().manual_seed(3))
    torch.testing.assert_close(with_yaw, plain)
    torch.testing.assert_close(along_heading_slope(with_yaw, turned), along_heading_slope(x, yaw),
                               rtol=1e-5, atol=1e-5)
    assert (turned != yaw).float().mean() > 0.7
