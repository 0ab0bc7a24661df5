"""A package's public names imported on first use (PEP 562), so that importing one light submodule stays light.

Each package's ``__init__`` says where its public names live instead of
importing them: ``import agents.settings`` (the settings dataclasses that the
``gridnav`` parser reads) then runs ``agents/__init__.py`` without importing
torch, and ``agents.VINPolicy`` or ``from agents import VINPolicy`` imports
:mod:`agents.policy` when first asked for.

>>> import sys
>>> import gridnav_env
>>> "GridMap" in dir(gridnav_env)
True
>>> gridnav_env.GridMap is sys.modules["gridnav_env.grid"].GridMap
True
"""

from __future__ import annotations

import importlib
import sys
from typing import Any, Callable


def lazy_exports(package: str, sources: dict[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of ``package``.

    Args:
        package: the package's ``__name__``.
        sources: each public name and the submodule that defines it, relative (``".policy"``).

    Reading a name of ``sources`` imports its submodule once and keeps the value in the package; any
    other unknown name is an ``AttributeError``, as for a plain module.
    """
    namespace = sys.modules[package].__dict__

    def __getattr__(name: str) -> Any:
        source = sources.get(name)
        if source is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(source, package), name)
        namespace[name] = value  # later reads find it without this function
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *sources})

    return __getattr__, __dir__


__all__ = ["lazy_exports"]
