"""Finding SUMO and starting it through libsumo (in-process) or traci (a socket)."""

from __future__ import annotations

import importlib
import os
import shutil
from pathlib import Path
from types import ModuleType

INSTALL_HINT = 'pip install -e ".[sumo]"  (eclipse-sumo, libsumo, sumolib, traci; about 800 MB)'


def sumo_home() -> Path | None:
    """SUMO_HOME, or the directory of the `eclipse-sumo` wheel."""
    if os.environ.get("SUMO_HOME"):
        return Path(os.environ["SUMO_HOME"])
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError:
        return None
    return Path(sumo.SUMO_HOME)


def binary(name: str = "sumo") -> str:
    """Path of a SUMO program (sumo, netconvert, netgenerate)."""
    home = sumo_home()
    if home is not None and (home / "bin" / name).is_file():
        return str(home / "bin" / name)
    found = shutil.which(name)
    if found:
        return found
    raise RuntimeError(f"SUMO's {name!r} was not found; install it: {INSTALL_HINT}")


def missing_reason(backend: str = "libsumo") -> str | None:
    """None when SUMO can run here with `backend`; else why not (for skips and errors)."""
    try:
        binary("sumo")
        binary("netconvert")
    except RuntimeError as e:
        return str(e)
    for name in ("sumolib", backend):
        try:
            importlib.import_module(name)
        except ImportError as e:
            return f"the Python package {name!r} is not installed ({e}); {INSTALL_HINT}"
    return None


def backend_module(backend: str) -> ModuleType:
    """`libsumo` (SUMO inside this process: fast, one simulation at a time) or `traci`."""
    if backend not in ("libsumo", "traci"):
        raise ValueError(f"backend must be libsumo or traci, not {backend!r}")
    reason = missing_reason(backend)
    if reason:
        raise RuntimeError(reason)
    return importlib.import_module(backend)
