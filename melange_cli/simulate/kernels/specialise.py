"""Compile-time specialisation of a numba template on module constants."""

from __future__ import annotations

from types import FunctionType


def specialise(template, name: str, **constants):
    """A copy of the Python function ``template`` whose globals bind ``constants`` (e.g. ``BOX``),
    named ``name`` (its own numba cache entry).  numba reads globals as compile-time constants and
    prunes the branches they decide before typing, so each copy compiles only the code its mode
    runs, as LAMMPS templates a pair style's inner loop on its flags."""
    scope = dict(template.__globals__, **constants)
    fn = FunctionType(template.__code__, scope, name, template.__defaults__, template.__closure__)
    fn.__qualname__ = name
    fn.__module__ = template.__module__
    fn.__doc__ = template.__doc__
    return fn
