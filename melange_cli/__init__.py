"""melange_cli: ice melange freeboard, thickness and buttressing force from DEMs and point clouds."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("melange_cli")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
