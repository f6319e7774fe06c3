"""melange_cli: ice melange freeboard, thickness and buttressing force from DEMs and point clouds."""


def __getattr__(name: str) -> str:
    # the version is looked up on first use: asking git costs a subprocess that `--help` need not pay
    if name == "__version__":
        from .versions import package_version

        return package_version()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
