"""stable_ds_ros: stable movement primitives learned with data-driven Lyapunov candidates."""
from __future__ import annotations

import importlib

__version__ = "0.1.0"


def lazy_exports(package: str, home: dict[str, str], namespace: dict):
    """The ``__getattr__`` and ``__dir__`` (PEP 562) of a package whose public names are
    imported on first use: ``home`` maps each name to the submodule of ``package`` that holds
    it; a loaded name is kept in the package's ``namespace`` (its ``globals()``)."""

    def __getattr__(name: str):
        module = home.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{module}", package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(home))

    return __getattr__, __dir__
