"""Opening HDF5 files from outside: only self-contained files, read within the cell budget.

An HDF5 file can make its reader read other files: a dataset's raw data may live in an
*external* file (``/proc/self/environ``, a database), a *virtual* dataset maps other files'
datasets, and external links open other files. Soft and user-defined links are no data of
the file either. So, before anything is read, :func:`open_self_contained` walks the whole
file without following a link (one group level at a time, never ``H5Lvisit``: its recursion
has no depth bound) and refuses, naming the path:

* any link that is not a hard link (soft, external, user-defined);
* any dataset with external raw storage or a virtual layout;
* any dataset whose filter pipeline uses a filter other than gzip, shuffle or fletcher32
  (another filter may load a plugin library, or inflate without a bound);
* more than :data:`MAX_LINKS` links or groups nested deeper than :data:`MAX_DEPTH`.

The file is opened with the ``sec2`` driver (family, split and multi files, which name other
files, are refused by HDF5 itself; a user block is harmless and allowed).

:func:`read_array` then reads one dataset whose declared size the caller has checked against
the budget (``costmodel.core.budget``): it bounds the chunk shape (to the budget, and to the
dataset's own size unless that is below :data:`SMALL_CHUNK`), the number of chunks, and what
each gzip chunk inflates to — HDF5's own deflate filter grows its buffer until the stream
ends, so a 1 MB chunk of a 64 × 64 dataset can inflate to 1 GB. Gzip chunks are therefore
inflated here, with their declared size as the bound.
"""

from __future__ import annotations

import math
import os
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

from costmodel.core.budget import max_cells
from costmodel.core.errors import FormatError

MAX_LINKS = 10_000     # links in one file (a Terrex run file has about 20)
MAX_DEPTH = 32         # group nesting
MAX_CHUNKS = 65_536    # chunks of one dataset that is read (a 4096² map in 64² chunks has 4096)
# elements a chunk may hold beyond its dataset's (resizable datasets may have chunks larger than
# their shape: h5py's guess for a short one is ~10⁴ elements; a 2 × 2 map in 4096² chunks made a
# reader allocate 64 MB for each)
SMALL_CHUNK = 1 << 20
ALLOWED_FILTERS = {h5py.h5z.FILTER_DEFLATE: "gzip", h5py.h5z.FILTER_SHUFFLE: "shuffle",
                   h5py.h5z.FILTER_FLETCHER32: "fletcher32"}
SELF_CONTAINED = "Terrex reads only self-contained HDF5 files"


def _text(value: bytes | str, limit: int = 200) -> str:
    text = value.decode("utf-8", errors="replace") if isinstance(value, bytes) else str(value)
    return text if len(text) <= limit else text[:limit] + "..."


@contextmanager
def open_self_contained(path: str | os.PathLike, where: str | None = None) -> Iterator[h5py.File]:
    """``path`` opened read-only after :func:`check_self_contained`; a FormatError names the
    problem (``where`` names the file in messages, default ``path``)."""
    path = Path(path)
    where = str(path) if where is None else where
    if not path.exists():
        raise FormatError(f"{where}: no such file")
    if path.is_dir():
        raise FormatError(f"{where}: is a directory, expected an HDF5 file")
    try:
        handle = h5py.File(path, "r", driver="sec2")
    except OSError:
        raise FormatError(f"{where}: not a readable HDF5 file (truncated, corrupt or another format)") from None
    with handle:
        check_self_contained(handle, where)
        yield handle


def check_self_contained(handle: h5py.File, where: str) -> None:
    """Walk every link of ``handle`` without following any; raise a FormatError on the first
    link, dataset layout or filter that :mod:`costmodel.io.h5safety` refuses."""
    seen: set[tuple[int, int]] = set()
    pending: list[tuple[h5py.Group, int]] = [(handle["/"], 0)]
    links = 0
    try:
        while pending:
            group, depth = pending.pop()
            count = group.id.get_num_objs()
            links += count
            if links > MAX_LINKS:
                raise FormatError(f"{where}: more than {MAX_LINKS} links; {SELF_CONTAINED} of at most that many")
            for raw_name in _names(group.id, count):
                child = _child(group, raw_name, where)
                if child is None:
                    continue
                info = h5py.h5o.get_info(child.id)
                if (info.fileno, info.addr) in seen:
                    continue
                seen.add((info.fileno, info.addr))
                if isinstance(child, h5py.Group):
                    if depth + 1 > MAX_DEPTH:
                        raise FormatError(f"{where}: {child.name} is nested deeper than {MAX_DEPTH} groups")
                    pending.append((child, depth + 1))
                elif isinstance(child, h5py.Dataset):
                    _check_storage(child, where)
    except FormatError:
        raise
    except (OSError, RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise FormatError(f"{where}: not a readable HDF5 file ({type(exc).__name__}: {exc})") from None


def _names(group_id: h5py.h5g.GroupID, count: int) -> list[bytes]:
    names: list[bytes] = []

    def collect(name: bytes) -> int | None:
        names.append(name)
        return 1 if len(names) >= count else None  # stop once the declared count is reached

    if count:
        group_id.links.iterate(collect)
    return names


def _child(group: h5py.Group, raw_name: bytes, where: str) -> h5py.Group | h5py.Dataset | None:
    """The object a hard link ``raw_name`` of ``group`` names (None for a named datatype);
    a FormatError for any other kind of link."""
    path = f"{group.name.rstrip('/')}/{_text(raw_name)}"
    kind = group.id.links.get_info(raw_name).type
    if kind == h5py.h5l.TYPE_SOFT:
        target = _text(group.id.links.get_val(raw_name))
        raise FormatError(f"{where}: {path} is a soft link (to {target}); {SELF_CONTAINED} with hard links only")
    if kind == h5py.h5l.TYPE_EXTERNAL:
        filename, target = (_text(part) for part in group.id.links.get_val(raw_name))
        raise FormatError(f"{where}: {path} is an external link (to {filename}:{target}); {SELF_CONTAINED}")
    if kind != h5py.h5l.TYPE_HARD:
        raise FormatError(f"{where}: {path} is a user-defined link (type {kind}); {SELF_CONTAINED} "
                          f"with hard links only")
    obj = h5py.h5o.open(group.id, raw_name)
    if isinstance(obj, h5py.h5g.GroupID):
        return h5py.Group(obj)
    if isinstance(obj, h5py.h5d.DatasetID):
        return h5py.Dataset(obj)
    return None


def _check_storage(dataset: h5py.Dataset, where: str) -> None:
    plist = dataset.id.get_create_plist()
    if plist.get_external_count() > 0:
        target = _text(plist.get_external(0)[0])
        raise FormatError(f"{where}: {dataset.name} uses external storage ({target}); {SELF_CONTAINED}")
    if plist.get_layout() == h5py.h5d.VIRTUAL:
        sources = sorted({_text(plist.get_virtual_filename(i)) for i in range(min(plist.get_virtual_count(), 3))})
        raise FormatError(f"{where}: {dataset.name} is a virtual dataset (its data lives in {', '.join(sources)}); "
                          f"{SELF_CONTAINED}")
    for index in range(plist.get_nfilters()):
        code, _, _, name = plist.get_filter(index)
        if code not in ALLOWED_FILTERS:
            raise FormatError(f"{where}: {dataset.name} uses the HDF5 filter {_text(name) or code!s} (id {code}); "
                              f"Terrex reads only gzip, shuffle and fletcher32 data")


def read_array(dataset: h5py.Dataset, where: str) -> np.ndarray:
    """All of ``dataset`` (of a file opened by :func:`open_self_contained`) as a numpy array.

    The caller has checked the declared shape against the budget; here the chunks are
    bounded (at most the cell budget's number of elements each, at most :data:`MAX_CHUNKS`
    of them) and no gzip chunk may inflate beyond its declared size. Gzip datasets of
    standard integer or IEEE float types are decoded here, chunk by chunk, with that bound
    (zlib and numpy: the same work HDF5 would do, done once); other gzip datasets are
    inflated once with the bound, then read by HDF5. Read errors (corrupt data) are
    FormatErrors.
    """
    chunks = dataset.chunks
    if chunks is not None:
        elements = math.prod(chunks)
        if elements > max_cells():
            raise FormatError(f"{where}: {dataset.name} declares chunks of {' x '.join(map(str, chunks))} elements, "
                              f"more than the cell budget of {max_cells()}")
        if elements > max(math.prod(dataset.shape), SMALL_CHUNK):
            raise FormatError(f"{where}: {dataset.name} of {' x '.join(map(str, dataset.shape))} elements declares "
                              f"chunks of {' x '.join(map(str, chunks))}: a chunk may hold at most the dataset's "
                              f"elements or {SMALL_CHUNK}")
        grid = math.prod(-(-size // chunk) for size, chunk in zip(dataset.shape, chunks))
        if grid > MAX_CHUNKS:
            raise FormatError(f"{where}: {dataset.name} is stored in {grid} chunks, more than {MAX_CHUNKS}")
    try:
        plist = dataset.id.get_create_plist()
        pipeline = [plist.get_filter(index)[0] for index in range(plist.get_nfilters())]
        if chunks is None or h5py.h5z.FILTER_DEFLATE not in pipeline:
            return dataset[()]  # nothing can inflate
        if h5py.h5z.FILTER_FLETCHER32 in pipeline or not _standard_type(dataset):
            for _ in _stored_chunks(dataset, pipeline, where):
                pass  # each chunk inflated once, with the bound, before HDF5 reads them
            return dataset[()]
        values = np.empty(dataset.shape, dtype=dataset.dtype)
        if dataset.id.get_num_chunks() < grid:
            values[...] = dataset.fillvalue
        for offset, data in _stored_chunks(dataset, pipeline, where):
            block = np.frombuffer(data, dtype=dataset.dtype).reshape(chunks)
            region = tuple(slice(start, min(start + size, total))
                           for start, size, total in zip(offset, chunks, dataset.shape))
            values[region] = block[tuple(slice(0, part.stop - part.start) for part in region)]
        return values
    except FormatError:
        raise
    except (OSError, RuntimeError, ValueError, TypeError, zlib.error) as exc:
        raise FormatError(f"{where}: {dataset.name} could not be read ({type(exc).__name__}: {exc})") from None


_STANDARD_TYPES = [getattr(h5py.h5t, f"{kind}{bits}{order}") for order in ("LE", "BE")
                   for kind, sizes in (("IEEE_F", (32, 64)), ("STD_I", (8, 16, 32, 64)), ("STD_U", (8, 16, 32, 64)))
                   for bits in sizes]


def _standard_type(dataset: h5py.Dataset) -> bool:
    """Whether the dataset's stored type is a standard integer or IEEE float, whose bytes
    are exactly those of ``dataset.dtype`` (no conversion needed)."""
    stored = dataset.id.get_type()
    return any(stored.equal(kind) for kind in _STANDARD_TYPES) and stored.get_size() == dataset.dtype.itemsize


def _stored_chunks(dataset: h5py.Dataset, pipeline: list[int], where: str):
    """``(offset, bytes)`` of each stored chunk with its filters undone: gzip inflated with a
    bound (the chunk's declared size), shuffle undone, fletcher32 checksums dropped (HDF5,
    which reads such datasets, verifies them)."""
    chunk_bytes = math.prod(dataset.chunks) * dataset.dtype.itemsize
    offsets: list[tuple[int, ...]] = []
    dataset.id.chunk_iter(lambda info: offsets.append(info.chunk_offset))
    for offset in offsets:
        mask, data = dataset.id.read_direct_chunk(offset)
        for position in reversed(range(len(pipeline))):
            if mask >> position & 1:
                continue  # an optional filter that was not applied to this chunk
            code = pipeline[position]
            if code == h5py.h5z.FILTER_FLETCHER32:
                data = data[:-4]
            elif code == h5py.h5z.FILTER_SHUFFLE:
                data = _unshuffle(data, dataset.dtype.itemsize)
            else:  # gzip: what it inflates to may still hold the checksums of earlier fletcher32 steps
                limit = chunk_bytes + 4 * sum(1 for earlier in range(position) if not mask >> earlier & 1
                                              and pipeline[earlier] == h5py.h5z.FILTER_FLETCHER32)
                inflater = zlib.decompressobj()
                data = inflater.decompress(data, limit + 1)
                if len(data) > limit or inflater.unconsumed_tail:
                    raise FormatError(f"{where}: {dataset.name}: the gzip chunk at {tuple(offset)} inflates beyond "
                                      f"its declared {chunk_bytes} bytes (a decompression bomb)")
        if len(data) != chunk_bytes:
            raise FormatError(f"{where}: {dataset.name}: the chunk at {tuple(offset)} holds {len(data)} bytes, "
                              f"its declared size is {chunk_bytes}")
        yield offset, data


def _unshuffle(data: bytes, itemsize: int) -> bytes:
    """Undo HDF5's shuffle filter: byte k of every element was stored in the k-th block."""
    count = len(data) // itemsize
    if itemsize <= 1 or count <= 1:
        return data
    body = np.frombuffer(data, dtype=np.uint8, count=count * itemsize).reshape(itemsize, count)
    return body.T.tobytes() + data[count * itemsize:]
