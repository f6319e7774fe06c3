"""melange_cli: ice melange freeboard, thickness and buttressing force from DEMs and point clouds.

The Python API (``melange_cli.run``, ``catalog``, ``simulate``, ``load_terminus_config``,
``open_source``, ``RunResult``; :mod:`melange_cli.api`, docs/api.md) is imported on first use,
so ``import melange_cli`` stays cheap. ``melange_cli.simulate`` is the simulator's package,
callable as :func:`melange_cli.api.simulate`.
"""

from .errors import MelangeError

_API = ("RunResult", "catalog", "load_terminus_config", "open_source", "run")

__all__ = ["MelangeError", "__version__", "simulate", *_API]


def __getattr__(name: str):
    # the version is looked up on first use: asking git costs a subprocess that `--help` need not pay
    if name == "__version__":
        from .versions import package_version

        return package_version()
    if name in _API:
        from . import api

        return getattr(api, name)
    if name == "simulate":  # the subpackage, callable as melange_cli.api.simulate
        import importlib

        return importlib.import_module(".simulate", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
