"""The Terrex HTTP service (FastAPI): adapts the cores' public APIs, adds no science.

``create_app(Settings(...))`` builds the ASGI app; ``terrex serve`` runs it with uvicorn.
Both names are imported on first use: an OMPL worker process imports only the modules of
its task (app.service.plan_answers), not the web stack.
"""

from importlib import import_module

_LAZY = {"create_app": "app.service.app", "Settings": "app.service.settings"}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'app.service' has no attribute {name!r}")


__all__ = ["Settings", "create_app"]
