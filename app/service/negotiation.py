"""Content negotiation: whether a client asks for a binary (``application/x-npy``) answer."""

from __future__ import annotations

from fastapi import Request

NPY_TYPE = "application/x-npy"


def accepts_npy(request: Request) -> bool:
    """Whether the request's ``Accept`` names ``application/x-npy`` before (or without) JSON:
    the answer's arrays as .npy rather than JSON."""
    accepted = [part.split(";")[0].strip().lower() for part in request.headers.get("accept", "").split(",")]
    if NPY_TYPE not in accepted:
        return False
    return "application/json" not in accepted or accepted.index(NPY_TYPE) < accepted.index("application/json")
