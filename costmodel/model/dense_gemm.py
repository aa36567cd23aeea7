"""PReLU1 + max-pool, conv2, PReLU2 and dense1 of a CPU tile in row strips that stay in a core's L2
(``costmodel.model.dense``).

Done as separate passes and oneDNN calls, the pooled map and conv2's whole ``[rows, cols, 64]``
output (5.6 MB for a 126 × 168 tile, 16 MB at 252²) go out to L3 and back, PReLU2 reads and writes
the latter once more, and dense1 reads it again. :func:`conv2_dense1` pools a few rows of conv1's
output at a time, computes conv2's rows from them, applies its bias and PReLU while that strip is
hot, and feeds it straight into dense1, so neither map leaves L2. The GEMMs are MKL's ``SGEMM``
(the one torch's CPU library carries, :func:`sgemm_address`), called from numba without the GIL:

* conv2 as one GEMM per kernel tap over the tile's flattened rows: output row ``p`` of a strip
  reads input ``p + di · cols + dj`` for tap ``(di, dj)``, a contiguous block of the
  channels-last map, so no im2col copy is made; the ``kw − 1`` last columns of each output row
  wrap onto the next input row and are computed and dropped (0.6 % more positions at 2 × 2);
* dense1 (its bias is added after the box average, as the fused layers do) as one GEMM per strip.

The same products as the convolutions, summed in another order (float rounding only).
"""

from __future__ import annotations

import ctypes
import os
from functools import cache

import numpy as np
import torch
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from costmodel.model.dense_pool import prelu_max_pool

# conv2 output rows per strip: a 126 × 168 tile's strip of 8 rows (350 KB) and its 9 pooled rows
# (197 KB) are about a Zen 3 core's 512 KB L2 (measured: strips of 2-32 rows within 3 % of each other)
STRIP_ROWS = 8
_NO_TRANSPOSE = ord("N")


@cache
def sgemm_address() -> int | None:
    """The address of the Fortran ``SGEMM`` (32-bit integers) that torch's CPU library exports
    (its MKL), or None where it has none (then tiles take oneDNN's convolutions)."""
    try:
        library = ctypes.CDLL(os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so"))
        return ctypes.cast(library.SGEMM, ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None


@intrinsic
def _call_with_pointers(typingctx, address, pointers):
    """Call the C function at ``address`` with ``pointers`` (a tuple of integers, signed or not:
    ``ctypes.data`` is unsigned) as its pointer arguments: an address given at run time, not a
    ctypes function bound at compile time, so the kernels that call it stay in numba's cache."""
    if not (isinstance(address, types.Integer) and isinstance(pointers, types.BaseTuple)
            and all(isinstance(item, types.Integer) for item in pointers.types)):
        return None
    count = len(pointers.types)

    def codegen(context, builder, signature, args):
        pointer = ir.IntType(8).as_pointer()
        function = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [pointer] * count).as_pointer())
        builder.call(function, [builder.inttoptr(builder.extract_value(args[1], k), pointer) for k in range(count)])
        return context.get_dummy_value()

    return types.void(address, pointers), codegen


@njit(cache=True, nogil=True)
def _gemm(address, a, b, c, beta, scratch, scalars):
    """``c = a @ b + beta · c`` for row-major ``a`` ``[M, K]``, ``b`` ``[K, N]``, ``c`` ``[M, N]``
    (C-contiguous float32) through the column-major SGEMM at ``address`` (as ``cᵀ = bᵀ aᵀ``);
    ``scratch`` int32 ``[7]`` and ``scalars`` float32 ``[2]`` hold its by-reference arguments and
    must outlive the call (the caller's arrays)."""
    m, k = a.shape
    n = b.shape[1]
    scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5] = n, m, k, n, k, n
    scratch[6] = _NO_TRANSPOSE
    scalars[0], scalars[1] = 1.0, beta
    s, f = scratch.ctypes.data, scalars.ctypes.data
    _call_with_pointers(address, (s + 24, s + 24, s, s + 4, s + 8, f, b.ctypes.data, s + 12, a.ctypes.data,
                                  s + 16, f + 4, c.ctypes.data, s + 20))


@njit(cache=True, nogil=True)
def conv2_dense1(address, conv1, slope1, taps, bias, slope, dense, strip, hidden, scratch, scalars):
    """dense1 (no bias) of PReLU(conv2(max-pool(PReLU(``conv1``))) + ``bias``) at every conv2
    position, in strips of ``strip`` rows: ``conv1`` ``[R + 1, C + 1, K]`` (conv1's channels-last
    output, C-contiguous), ``slope1`` ``[K]``, ``taps`` ``[kh, kw, K, N]`` (conv2's weight per tap),
    ``bias`` and ``slope`` ``[N]``, ``dense`` ``[N, D]`` → ``hidden`` ``[R − kh + 1, C, D]``, of which
    columns ``C − kw + 1`` on are not the layer's (wrapped rows; those the last strip leaves unwritten
    are zeroed). Each strip's pooled rows (PReLU1 and the 2 × 2 max-pool, ``prelu_max_pool``) are
    made into a buffer of the strip's own, so the pooled map is never written whole either.
    ``scratch`` / ``scalars``: :func:`_gemm`'s."""
    rows_in, cols, channels = conv1.shape[0] - 1, conv1.shape[1] - 1, conv1.shape[2]
    kh, kw, width = taps.shape[0], taps.shape[1], taps.shape[3]
    rows = rows_in - kh + 1
    out_flat = hidden.reshape(rows * cols, hidden.shape[2])
    # the strip's kh - 1 + its own pooled rows, and one more (zeros) for the last row's wrapped taps
    pooled = np.zeros((strip + kh, cols, channels), dtype=np.float32)
    flat = pooled.reshape((strip + kh) * cols, channels)
    buffer = np.empty((strip * cols, width), dtype=np.float32)
    for first in range(0, rows, strip):
        count = min(strip, rows - first)
        prelu_max_pool(conv1[first:first + count + kh], slope1, pooled[:count + kh - 1])
        # the last strip stops where its last row's input ends
        positions = count * cols - (kw - 1 if first + count == rows else 0)
        block = buffer[:positions]
        for di in range(kh):
            for dj in range(kw):
                start = di * cols + dj
                _gemm(address, flat[start:start + positions], taps[di, dj], block,
                      0.0 if di == 0 and dj == 0 else 1.0, scratch, scalars)
        for p in range(positions):
            for c in range(width):
                v = block[p, c] + bias[c]
                block[p, c] = v if v > 0 else slope[c] * v
        _gemm(address, block, dense, out_flat[first * cols:first * cols + positions], 0.0, scratch, scalars)
    out_flat[rows * cols - (kw - 1):] = 0.0


def gemm_operands(weight: torch.Tensor, dense: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """conv2's weight ``[N, K, kh, kw]`` as :func:`conv2_dense1`'s ``taps`` ``[kh, kw, K, N]`` and
    dense1's ``[D, N, 1, 1]`` as its ``dense`` ``[N, D]`` (C-contiguous float32)."""
    taps = np.ascontiguousarray(weight.detach().cpu().numpy().transpose(2, 3, 1, 0), dtype=np.float32)
    return taps, np.ascontiguousarray(dense.detach().cpu().numpy()[:, :, 0, 0].T, dtype=np.float32)


def gemm_scratch() -> tuple[np.ndarray, np.ndarray]:
    """Fresh ``scratch`` and ``scalars`` for :func:`conv2_dense1` (one pair per call: tiles run in
    parallel threads)."""
    return np.empty(7, dtype=np.int32), np.empty(2, dtype=np.float32)
