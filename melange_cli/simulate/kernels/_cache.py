"""The numba cache folder of each kernel module, keyed by the sources its compiled code comes from.

numba checks a cached kernel against its own file only, yet it compiles the numba functions a
kernel calls from other modules (inlined or linked) into that kernel.  Each kernel module therefore
caches under ``<cache root>/kernels.<module>-<digest>`` (:mod:`melange_cli.jitcache`), the digest
taken over its own file and every module it takes compiled code from, directly or through others
(:data:`IMPORTS`), and over the state records' module, whose field order the compiled code bakes
in: an edit of ``fix_wall.py`` recompiles the wall and step kernels, not the neighbour list or the
pair kernels.
"""

from __future__ import annotations

from pathlib import Path

from ... import jitcache

_HERE = Path(__file__).parent

# module -> the modules it imports numba code or compile-time constants from (tests check this
# against the modules' imports)
IMPORTS: dict[str, tuple[str, ...]] = {
    "params": (),
    "state": (),
    "specialise": (),
    "threads": ("specialise",),
    "boxgeom": (),  # melange_cli/simulate/boxgeom.py
    "contact": ("specialise",),
    "neighbor": ("contact", "threads"),
    "pair_sphere": ("contact", "params", "specialise", "threads"),
    "pair_box": ("boxgeom", "contact", "params", "threads"),
    "fix_wall": ("boxgeom", "contact", "params", "specialise", "state"),
    "fix_buoyancy": ("contact", "params", "threads"),
    "fix_viscous": ("params",),
    "integrate": (
        "contact", "fix_buoyancy", "fix_viscous", "fix_wall", "neighbor", "pair_box", "pair_sphere", "params",
        "specialise", "threads",
    ),  # fmt: skip
}

# the state records every kernel takes (:mod:`.state`): in every module's key, imported or not
RECORDS_MODULE = "state"


def source_file(module: str) -> Path:
    """The file of a module named in :data:`IMPORTS`."""
    return _HERE.parent / "boxgeom.py" if module == "boxgeom" else _HERE / f"{module}.py"


def sources(module: str) -> tuple[Path, ...]:
    """The module's file, then those of every module it depends on, directly or not, and of the
    state records (sorted)."""
    seen: set[str] = {RECORDS_MODULE}
    todo = [*IMPORTS[module], *IMPORTS[RECORDS_MODULE]]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(IMPORTS[m])
    return (source_file(module), *(source_file(m) for m in sorted(seen - {module})))


def begin(module: str) -> str:
    """:func:`melange_cli.jitcache.begin` for the kernels of ``module`` defined from now on."""
    return jitcache.begin(f"kernels.{module}", *sources(module))


end = jitcache.end
