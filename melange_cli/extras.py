"""Optional dependencies: installed with the extras of the commands that need them."""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import MelangeError

# the top-level module -> the extra that installs it (pyproject.toml's optional-dependencies)
EXTRA_OF = {"laspy": "points", "lazrs": "points", "h5py": "points", "distributed": "dask",
            "xarray": "simulate", "pyTMD": "tides"}  # fmt: skip


def require(module: str, what: str) -> ModuleType:
    """Import ``module``, or stop with one line naming ``what`` needs it and the extra to install."""
    try:
        return importlib.import_module(module)
    except ImportError:
        top = module.split(".")[0]
        raise MelangeError(f"{what} needs {top}: pip install 'melange_cli[{EXTRA_OF[top]}]'") from None
