"""What the scenario classes are made of: the coercions a field applies when it is set, the
common base :class:`_Node` and the conversions to and from the data the Rust core reads.

The classes themselves are generated from the scenario format's JSON Schema
(``_scenario_types.py``, see ``python/tools/gen_scenario.py``); :mod:`._scenario` adds the
:class:`Scenario` methods on top.
"""

from __future__ import annotations

import copy
import numbers
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, Self, TypeAlias, Union

import numpy as np
from numpy.typing import NDArray

from . import _native
from ._native import Error

FloatArray: TypeAlias = NDArray[np.float64]
"""A numpy array of float64."""

VectorLike: TypeAlias = Union[Sequence[float], NDArray[Any]]
"""One value per degree of freedom: a list/tuple of numbers or a 1-D array."""

ArrayLike1D: TypeAlias = Union[Sequence[float], NDArray[Any]]
"""One value per step: a list/tuple of numbers or a 1-D array."""

PointsLike: TypeAlias = Union[Sequence[Sequence[float]], NDArray[Any]]
"""``[time, delay]`` rows: a list of pairs or an array of shape (n, 2)."""

# Type checks / conversions used when a field is set. `label` is `Class.field` for messages.


def _is_real(v: object) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _real(label: str, v: object) -> float:
    if not _is_real(v):
        raise TypeError(f"{label} must be a number (got {v!r})")
    return float(v)  # type: ignore[arg-type]


def _integer(label: str, v: object) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
        raise TypeError(f"{label} must be an integer (got {v!r})")
    return int(v)


def _text(label: str, v: object) -> str:
    if not isinstance(v, str):
        raise TypeError(f"{label} must be a string (got {v!r})")
    return v


def _boolean(label: str, v: object) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise TypeError(f"{label} must be True or False (got {v!r})")
    return bool(v)


def _choice(*names: str) -> Callable[[str, object], str]:
    """The coercion of a field holding one of ``names`` (a string enum of the format)."""

    def coerce(label: str, v: object) -> str:
        if not isinstance(v, str) or v not in names:
            raise Error(f"{label} must be one of {', '.join(map(repr, names))} (got {v!r})")
        return v

    return coerce


def _float_array(label: str, v: object, ndim: int) -> FloatArray:
    if isinstance(v, (str, bytes, Mapping)):
        raise TypeError(f"{label} must be an array of numbers (got {type(v).__name__})")
    try:
        arr = np.array(v, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{label} must be an array of numbers ({e})") from None
    if ndim == 2 and arr.size == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != ndim:
        raise Error(f"{label} must be a {ndim}-D array (got shape {arr.shape})")
    return arr


def _array(label: str, v: object) -> FloatArray:
    return _float_array(label, v, 1)


def _points(label: str, v: object) -> FloatArray:
    arr = _float_array(label, v, 2)
    if arr.shape[1] != 2:
        raise Error(f"{label} must have shape (n, 2): [time, delay] rows (got {arr.shape})")
    return arr


def _vector(label: str, v: object) -> list[float]:
    return [float(x) for x in _array(label, v)]


def _opt_real(label: str, v: object) -> float | None:
    return None if v is None else _real(label, v)


def _from_mapping(label: str, cls: type[Any], data: Mapping[str, Any]) -> Any:
    kwargs = {k: v for k, v in data.items() if k != "kind"}
    try:
        return cls(**kwargs)
    except TypeError as e:
        # e.g. an unknown or missing field: say where
        msg = re.sub(r"^.*?__init__\(\) ", "", str(e))
        raise Error(f"{label}: {msg}") from None


def _tagged(label: str, kinds: Mapping[str, type[Any]], data: Mapping[str, Any], what: str) -> Any:
    kind = data.get("kind")
    cls = kinds.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise Error(
            f"{label}.kind: unknown {what} kind {kind!r} (expected one of: {', '.join(kinds)})"
        )
    return _from_mapping(label, cls, data)


def _node_coercer(cls: type[Any], *also: type[Any]) -> Callable[[str, object], Any]:
    """The field coercion for a field holding a ``cls``: a ``cls`` as is, a mapping of its
    fields, or an instance of one of ``also`` (converted through its fields)."""

    def coerce(label: str, v: object) -> Any:
        if isinstance(v, cls):
            return v
        if isinstance(v, Mapping):
            return _from_mapping(label, cls, v)
        if also and isinstance(v, also):
            return _from_mapping(label, cls, v._to_data())
        article = "an" if cls.__name__[0] in "AEIO" else "a"  # a User, an Environment
        raise TypeError(f"{label} must be {article} {cls.__name__} (got {type(v).__name__})")

    return coerce


def _list_of(conv: Callable[[str, Any], Any], what: str) -> Callable[[str, object], list[Any]]:
    """The coercion of a field holding a list of ``what``, each item coerced by ``conv``."""

    def coerce(label: str, v: object) -> list[Any]:
        if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, (Sequence, np.ndarray)):
            raise TypeError(f"{label} must be a list of {what} (got {type(v).__name__})")
        return [conv(f"{label}[{i}]", x) for i, x in enumerate(v)]

    return coerce


def _optional(conv: Callable[[str, Any], Any]) -> Callable[[str, Any], Any]:
    """``conv``, letting None through (a field that is not set)."""
    return lambda label, v: None if v is None else conv(label, v)


def _plain(v: Any) -> Any:
    """Converts data to JSON-compatible values (arrays → lists)."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _data(v: Any) -> Any:
    """Converts a field value to the data handed to the Rust side (arrays are kept)."""
    if isinstance(v, _Node):
        return v._to_data()
    if isinstance(v, Mapping):
        return {k: _data(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_data(x) for x in v]
    return v


def _short_repr(v: Any) -> str:
    if isinstance(v, np.ndarray):
        text = " ".join(
            np.array2string(
                v, threshold=6, edgeitems=2, separator=", ", suppress_small=True
            ).split()
        )
        return f"array({text}, shape={v.shape})" if v.size > 6 else f"array({text})"
    return repr(v)


class _Node:
    """Base of the scenario classes: each field (``_FIELDS``) is a property whose setter
    coerces the value (type checks only: the Rust core validates the values) and stores it in
    ``_values``; plus data conversion, equality and a short repr."""

    _TABLE: ClassVar[str] = ""
    """The Rust type (the schema's table) the class was generated from."""
    _KIND: ClassVar[str | None] = None
    _FIELDS: ClassVar[tuple[str, ...]] = ()
    _values: dict[str, Any]

    def __new__(cls, *args: Any, **kwargs: Any) -> Self:
        self = super().__new__(cls)
        object.__setattr__(self, "_values", {})
        return self

    @classmethod
    def _fields(cls) -> tuple[str, ...]:
        return cls._FIELDS

    def __setattr__(self, name: str, value: Any) -> None:
        if not name.startswith("_") and name not in self._FIELDS:
            raise AttributeError(
                f"{type(self).__name__} has no field {name!r} "
                f"(fields: {', '.join(self._FIELDS)})"
            )
        object.__setattr__(self, name, value)

    def _label(self, name: str) -> str:
        """How errors name field ``name``: ``Class.field``."""
        return f"{type(self).__name__}.{name}"

    def _to_data(self) -> dict[str, Any]:
        out: dict[str, Any] = {} if self._KIND is None else {"kind": self._KIND}
        for name in self._fields():
            v = self._values.get(name)
            if v is not None:
                out[name] = _data(v)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The object as JSON-compatible data (the scenario file format; arrays as lists)."""
        return _plain(self._to_data())  # type: ignore[no-any-return]

    def copy(self) -> Self:
        """A deep copy."""
        return copy.deepcopy(self)

    def __eq__(self, other: object) -> bool:
        if type(self) is not type(other):
            return NotImplemented
        assert isinstance(other, _Node)
        return bool(self.to_dict() == other.to_dict())

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        args = ", ".join(f"{n}={_short_repr(self._values.get(n))}" for n in self._fields())
        return f"{type(self).__name__}({args})"


class _Delay(_Node):
    """What every delay profile can say about itself."""

    def max_rate(self, dt: float | None = None) -> float:
        """The largest rate τ̇ of the profile (dimensionless): the paper's stability argument
        (eq. 8) assumes τ̇ < 1. ``dt`` is the step of a :class:`PerStepDelay` without its own
        (for a scenario's delays, :attr:`Scenario.warnings` knows the step). Raises Error for
        an invalid profile."""
        return float(_native.delay_rate(self._to_data(), dt))

    def is_causal(self, dt: float | None = None) -> bool:
        """Whether τ̇ < 1 everywhere (:meth:`max_rate`): samples then never overtake each
        other. A non-causal profile is still simulated (newest wins)."""
        return self.max_rate(dt) < 1.0
