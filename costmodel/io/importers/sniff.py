"""What a file is, from its first bytes: magic numbers (HDF5, PNG, ROS 1 bag, .npy), the PCD
header's first keyword, or JSON's opening bracket.

``import_map`` chooses its reader from this, so a file needs no particular name; a file whose
content is none of these is read by its suffix (which then names the format), or refused.
"""

from __future__ import annotations

import os

HEAD_BYTES = 512
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
BAG_SIGNATURE = b"#ROSBAG V2.0\n"
NPY_SIGNATURE = b"\x93NUMPY"
PCD_KEYWORDS = (b"VERSION", b"FIELDS")  # the first header line of a PCD file (after # comments)
UTF8_BOM = b"\xef\xbb\xbf"

# format name -> the file suffixes that name it
FORMAT_SUFFIXES = {"bag": (".bag",), "json": (".json",), "pcd": (".pcd",), "npy": (".npy",), "png": (".png",),
                   "hdf5": (".h5", ".hdf5")}
SUFFIX_FORMATS = {suffix: name for name, suffixes in FORMAT_SUFFIXES.items() for suffix in suffixes}


def read_head(path: str | os.PathLike, size: int = HEAD_BYTES) -> bytes:
    """The first ``size`` bytes of file ``path`` (fewer for a shorter file)."""
    with open(path, "rb") as handle:
        return handle.read(size)


def sniff(head: bytes) -> str | None:
    """The format (a key of :data:`FORMAT_SUFFIXES`) that a file starting with ``head`` is,
    or None when its first bytes match none."""
    for signature, name in ((HDF5_SIGNATURE, "hdf5"), (PNG_SIGNATURE, "png"), (BAG_SIGNATURE, "bag"),
                            (NPY_SIGNATURE, "npy")):
        if head.startswith(signature):
            return name
    text = head.removeprefix(UTF8_BOM).lstrip()
    if text[:1] in (b"{", b"["):
        return "json"
    for line in head.splitlines():
        line = line.strip()
        if line and not line.startswith(b"#"):
            return "pcd" if line.split()[0].upper() in PCD_KEYWORDS else None
    return None


def describe(head: bytes) -> str | None:
    """What a file starting with ``head`` looks like, in words (for error messages)."""
    if head.startswith(b"PK\x03\x04"):
        return "a zip archive (e.g. a torch.save file)"
    if head[:1] == b"\x80" and len(head) > 1 and head[1] <= 5:
        return "a Python pickle"
    return {"hdf5": "an HDF5 file", "png": "a PNG image", "bag": "a ROS 1 bag", "npy": "a NumPy .npy file",
            "json": "JSON text", "pcd": "a PCD point cloud"}.get(sniff(head) or "")
