"""The REST API of millstab (FastAPI): :func:`create_app`."""

from .app import create_app

__all__ = ["create_app"]
