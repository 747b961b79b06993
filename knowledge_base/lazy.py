"""A module imported on its first use, not at start-up.

``scipy.special`` costs about 0.3 s of CPU to import beyond numpy (scipy 1.17 pulls in
its array-API layer, numpy.f2py and numpy.ma): 0.43 s for ``import numpy, scipy.special``
against 0.16 s for numpy alone.  Every ``teacher`` command paid it at start-up, including
those that stop at a bad option or only read a store (0.72 s of CPU for such a command
with it, 0.58 s without).  ``special = LazyModule("scipy.special")`` gives a
name that is used exactly like the module; the import happens at the first attribute
read, and each attribute, once read, is a plain attribute of the stand-in.
"""

from __future__ import annotations

import importlib


class LazyModule:
    """Stands in for the module ``name`` until an attribute of it is first read."""

    def __init__(self, name: str):
        self.__name = name

    def __getattr__(self, attr: str):
        # Only called for attributes not yet copied here: import, copy, return.
        value = getattr(importlib.import_module(self.__name), attr)
        setattr(self, attr, value)
        return value

    def __repr__(self) -> str:
        return f"<{self.__name}, imported on first use>"
