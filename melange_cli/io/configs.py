"""Reading TOML configuration files."""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..config import TerminusConfig, terminus_config_from_dict
from ..errors import MelangeError


def read_toml(path: str | Path, what: str = "config") -> dict:
    """Parse a TOML file, with a one-line error naming the file."""
    p = Path(path)
    if not p.exists():
        raise MelangeError(f"{what} file not found", p)
    try:
        return tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MelangeError(f"not valid TOML: {exc}", p) from None


def read_terminus_config(path: str | Path) -> TerminusConfig:
    """Load and validate ``config/termini/<id>.toml`` (paths relative to the file)."""
    p = Path(path)
    return terminus_config_from_dict(read_toml(p, "terminus config"), p.parent.resolve(), str(p))
