"""Choosing between a compiled fast path and its Python reference, one rule for every module
that has both (the model, the IMU, the navigation filter, the LQR step, the rotor-state
observer): the compiled one when its extension is built, unless ``XCELL_PURE_PYTHON`` is set
to anything but ``""`` or ``"0"``."""

from __future__ import annotations

import os
from types import ModuleType

#: environment variable that forces every Python reference implementation
PURE_PYTHON_ENV = "XCELL_PURE_PYTHON"


def pure_python_forced() -> bool:
    """True when ``XCELL_PURE_PYTHON`` asks for the Python references."""
    return os.environ.get(PURE_PYTHON_ENV, "") not in ("", "0")


def choose_backend(backend: str, extension: ModuleType | None, name: str) -> str:
    """``"c"`` or ``"python"`` for a requested ``backend`` (``"auto"``, ``"c"``, ``"python"``);
    ``extension`` is the compiled module or None when it is not built, ``name`` its dotted
    name for the error. ValueError for an unknown backend or ``"c"`` without the extension."""
    if backend == "auto":
        return "c" if extension is not None and not pure_python_forced() else "python"
    if backend not in ("c", "python"):
        raise ValueError(f"backend {backend!r}: 'auto', 'c' or 'python'")
    if backend == "c" and extension is None:
        raise ValueError(f"backend 'c': the extension {name} is not built")
    return backend
