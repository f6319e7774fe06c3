"""The configuration templates shipped with the package: run configs and the terminus template.

In a source checkout they are the repository's ``config/`` folder; an installed wheel carries the
same files in ``<prefix>/share/melange_cli/config`` (pyproject's ``data-files``).
"""

from __future__ import annotations

import shutil
import sysconfig
from pathlib import Path

from ..errors import MelangeError

PATTERNS = ("simulate/*.toml", "termini/TEMPLATE.toml.example")


def templates_dir() -> Path:
    """The folder holding ``simulate/`` and ``termini/`` templates."""
    here = Path(__file__).resolve().parents[2] / "config"
    if (here / "simulate").is_dir():
        return here
    return Path(sysconfig.get_path("data")) / "share" / "melange_cli" / "config"


def list_templates() -> dict[str, Path]:
    """Every template by file name."""
    root = templates_dir()
    found = {p.name: p for pattern in PATTERNS for p in sorted(root.glob(pattern))}
    if not found:
        raise MelangeError("no configuration templates found (is melange_cli installed whole?)", root)
    return found


def copy_templates(names: list[str], out_dir: str | Path, overwrite: bool = False) -> list[Path]:
    """Copy the named templates (all when ``names`` is empty) into ``out_dir``; returns the copies."""
    from .records import OutputSet

    have = list_templates()
    unknown = [n for n in names if n not in have]
    if unknown:
        raise MelangeError(f"no template {', '.join(unknown)}; there are {', '.join(have)}")
    out = Path(out_dir)
    targets = {n: out / n for n in (names or list(have))}
    with OutputSet({n: p for n, p in targets.items()}, overwrite=overwrite) as tmp:
        for n in targets:
            shutil.copyfile(have[n], tmp[n])
    return list(targets.values())
