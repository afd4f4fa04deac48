"""Module attributes that load on first use (PEP 562), for ehdjax's public faces."""

from __future__ import annotations

import importlib
import sys


def lazy_names(module_name: str, exports: dict, cache: bool):
    """``(__getattr__, __dir__)`` for the module ``module_name``, whose names ``exports``
    maps to the ehdjax submodules that define them (``"_physics.grid"``). With ``cache``
    a name found once is kept in the module; without it every look-up goes to the
    defining module (what a test patches there, every caller then sees)."""
    module = sys.modules[module_name]

    def __getattr__(name: str):
        source = exports.get(name)
        if source is None:
            raise AttributeError(f"module {module_name!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"ehdjax.{source}"), name)
        if cache:
            setattr(module, name, value)  # later look-ups skip this function
        return value

    def __dir__():
        return sorted(set(vars(module)) | set(exports))

    return __getattr__, __dir__
