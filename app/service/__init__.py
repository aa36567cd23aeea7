"""The Terrex HTTP service (FastAPI): adapts the cores' public APIs, adds no science.

``create_app(Settings(...))`` builds the ASGI app; ``terrex serve`` runs it with uvicorn.
"""

from app.service.app import create_app
from app.service.settings import Settings

__all__ = ["Settings", "create_app"]
