"""Whole-map costmaps: the regressor turned fully convolutional, exact and tiled.

Scoring each cell's window alone repeats almost all of the work: neighbouring windows share
all but one row or column of cells. :class:`DenseScorer` is the inference-only equivalent of a
trained :class:`~costmodel.model.network.CostNet` that slides over a whole map of corner features at
once, computing every layer once per map position:

* the transfer adapter (a 1 × 1 convolution) is folded into conv1, and each batch
  normalisation (in inference mode) into the convolution before it;
* PReLU, max-pool (stride 1 in the network, so no dilation is needed) stay as they are
  (on the CPU fused into the convolutions' outputs, ``costmodel.model.dense_kernels``);
  dropout is the identity at inference;
* global average pooling over the final ``(w-5) × (w-5)`` positions becomes a box average;
  it commutes with dense1 (both linear), so dense1 runs first as a 1 × 1 convolution and the
  box average is taken over its narrower output;
* dense1 and dense2 are 1 × 1 convolutions, then the output adjustment
  ``c_max · tanh(exp(z) / c_max)``.

Unpadded layers make output position ``(i, j)`` a function of exactly the window of cells
whose lower-left cell is ``(i, j)``, so the result equals per-window scoring up to float
rounding (tested to 1e-4 relative, borders included). Maps are cut into tiles of output
positions, each tile with its ``w - 2`` corners of overlap, so memory stays bounded for any
map size; tiles are batched, run channels-last (oneDNN convolutions; on the CPU conv2 to dense1
in L2-sized row strips through MKL's GEMM where torch carries it, ``costmodel.model.dense_gemm``),
and on the CPU spread over torch's thread count as independent single-threaded tasks (:func:`map_single_threaded`),
a map-frame costmap's tiles from their own blocks of cells (:func:`map_frame_member_outputs`),
their corner features written channels-last in one pass (``costmodel.model.dense_features``).

:func:`heading_costmap` scores the same network on a map resampled on a grid rotated to a
heading (robot-frame windows, ``costmodel.model.oriented``), for oriented costmaps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from costmodel.model.dense_kernels import box_average, fused_layers, max_pool_2x2
from costmodel.model.dense_features import channels_last_features
from costmodel.model.dense_gemm import gemm_operands, sgemm_address
from costmodel.model.dense_readout import readout_coefficients, stencil_taps
from costmodel.model.features import unknown_cells
from costmodel.model.fourier import BoxAverage, FourierNet, relief_terms
from costmodel.model.heap import hold_tile_buffers
from costmodel.model.network import LAYER_NAMES, GlobalAveragePool, TrunkNet
from costmodel.model.oriented import direction, gather, nearest_centre, pivot, sample_block, window_centres
from costmodel.model.samples import unknown_counts, window_start
from costmodel.model.torch_threads import map_single_threaded
from costmodel.core.terrain_map import TerrainMap

# the most output positions per tile side (tile_grid evens tiles out). With conv2 to dense1 in L2
# strips (dense_gemm) no 64-channel map is written, so larger tiles (less overlap) pay: 256 took
# 0.87-0.98 x the CPU time of oneDNN's layers at 192 (512² w = 8 and scarab2's heading default at 1024²,
# 2 threads, interleaved); oneDNN's layers keep 192 (96 or 256: 1.24 x / 1.27 x, and 256 again 0.97-1.16 x)
DEFAULT_TILE = 256 if sgemm_address() is not None else 192
# tiles per forward call: on the CPU one (each worker thread keeps its tile hot in its cache), on a GPU many (large launches amortise kernel overhead)
TILES_PER_BATCH = {"cpu": 1, "cuda": 16}
BAND = 128                # oriented costmaps: window-centre rows resampled and scored per task
SHAPE_STEP = 16           # oriented bands' sides are rounded up to this (fewer oneDNN shapes)


def _fold_batchnorm(weight: torch.Tensor, bias: torch.Tensor, bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return weight * scale.view(-1, 1, 1, 1), (bias - bn.running_mean) * scale + bn.bias


class DenseScorer:
    """Fully convolutional form of ``network`` for windows of ``window`` cells.

    ``tile``: output positions per tile side (default :data:`DEFAULT_TILE`, read when the
    scorer is made). :meth:`costs` maps corner features ``[C_in, H-1, W-1]`` of a whole map to costs
    ``[H-w+1, W-w+1]``, entry ``(i, j)`` for the window whose lower-left cell is ``(i, j)``.
    A ``terrex-fourier-v1`` network (``costmodel.model.fourier``) gives its ``2M + 1``
    coefficient maps instead, which a ``head`` of :meth:`outputs` turns into heading bins
    tile by tile (``costmodel.model.heading_costmaps``).
    """

    def __init__(self, network: TrunkNet, window: int, *, device: str | torch.device = "cpu",
                 tile: int | None = None) -> None:
        layers = dict(network.body.named_children())
        if tuple(layers) != LAYER_NAMES or not isinstance(layers["gap"], (GlobalAveragePool, BoxAverage)):
            raise ValueError("DenseScorer converts terrex-cnn-v1 and terrex-fourier-v1 networks only")
        self.window = window
        self.corners = window - 1                     # receptive field in corner features
        self.tile = DEFAULT_TILE if tile is None else tile
        self.device = torch.device(device)
        if self.device.type == "cpu":
            hold_tile_buffers()                        # no page faults per tile (costmodel.model.heap)
        # terrex-fourier-v1: layer 13 gives 2M+1 own coefficients and G readout maps per position
        self.reach = network.architecture.reach if isinstance(network, FourierNet) else 0
        with torch.no_grad():
            w1, b1 = layers["conv1"].weight.detach(), layers["conv1"].bias.detach()
            if isinstance(network, FourierNet):
                w1 = w1 * network.trunk_mask.view(1, -1, 1, 1)     # a relief readout's trunk without the relief
            if network.adapter is not None:
                a = network.adapter.weight.detach()[:, :, 0, 0]          # [C_body, C_in]
                b1 = b1 + torch.einsum("ocij,c->o", w1, network.adapter.bias.detach())
                w1 = torch.einsum("ocij,cd->odij", w1, a)
            w1, b1 = _fold_batchnorm(w1, b1, layers["bn1"])
            w2, b2 = _fold_batchnorm(layers["conv2"].weight.detach(), layers["conv2"].bias.detach(), layers["bn2"])
            d1, d2 = layers["dense1"], layers["dense2"]
            params = {
                "w1": w1, "b1": b1, "a1": layers["prelu1"].weight.detach(),
                "w2": w2, "b2": b2, "a2": layers["prelu2"].weight.detach(),
                "w3": d1.weight.detach()[:, :, None, None], "b3": d1.bias.detach(),
                "a3": layers["prelu3"].weight.detach(),
                "w4": d2.weight.detach()[:, :, None, None], "b4": d2.bias.detach(),
            }
            if self.reach:
                params["w5"] = network.kernels.detach()
            # a relief readout: the columns of the layer it enters (dense1 or dense2) for its terms,
            # their product added to that layer's output (linear, so the two parts sum to the layer):
            # dense2's after the fused layers, dense1's after its box average (box_prelu_dense)
            self.relief = (network.architecture.relief_into if isinstance(network, FourierNet)
                           and network.architecture.relief_readout else None)
            if self.relief is not None:
                assert isinstance(network, FourierNet)
                name, layer = ("w4", d2) if self.relief == "dense2" else ("w3", d1)
                own = params[name].shape[1] - len(network.architecture.relief_readout)
                params[name], params["w6"] = params[name][:, :own], layer.weight.detach()[:, own:, None, None]
                params["w7"], params["b7"] = network.relief_row()
                params["relief_scales"] = network.relief_scales
        self.params = {name: (value.to(self.device, torch.float32).contiguous(memory_format=torch.channels_last)
                              if value.ndim == 4 else value.to(self.device, torch.float32).contiguous())
                       for name, value in params.items()}
        # the fused CPU layers' elementwise operands, as arrays
        self.kernel_params = {name: self.params[name].cpu().numpy().reshape(shape)
                              for name, shape in (("a1", -1), ("a2", -1), ("b2", -1), ("b3", -1), ("a3", -1),
                                                  ("w4", self.params["w4"].shape[:2]), ("b4", -1))}
        if sgemm_address() is not None:            # conv2 to dense1 in L2-sized strips (dense_gemm)
            taps, dense1 = gemm_operands(self.params["w2"], self.params["w3"])
            self.kernel_params.update(conv2_taps=taps, dense1=dense1)
        self.pool_box = window - 5 - 2 * self.reach   # spatial size that global average pooling sees
        self.adjust = network.architecture.adjust
        self.in_channels = int(w1.shape[1])
        self.out_channels = int(d2.weight.shape[0]) - self.reach
        self.readout_taps = stencil_taps(self.params["w5"]) if self.reach else None

    def flops_per_position(self) -> int:
        """Floating-point operations per output cell: 2 per multiply-add of the convolutions
        and 1×1 layers, plus the additions of max-pool and the box average (elementwise PReLU
        and exp are not counted; nor is a ``head``)."""
        p = self.params
        c1, c2, d = p["w1"].shape[0], p["w2"].shape[0], p["w3"].shape[0]
        macs = p["w1"][0].numel() * c1 + p["w2"][0].numel() * c2 + c2 * d + d * p["w4"].shape[0]
        if self.reach:
            macs += p["w5"].numel()
        if self.relief is not None:
            macs += p["w6"].shape[0] * p["w6"].shape[1] + p["w7"].shape[1]
        return 2 * macs + 3 * c1 + 2 * self.pool_box * d

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        p = self.params
        features = x
        if x.device.type == "cpu" and x.shape[0] == 1 and torch.backends.mkldnn.is_available():
            into_dense1 = (lambda: self._relief_part(features)[0].permute(1, 2, 0).contiguous().numpy()
                           ) if self.relief == "dense1" else None
            x = fused_layers(x, self.params, self.kernel_params, self.pool_box, extra=into_dense1)
            if self.relief == "dense2":
                x = x.add_(self._relief_part(features))
            return self._fused_readout(x) if self.reach else x
        x = F.prelu(F.conv2d(x, p["w1"], p["b1"]), p["a1"])
        x = max_pool_2x2(x)
        x = F.prelu(F.conv2d(x, p["w2"], p["b2"]), p["a2"])
        # dense1 and the average commute (both linear): average its narrower output
        x = box_average(F.conv2d(x, p["w3"], p["b3"]), self.pool_box)
        if self.relief == "dense1":
            x = x + self._relief_part(features)
        x = F.conv2d(F.prelu(x, p["a3"]), p["w4"], p["b4"])
        if self.relief == "dense2":
            x = x + self._relief_part(features)
        if not self.reach:
            return x
        # the readout circles: the G readout maps through their fixed stencil, added to the
        # own coefficients of the centre (unpadded, so each output is its window's alone)
        count, g = self.out_channels, self.reach
        own = x[:, :count, g:x.shape[2] - g, g:x.shape[3] - g]
        return own + F.conv2d(x[:, count:], p["w5"])

    def _relief_part(self, features: torch.Tensor) -> torch.Tensor:
        """A relief readout's part of the layer it enters, ``[B, K, h, w]`` on layer 9's grid:
        that layer's columns for ``costmodel.model.fourier.relief_terms`` of the tile's input
        ``features`` (its relief row: the adapter's when there is one)."""
        p = self.params
        terms = relief_terms(F.conv2d(features, p["w7"], p["b7"]), self.corners - 2 * self.reach, p["relief_scales"])
        return F.conv2d(terms, p["w6"])

    def _fused_readout(self, x: torch.Tensor) -> torch.Tensor:
        """The readout of one CPU tile's layer 13 (``fused_layers``' channels-last output) over the
        stencil's nonzero taps (``costmodel.model.dense_readout``), channels-last ``[1, J, h, w]`` as
        the convolution and addition gave it: measured on a 126 × 168 tile of scarab2's
        heading-aware model, 0.84 ms against their 1.43 ms."""
        g = self.reach
        assert self.readout_taps is not None
        taps, weights = self.readout_taps
        out = np.empty((x.shape[2] - 2 * g, x.shape[3] - 2 * g, self.out_channels), dtype=np.float32)
        readout_coefficients(x[0].permute(1, 2, 0).numpy(), self.out_channels, g, taps, weights, out)
        return torch.from_numpy(out)[None].permute(0, 3, 1, 2)

    def outputs(self, features: np.ndarray, *, needed: np.ndarray | None = None, parallel: bool = True,
                head: Callable[[torch.Tensor], torch.Tensor] | None = None) -> np.ndarray:
        """The network's outputs at every window of a map from its corner features
        ``[C_in, H-1, W-1]`` (any strides: the transpose of a channels-last array, as
        :func:`~costmodel.model.dense_features.channels_last_features` gives, is read as it
        is): float32 ``[L, H-w+1, W-w+1]``; without ``head`` layer 13's
        (``L`` = its width), else ``head`` of them (``[B, J, h, w] → [B, L, h, w]``, run inside
        each tile's task).

        ``needed``: optional boolean ``[H-w+1, W-w+1]``; tiles holding no needed position are
        skipped (NaN). ``parallel``: spread tiles over torch's threads
        (:func:`map_single_threaded`); False runs them in the calling thread, as a task of an
        outer :func:`map_single_threaded` does."""
        channels, rows, cols = features.shape
        out_rows, out_cols = rows - self.corners + 1, cols - self.corners + 1
        # strides kept: a channels-last array's transpose (``channels_last_features``) is
        # already the layout the convolutions read, so a tile of its own size is not copied
        source = torch.from_numpy(np.asarray(features, dtype=np.float32))
        tile_rows, tile_cols = max(min(self.tile, out_rows), 1), max(min(self.tile, out_cols), 1)
        starts = [(r, c) for r in range(0, out_rows, tile_rows) for c in range(0, out_cols, tile_cols)
                  if needed is None or needed[r:r + tile_rows, c:c + tile_cols].any()]
        per_call = TILES_PER_BATCH.get(self.device.type, 1)
        groups = [starts[first:first + per_call] for first in range(0, len(starts), per_call)]
        shape = (self._width(head), max(out_rows, 0), max(out_cols, 0))
        out = np.empty(shape, dtype=np.float32) if needed is None else np.full(shape, np.nan, dtype=np.float32)
        if out.size == 0 or not groups:
            return out

        def score(group: list[tuple[int, int]]) -> None:
            sizes = [(min(tile_rows, out_rows - r), min(tile_cols, out_cols - c)) for r, c in group]
            if len(group) == 1:        # a tile of its own size (the CPU's case)
                (r, c), (h, w) = group[0], sizes[0]
                batch = source[None, :, r:r + h + self.corners - 1, c:c + w + self.corners - 1]
            else:                      # batched tiles: edge tiles zero-padded, padded outputs dropped
                batch = torch.zeros((len(group), channels, tile_rows + self.corners - 1,
                                     tile_cols + self.corners - 1), dtype=torch.float32)
                for k, (r, c) in enumerate(group):
                    block = source[:, r:r + tile_rows + self.corners - 1, c:c + tile_cols + self.corners - 1]
                    batch[k, :, :block.shape[1], :block.shape[2]] = block
            with torch.inference_mode():
                result = self._forward(batch.to(self.device).contiguous(memory_format=torch.channels_last))
                if head is not None:
                    result = head(result)
            result = result.float().cpu().numpy()
            for k, ((r, c), (h, w)) in enumerate(zip(group, sizes)):
                out[:, r:r + h, c:c + w] = result[k, :, :h, :w]

        if self.device.type != "cpu":
            # cuDNN would use TF32 (10-bit mantissa) by default: keep fp32 so GPU costmaps stay exact
            with torch.backends.cudnn.flags(enabled=True, allow_tf32=False):
                for group in groups:
                    score(group)
        elif parallel:
            map_single_threaded(score, groups)
        else:
            for group in groups:
                score(group)
        return out

    def _width(self, head: Callable[[torch.Tensor], torch.Tensor] | None) -> int:
        """``L`` of :meth:`outputs` (what ``head`` makes of layer 13's channels)."""
        if head is None:
            return self.out_channels
        with torch.inference_mode():
            return int(head(torch.zeros((1, self.out_channels, 1, 1), device=self.device)).shape[1])

    def raw_log_costs(self, features: np.ndarray, *, needed: np.ndarray | None = None,
                      parallel: bool = True) -> np.ndarray:
        """Unadjusted log-costs ``[H-w+1, W-w+1]`` of every window of a ``terrex-cnn-v1``
        network (:meth:`outputs`' one channel)."""
        return self.outputs(features, needed=needed, parallel=parallel)[0]

    def costs(self, features: np.ndarray, *, needed: np.ndarray | None = None, parallel: bool = True) -> np.ndarray:
        """Costs of every window: :meth:`raw_log_costs` adjusted as the network's output is."""
        raw = self.raw_log_costs(features, needed=needed, parallel=parallel)
        return self.adjust(torch.from_numpy(raw)).numpy()


def map_frame_outputs(scorer: DenseScorer, cells: np.ndarray, terrain: TerrainMap, *, channels: Sequence[str],
                      scales: dict[str, float], max_unknown: int,
                      head: Callable[[torch.Tensor], torch.Tensor] | None = None) -> np.ndarray:
    """:meth:`DenseScorer.outputs` of every cell's map-frame window (``costmodel.model.samples``'
    centre convention) of ``terrain`` (layers ``cells`` ``[C, H, W]``): float32 ``[L, H, W]``,
    NaN where the window leaves the map or holds more than ``max_unknown`` unknown cells."""
    return map_frame_member_outputs([scorer], cells, terrain, channels=channels, scales=scales, max_unknown=max_unknown, head=head)[0]


def map_frame_member_outputs(scorers: Sequence[DenseScorer], cells: np.ndarray, terrain: TerrainMap, *,
                             channels: Sequence[str], scales: dict[str, float], max_unknown: int,
                             head: Callable[[torch.Tensor], torch.Tensor] | None = None) -> np.ndarray:
    """:func:`map_frame_outputs` of each of ``scorers`` (an ensemble's members, one window):
    float32 ``[M, L, H, W]``. On the CPU each tile is one task from its block of cells on
    (corner features, unknown-cell counts, every member's layers, ``head``: all local, so a
    block's equal those slices of the whole map's), nothing serial but the allocation; on a
    GPU the whole map is one task (the scorer batches its tiles)."""
    height, width = terrain.shape
    w = scorers[0].window
    out = np.full((len(scorers), scorers[0]._width(head), height, width), np.nan, dtype=np.float32)
    if height < w or width < w:
        return out
    cells = np.ascontiguousarray(cells, dtype=np.float32)
    r0 = -window_start(0, w)

    def score(tile: tuple[int, int, int, int]) -> None:
        r, c, rows, cols = tile
        block = cells[:, r:r + rows + w - 1, c:c + cols + w - 1]
        features = channels_last_features(block, channels, terrain.resolution, scales).transpose(2, 0, 1)
        unknown = unknown_cells(block)     # counted only where it can matter (two cumulative sums)
        unscored = unknown_counts(unknown, w) > max_unknown if unknown.any() else None
        for member, scorer in zip(out, scorers):
            values = scorer.outputs(features, head=head, parallel=False)
            if unscored is not None:
                values[:, unscored] = np.nan
            member[:, r0 + r:r0 + r + rows, r0 + c:r0 + c + cols] = values

    out_rows, out_cols = height - w + 1, width - w + 1
    on_cpu = scorers[0].device.type == "cpu"
    map_single_threaded(score, tile_grid(out_rows, out_cols, scorers[0].tile, torch.get_num_threads()) if on_cpu
                        else [(0, 0, out_rows, out_cols)])
    return out


def tile_grid(rows: int, cols: int, tile: int, workers: int) -> list[tuple[int, int, int, int]]:
    """Tiles ``(row, col, rows, cols)`` covering ``rows × cols`` positions, at most ``tile`` a
    side, sizes within one, and (up to ``workers`` more splits) a multiple of ``workers`` of
    them, so parallel tasks end together (505²: 12 of ~127 × 169 for 2, not 9 of 192 or less)."""
    down, across = -(-rows // tile), -(-cols // tile)
    for _ in range(workers):
        if down * across == 1 or down * across % workers == 0:
            break
        if rows / down >= cols / across and down < rows:      # split the side whose tiles are longer
            down += 1
        elif across < cols:
            across += 1
        else:
            break
    row_edges = [rows * k // down for k in range(down + 1)]
    col_edges = [cols * k // across for k in range(across + 1)]
    return [(r, c, r_end - r, c_end - c) for r, r_end in zip(row_edges, row_edges[1:])
            for c, c_end in zip(col_edges, col_edges[1:])]


# --- oriented costmaps ----------------------------------------------------------------------

def _round_up(value: int, step: int) -> int:
    return -(-value // step) * step


def heading_costmap(scorer: DenseScorer, cells: np.ndarray, terrain: TerrainMap, heading: float, *,
                    channels: Sequence[str], scales: dict[str, float], max_unknown: int,
                    ahead: int = 0) -> np.ndarray:
    """Cost of every cell of ``terrain`` (layers ``cells`` ``[C, H, W]``) for ``heading``
    (radians): float32 ``[H, W]``, NaN where the cell's robot-frame window is not scored
    (``costmodel.model.oriented``: rotated grid, interpolation, window centre, ``ahead``).

    The rotated grid is resampled and scored in bands of :data:`BAND` window-centre rows, each
    band only over the columns that hold some map cell's window centre (rounded up to
    :data:`SHAPE_STEP`), the bands spread over torch's threads; each map cell then takes its
    window centre's cost."""
    window = scorer.window
    height, width = terrain.shape
    c, s = direction(heading)
    pivot_row, pivot_col = pivot(terrain)
    corners = [nearest_centre(r, col, pivot_row, pivot_col, c, s)
               for r in (0, height - 1) for col in (0, width - 1)]
    p_lo, q_lo = min(p for p, _ in corners), min(q for _, q in corners)
    centre_rows = max(p for p, _ in corners) - p_lo + 1
    centre_cols = max(q for _, q in corners) - q_lo + 1
    index, low, high = window_centres(height, width, pivot_row, pivot_col, heading, p_lo, q_lo, centre_rows, centre_cols)
    rotated = np.full((centre_rows, centre_cols), np.nan, dtype=np.float32)
    cells = np.ascontiguousarray(cells, dtype=np.float32)
    half = window // 2

    def score_band(band: tuple[int, int, int, int]) -> None:
        i0, j0, rows, cols = band
        values, outside = sample_block(cells, pivot_row, pivot_col, heading, p_lo + i0 - half,
                                        q_lo + j0 + ahead - half, rows + window - 1, cols + window - 1)
        values = values.reshape(cells.shape[0], rows + window - 1, cols + window - 1)
        outside = outside.reshape(rows + window - 1, cols + window - 1)
        # one box count for both rules: an off-map point weighs more than a window may hold
        weights = unknown_cells(values).view(np.uint8).astype(np.int32)
        weights[outside] = window * window + 1
        scored = unknown_counts(weights, window) <= max_unknown
        if not scored.any():
            return
        features = channels_last_features(values, channels, terrain.resolution, scales).transpose(2, 0, 1)
        costs = scorer.costs(features, needed=scored, parallel=False)
        costs[~scored] = np.nan
        h, w = min(rows, centre_rows - i0), min(cols, centre_cols - j0)
        rotated[i0:i0 + h, j0:j0 + w] = costs[:h, :w]

    bands = []
    for i0 in range(0, centre_rows, BAND):
        i1 = min(i0 + BAND, centre_rows)
        j0, j1 = int(low[i0:i1].min()), int(high[i0:i1].max()) + 1
        if j1 > j0:
            bands.append((i0, j0, _round_up(i1 - i0, SHAPE_STEP), _round_up(j1 - j0, SHAPE_STEP)))
    bands.sort(key=lambda band: -band[2] * band[3])          # largest first: even load over threads
    if scorer.device.type == "cpu":
        map_single_threaded(score_band, bands)
    else:
        for band in bands:
            score_band(band)
    return gather(rotated.ravel(), index)
