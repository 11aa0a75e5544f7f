"""thermopt's web service: REST API, SQLite store, background jobs, event streams, 3D viewer.

Start it with ``thermopt serve`` (settings from ``THERMOPT_*`` environment variables).
"""

from .app import create_app
from .settings import Settings

__all__ = ["Settings", "create_app"]
