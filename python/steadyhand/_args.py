"""Checks on the arguments of the package's functions, so that a wrong type is a ``TypeError``
naming the argument and saying what it takes (not the extension's "'None' is not an
instance of 'str'"). Values are still checked by the Rust core, which names the field."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ._scenario_base import _integer, _is_real, _opt_real


def compensator(arg: str, v: object) -> str:
    """One compensator name (``"mmsp"``, ``"none"``, ...)."""
    if not isinstance(v, str):
        raise TypeError(
            f"{arg} must be a compensator name such as 'mmsp' (see steadyhand.compensators()), "
            f"got {type(v).__name__} {v!r}"
        )
    return v


def compensators(arg: str, v: object) -> list[str] | None:
    """None (all of them), one name, or a sequence of names."""
    if v is None:
        return None
    if isinstance(v, str):
        return [v]
    if not isinstance(v, Sequence):
        raise TypeError(
            f"{arg} must be a compensator name or a list of names (got {type(v).__name__})"
        )
    return [compensator(f"{arg}[{i}]", x) for i, x in enumerate(v)]


integer = _integer
"""An integer (not a bool, not a float with an integral value)."""


optional_number = _opt_real
"""None, or a real number."""


def number_pair(arg: str, v: object, names: str) -> tuple[float, float] | None:
    """None, or two real numbers (``names`` says which, e.g. ``"(K_h, B_h)"``)."""
    if v is None:
        return None
    items: Any = v
    if (
        isinstance(v, (str, bytes))
        or not isinstance(v, Sequence)
        or len(items) != 2
        or not all(_is_real(x) for x in items)
    ):
        raise TypeError(f"{arg} must be {names}: two numbers (got {v!r})")
    return float(items[0]), float(items[1])
