"""Independent, reproducible random streams: one PCG64 generator per (seed, purpose) pair.

Every random draw of the simulator comes from a stream named after what it is for, so that
changing how one component draws numbers never shifts the numbers another component gets,
and the same seed always gives bit-identical terrain and runs.
"""

from __future__ import annotations

import zlib

import numpy as np

from costmodel.core.errors import TerrexError


def check_seed(seed: object) -> int:
    """``seed`` as a non-negative int; a clear error otherwise."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TerrexError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def stream(seed: int, *purpose: int | str) -> np.random.Generator:
    """A PCG64 generator for ``seed`` and a purpose path such as ``("terrain", "layout")``."""
    keys = [check_seed(seed)]
    keys += [zlib.crc32(part.encode()) if isinstance(part, str) else int(part) for part in purpose]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(keys)))


def derived_seed(seed: int, *purpose: int | str) -> int:
    """A new seed (< 2**62) for ``seed`` and a purpose path; distinct paths give unrelated seeds."""
    return int(stream(seed, "derived", *purpose).integers(0, 2**62))
