"""The installed distribution's version (``importlib.metadata``), or the compiled
kernel's when the package runs from a source tree that pip did not install."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__ = version("jbr")
except PackageNotFoundError:  # pragma: no cover - a source tree on sys.path
    from ._core import __version__
