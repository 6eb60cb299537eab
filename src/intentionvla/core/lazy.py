"""Lazy package exports: `from intentionvla.model import load_policy` imports the submodule
that defines it on first use, so importing one light submodule (a CLI's, a config's) does
not load the whole model stack (transformers, torch models) behind the package."""
from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]) -> Callable[[str], Any]:
    """{name: submodule} -> the package's module-level __getattr__ (PEP 562)."""

    def __getattr__(name: str) -> Any:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{exports[name]}"), name)

    return __getattr__
