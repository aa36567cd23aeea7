"""The workbench: one static page at ``GET /`` and its assets under ``/ui/``.

The page holds no data; it reads and writes through the ``/v1`` API like any client, so
these routes are open (no token) and the page asks for one when the API wants it. The
assets ship in the package (``app/service/static``); nothing is built or fetched elsewhere.
"""

from __future__ import annotations

from pathlib import Path as FilePath

from fastapi import APIRouter, Path
from fastapi.responses import FileResponse

from app.store import NotFound

STATIC = FilePath(__file__).resolve().parents[1] / "static"
# A flat folder: a name with no slash and one known suffix cannot leave it.
ASSET_NAME = r"^[a-z0-9][a-z0-9_-]*\.(js|css|svg)$"
MEDIA_TYPES = {"js": "text/javascript", "css": "text/css", "svg": "image/svg+xml"}
# The page runs only its own scripts and styles and talks only to this origin.
PAGE_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data: blob:; object-src 'none'; "
                               "base-uri 'none'; frame-ancestors 'none'; form-action 'self'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}

router = APIRouter(tags=["workbench"], include_in_schema=False)


@router.get("/")
def index() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html; charset=utf-8", headers=PAGE_HEADERS)


@router.get("/ui/{name}")
def asset(name: str = Path(pattern=ASSET_NAME)) -> FileResponse:
    path = STATIC / name
    if not path.is_file():
        raise NotFound(f"no workbench asset {name!r}")
    return FileResponse(path, media_type=MEDIA_TYPES[name.rsplit(".", 1)[1]],
                        headers={"X-Content-Type-Options": "nosniff", "Cache-Control": "no-cache"})
