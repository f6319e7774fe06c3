"""3-D discrete element model of cubic icebergs pushed by an advancing terminus (paper §1.4, §3.4-3.5).

The package is also the API function: ``melange_cli.simulate(config, **overrides)`` calls
:func:`melange_cli.api.simulate` (a function could not take the package's name, which the
import system sets on ``melange_cli`` whenever a module of it is imported).
"""

import sys
from types import ModuleType


class _CallablePackage(ModuleType):
    """This package, callable as :func:`melange_cli.api.simulate`."""

    def __call__(self, config, **overrides):
        """Run the model: :func:`melange_cli.api.simulate` (returns the run as an xarray
        Dataset)."""
        from ..api import simulate

        return simulate(config, **overrides)


sys.modules[__name__].__class__ = _CallablePackage
