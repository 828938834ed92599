"""Scenarios as Python objects.

A :class:`Scenario` is a tree of small classes mirroring the scenario file format of the Rust
core (``crates/steadyhand-core/src/scenario.rs``): device and model (:class:`MassDamper`), the
operator (:class:`ForceOperator` or :class:`ImpedanceOperator`, driven by a signal), the virtual
environment (:class:`Environment`: :class:`Coupling`, :class:`Probe`, :class:`Wall` list) and the
two channel delays (:class:`Delays`, each a delay profile).

Every field is a plain attribute, readable and settable (``s.device.mass = 0.3``,
``s.delays.tau1 = 0.5``, ``s.delays.tau1 = np.full(s.steps, 0.5)``). Setting a field checks
its *type* at once; the *values* are validated by the Rust core when the scenario is used
(:meth:`Scenario.validate`, :func:`steadyhand.simulate`, :meth:`Scenario.to_toml` ...), which
raises :class:`steadyhand.Error` (a ``ValueError``) naming the field and the constraint, e.g.
``device.mass must be positive and finite (got -0.2)``.

Arrays with one value per step: a numpy array (or list) given where a delay profile or an
operator signal is expected becomes a :class:`PerStepDelay` / :class:`SampledSignal` without its
own ``dt``, meaning "one value per simulation step"; such an array must have exactly
:attr:`Scenario.steps` values.
"""

from __future__ import annotations

import copy
import json
import numbers
import os
import re
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, Literal, Self, TypeAlias, Union

import numpy as np
from numpy.typing import NDArray

from . import _native
from ._native import Error

FloatArray: TypeAlias = NDArray[np.float64]
"""A numpy array of float64."""

CompensatorName: TypeAlias = Literal["none", "smith", "wave", "tdpa", "mmsp"]
"""A compensator's name (:func:`steadyhand.compensators`), so that a typo fails type checking;
at run time an unknown name raises :class:`steadyhand.Error`."""

OperatorKind: TypeAlias = Literal["force", "impedance"]
"""The ``kind`` of an operator in the scenario format: :class:`ForceOperator` (a force F_h)
or :class:`ImpedanceOperator` (a hand pulling toward a target)."""

VectorLike: TypeAlias = Union[Sequence[float], NDArray[Any]]
"""One value per degree of freedom: a list/tuple of numbers or a 1-D array."""

ArrayLike1D: TypeAlias = Union[Sequence[float], NDArray[Any]]
"""One value per step: a list/tuple of numbers or a 1-D array."""

__all__ = [
    "ArrayLike1D",
    "CompensatorName",
    "ConstantDelay",
    "ConstantSignal",
    "Coupling",
    "DelayLike",
    "DelayProfile",
    "Delays",
    "Environment",
    "FloatArray",
    "ForceOperator",
    "ImpedanceOperator",
    "MassDamper",
    "Operator",
    "OperatorKind",
    "PerStepDelay",
    "PiecewiseLinearDelay",
    "Probe",
    "RampSignal",
    "SampledSignal",
    "Scenario",
    "ScenarioWarning",
    "Signal",
    "SignalLike",
    "User",
    "SinusoidDelay",
    "SinusoidSignal",
    "StepSignal",
    "VectorLike",
    "Wall",
]

# ---------------------------------------------------------------------------------------------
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


def _opt_vector(label: str, v: object) -> list[float] | None:
    return None if v is None else _vector(label, v)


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


def _node_coercer(cls: type[Any]) -> Callable[[str, object], Any]:
    """The field coercion for a field holding a ``cls``: a ``cls`` as is, or a mapping of its
    fields."""

    def coerce(label: str, v: object) -> Any:
        if isinstance(v, cls):
            return v
        if isinstance(v, Mapping):
            return _from_mapping(label, cls, v)
        article = "an" if cls.__name__[0] in "AEIO" else "a"  # a User, an Environment
        raise TypeError(f"{label} must be {article} {cls.__name__} (got {type(v).__name__})")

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
    """Base of the scenario classes: typed attribute setting, data conversion, equality."""

    _KIND: ClassVar[str | None] = None
    _COERCE: ClassVar[Mapping[str, Callable[[str, Any], Any]]] = {}
    _FIELDS: ClassVar[tuple[str, ...] | None] = None

    @classmethod
    def _fields(cls) -> tuple[str, ...]:
        if cls._FIELDS is not None:
            return cls._FIELDS
        return tuple(f.name for f in fields(cls))  # type: ignore[arg-type]

    def __setattr__(self, name: str, value: Any) -> None:
        if name.startswith("_"):
            object.__setattr__(self, name, value)
            return
        names = self._fields()
        if name not in names:
            raise AttributeError(
                f"{type(self).__name__} has no field {name!r} (fields: {', '.join(names)})"
            )
        conv = self._COERCE.get(name)
        if conv is not None:
            value = conv(f"{type(self).__name__}.{name}", value)
        object.__setattr__(self, name, value)

    def _to_data(self) -> dict[str, Any]:
        out: dict[str, Any] = {} if self._KIND is None else {"kind": self._KIND}
        for name in self._fields():
            v = getattr(self, name)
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
        args = ", ".join(f"{n}={_short_repr(getattr(self, n))}" for n in self._fields())
        return f"{type(self).__name__}({args})"


# ---------------------------------------------------------------------------------------------
# Device, environment


@dataclass(eq=False, repr=False)
class MassDamper(_Node):
    """A linear device model ``M ẍ + B ẋ = u``: apparent mass M (kg, > 0) and viscous friction
    B (N·s/m, ≥ 0). Used for the real device (plant) and for the compensator's model M̂, B̂."""

    mass: float
    friction: float
    _COERCE = {"mass": _real, "friction": _real}


@dataclass(eq=False, repr=False)
class Coupling(_Node):
    """Virtual coupling ``C(s) = K_c + B_c·s`` between the reference x_mr and the probe:
    stiffness K_c (N/m, ≥ 0) and damping B_c (N·s/m, ≥ 0). Adams–Hannaford passivity of the
    sampled coupling wants ``B_c ≥ K_c·dt/2`` (documented, not enforced)."""

    stiffness: float
    damping: float
    _COERCE = {"stiffness": _real, "damping": _real}


@dataclass(eq=False, repr=False)
class Probe(_Node):
    """The probe (virtual pen) touched through the coupling: mass m_e (kg, > 0) and damping to
    ground b_e (N·s/m, ≥ 0)."""

    mass: float
    damping: float
    _COERCE = {"mass": _real, "damping": _real}


@dataclass(eq=False, repr=False)
class Wall(_Node):
    """A unilateral wall (half-space): ``position`` is a point on its surface (m) and ``normal``
    its outward normal (into free space), one component per DOF; stiffness K_e (N/m, ≥ 0) and
    damping B_e (N·s/m, ≥ 0). It only ever pushes."""

    position: list[float]
    normal: list[float]
    stiffness: float
    damping: float = 0.0
    _COERCE = {"position": _vector, "normal": _vector, "stiffness": _real, "damping": _real}


_wall: Callable[[str, object], Wall] = _node_coercer(Wall)


def _walls(label: str, v: object) -> list[Wall]:
    if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, (Sequence, np.ndarray)):
        raise TypeError(f"{label} must be a list of Wall (got {type(v).__name__})")
    return [_wall(f"{label}[{i}]", w) for i, w in enumerate(v)]


_coupling: Callable[[str, object], Coupling] = _node_coercer(Coupling)


_probe: Callable[[str, object], Probe] = _node_coercer(Probe)


@dataclass(eq=False, repr=False)
class Environment(_Node):
    """The virtual environment: coupling, probe and walls (none = free space). The defaults are
    the presets' coupling (K_c = 1000 N/m, B_c = 10 N·s/m) and probe (m_e = 0.02 kg,
    b_e = 0.5 N·s/m), in free space."""

    coupling: Coupling = field(default_factory=lambda: Coupling(1000.0, 10.0))
    probe: Probe = field(default_factory=lambda: Probe(0.02, 0.5))
    walls: list[Wall] = field(default_factory=list)
    _COERCE = {"coupling": _coupling, "probe": _probe, "walls": _walls}


# ---------------------------------------------------------------------------------------------
# Delay profiles


def _native_warnings(s: Scenario) -> list[str]:
    """The scenario's warnings, or none if it is invalid (a view must not raise)."""
    try:
        return list(_native.validate(s._to_data()))
    except (Error, TypeError):
        return []


class ScenarioWarning(UserWarning):
    """A scenario that is valid but breaks an assumption of the paper (today: a non-causal
    delay, τ̇ ≥ 1 somewhere). The run is still simulated; :attr:`Scenario.warnings` lists
    them, and :meth:`Scenario.validate` and :func:`steadyhand.simulate` warn with this
    category."""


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


@dataclass(eq=False, repr=False)
class ConstantDelay(_Delay):
    """τ(t) = ``delay`` seconds for all t."""

    delay: float
    _KIND = "constant"
    _COERCE = {"delay": _real}


@dataclass(eq=False, repr=False)
class PiecewiseLinearDelay(_Delay):
    """Linear interpolation between ``[time, delay]`` knots (seconds), an array of shape (n, 2)
    with strictly increasing times; held constant before the first and after the last knot."""

    points: FloatArray
    _KIND = "piecewise-linear"
    _COERCE = {"points": _points}


@dataclass(eq=False, repr=False)
class SinusoidDelay(_Delay):
    """τ(t) = ``mean + amplitude·sin(2π t / period + phase)`` (seconds; radians for phase);
    ``mean − |amplitude|`` must be ≥ 0."""

    mean: float
    amplitude: float
    period: float
    phase: float = 0.0
    _KIND = "sinusoid"
    _COERCE = {"mean": _real, "amplitude": _real, "period": _real, "phase": _real}


@dataclass(eq=False, repr=False)
class PerStepDelay(_Delay):
    """One delay (s) per step: ``values[k]`` applies to samples sent in ``[k·dt, (k+1)·dt)``.
    With ``dt=None`` (the default) the step is the scenario's and the array must have exactly
    one value per simulation step; with an explicit ``dt`` any length is allowed and the last
    value holds after the end."""

    values: FloatArray
    dt: float | None = None
    _KIND = "per-step"
    _COERCE = {"values": _array, "dt": _opt_real}


DelayProfile: TypeAlias = Union[ConstantDelay, PiecewiseLinearDelay, SinusoidDelay, PerStepDelay]
"""Any delay profile."""

DelayLike: TypeAlias = Union[DelayProfile, float, Sequence[float], NDArray[Any]]
"""What a delay field accepts: a profile, a number of seconds (constant delay) or an array with
one delay per step (:class:`PerStepDelay`)."""

_DELAY_KINDS: dict[str, type[Any]] = {
    "constant": ConstantDelay,
    "piecewise-linear": PiecewiseLinearDelay,
    "sinusoid": SinusoidDelay,
    "per-step": PerStepDelay,
}


def _delay(label: str, v: object) -> DelayProfile:
    if isinstance(v, (ConstantDelay, PiecewiseLinearDelay, SinusoidDelay, PerStepDelay)):
        return v
    if isinstance(v, Mapping):
        return _tagged(label, _DELAY_KINDS, v, "delay profile")  # type: ignore[no-any-return]
    if _is_real(v):
        return ConstantDelay(float(v))  # type: ignore[arg-type]
    if isinstance(v, (np.ndarray, list, tuple)):
        return PerStepDelay(_array(label, v))
    raise TypeError(
        f"{label} must be a delay profile, a number of seconds or an array with one delay per "
        f"step (got {type(v).__name__})"
    )


class Delays(_Node):
    """The two channel delays: ``tau1`` (device → VE) and ``tau2`` (VE → device). Each accepts a
    delay profile, a number of seconds (:class:`ConstantDelay`) or an array with one delay per
    step (:class:`PerStepDelay`)."""

    _FIELDS = ("tau1", "tau2")

    def __init__(self, tau1: DelayLike = 0.0, tau2: DelayLike = 0.0) -> None:
        self.tau1 = tau1
        self.tau2 = tau2

    @property
    def tau1(self) -> DelayProfile:
        """τ1(t): device → VE."""
        return self._tau1

    @tau1.setter
    def tau1(self, value: DelayLike) -> None:
        self._tau1 = _delay("Delays.tau1", value)

    @property
    def tau2(self) -> DelayProfile:
        """τ2(t): VE → device."""
        return self._tau2

    @tau2.setter
    def tau2(self, value: DelayLike) -> None:
        self._tau2 = _delay("Delays.tau2", value)


_delays: Callable[[str, object], Delays] = _node_coercer(Delays)


# ---------------------------------------------------------------------------------------------
# Signals and operators


@dataclass(eq=False, repr=False)
class ConstantSignal(_Node):
    """``value`` for all t."""

    value: float
    _KIND = "constant"
    _COERCE = {"value": _real}


@dataclass(eq=False, repr=False)
class SinusoidSignal(_Node):
    """``offset + amplitude·sin(2π·frequency·t + phase)`` (frequency in Hz, phase in rad)."""

    amplitude: float
    frequency: float
    phase: float = 0.0
    offset: float = 0.0
    _KIND = "sinusoid"
    _COERCE = {"amplitude": _real, "frequency": _real, "phase": _real, "offset": _real}


@dataclass(eq=False, repr=False)
class StepSignal(_Node):
    """0 before ``at`` seconds, ``amplitude`` from then on."""

    amplitude: float
    at: float
    _KIND = "step"
    _COERCE = {"amplitude": _real, "at": _real}


@dataclass(eq=False, repr=False)
class RampSignal(_Node):
    """0 before ``start``, rising with ``slope`` per second for ``duration`` seconds, then
    held."""

    slope: float
    start: float
    duration: float
    _KIND = "ramp"
    _COERCE = {"slope": _real, "start": _real, "duration": _real}


@dataclass(eq=False, repr=False)
class SampledSignal(_Node):
    """One value per step (zero-order hold). With ``dt=None`` (the default) the step is the
    scenario's and the array must have exactly one value per simulation step; with an explicit
    ``dt`` any length is allowed and the last value holds afterwards."""

    values: FloatArray
    dt: float | None = None
    _KIND = "sampled"
    _COERCE = {"values": _array, "dt": _opt_real}


Signal: TypeAlias = Union[ConstantSignal, SinusoidSignal, StepSignal, RampSignal, SampledSignal]
"""Any scalar time signal (a force profile in N or a trajectory in m)."""

SignalLike: TypeAlias = Union[Signal, float, Sequence[float], NDArray[Any]]
"""What a signal field accepts: a signal, a number (:class:`ConstantSignal`) or an array with one
value per step (:class:`SampledSignal`)."""

_SIGNAL_KINDS: dict[str, type[Any]] = {
    "constant": ConstantSignal,
    "sinusoid": SinusoidSignal,
    "step": StepSignal,
    "ramp": RampSignal,
    "sampled": SampledSignal,
}


def _signal(label: str, v: object) -> Signal:
    if isinstance(v, (ConstantSignal, SinusoidSignal, StepSignal, RampSignal, SampledSignal)):
        return v
    if isinstance(v, Mapping):
        return _tagged(label, _SIGNAL_KINDS, v, "signal")  # type: ignore[no-any-return]
    if _is_real(v):
        return ConstantSignal(float(v))  # type: ignore[arg-type]
    if isinstance(v, (np.ndarray, list, tuple)):
        return SampledSignal(_array(label, v))
    raise TypeError(
        f"{label} must be a signal, a number or an array with one value per step "
        f"(got {type(v).__name__})"
    )


class ForceOperator(_Node):
    """A pure force input ``F_h(t) = signal(t) · direction`` (paper eq. 3). ``direction`` has one
    component per DOF (not normalized: it scales); ``None`` means the first axis."""

    _KIND = "force"
    _FIELDS = ("signal", "direction")

    @property
    def kind(self) -> OperatorKind:
        """``"force"``: the operator's ``kind`` in the scenario format."""
        return "force"
    _COERCE = {"direction": _opt_vector}
    direction: list[float] | None

    def __init__(self, signal: SignalLike, direction: VectorLike | None = None) -> None:
        self.signal = signal
        self.direction = direction  # type: ignore[assignment]

    @property
    def signal(self) -> Signal:
        """Force magnitude (N) over time."""
        return self._signal

    @signal.setter
    def signal(self, value: SignalLike) -> None:
        self._signal = _signal("ForceOperator.signal", value)


class ImpedanceOperator(_Node):
    """A hand pulling the device toward ``x_d(t) = origin + target(t)·direction`` through a
    spring-damper: ``F_h = K_h (x_d − x_m) + B_h (ẋ_d − ẋ_m)`` (stiffness K_h in N/m, damping
    B_h in N·s/m, both ≥ 0). ``direction`` defaults to the first axis, ``origin`` to zero."""

    _KIND = "impedance"

    @property
    def kind(self) -> OperatorKind:
        """``"impedance"``: the operator's ``kind`` in the scenario format."""
        return "impedance"
    _FIELDS = ("stiffness", "damping", "target", "direction", "origin")
    _COERCE = {
        "stiffness": _real,
        "damping": _real,
        "direction": _opt_vector,
        "origin": _opt_vector,
    }
    stiffness: float
    damping: float
    direction: list[float] | None
    origin: list[float] | None

    def __init__(
        self,
        stiffness: float,
        damping: float,
        target: SignalLike,
        direction: VectorLike | None = None,
        origin: VectorLike | None = None,
    ) -> None:
        self.stiffness = stiffness
        self.damping = damping
        self.target = target
        self.direction = direction  # type: ignore[assignment]
        self.origin = origin  # type: ignore[assignment]

    @property
    def target(self) -> Signal:
        """Desired position along ``direction`` (m) over time."""
        return self._target

    @target.setter
    def target(self, value: SignalLike) -> None:
        self._target = _signal("ImpedanceOperator.target", value)


Operator: TypeAlias = Union[ForceOperator, ImpedanceOperator]
"""Who pushes on the device."""

_OPERATOR_KINDS: dict[str, type[Any]] = {"force": ForceOperator, "impedance": ImpedanceOperator}


def _operator(label: str, v: object) -> Operator:
    if isinstance(v, (ForceOperator, ImpedanceOperator)):
        return v
    if isinstance(v, Mapping):
        return _tagged(label, _OPERATOR_KINDS, v, "operator")  # type: ignore[no-any-return]
    raise TypeError(
        f"{label} must be a ForceOperator or ImpedanceOperator (got {type(v).__name__}); "
        "use Scenario.set_force(...) to drive the device with a force signal or array"
    )


_mass_damper: Callable[[str, object], MassDamper] = _node_coercer(MassDamper)


def _baselines(label: str, v: object) -> dict[str, Any] | None:
    if v is None:
        return None
    if not isinstance(v, Mapping):
        raise TypeError(f"{label}: expected a mapping (the [baselines] table) or None")
    return copy.deepcopy(dict(v))


_environment: Callable[[str, object], Environment] = _node_coercer(Environment)


# ---------------------------------------------------------------------------------------------
# Users of a shared scenario


@dataclass(eq=False, repr=False)
class User(_Node):
    """One user of a shared scenario (the ``[[users]]`` table): their own device, model, α,
    operator and delays τ1ᵢ(t), τ2ᵢ(t). A field left None is the scenario's own, so a shared
    scenario states once what its users have in common. User i drives port i of the world;
    ``index`` (default: the place in :attr:`Scenario.users`) says which. ``origin`` (rigid
    world only) is the world position (m) of the user's probe when the device is at 0."""

    name: str | None = None
    index: int | None = None
    dof: int | None = None
    alpha: float | None = None
    device: MassDamper | None = None
    model: MassDamper | None = None
    operator: Operator | None = None
    delays: Delays | None = None
    origin: list[float] | None = None
    _COERCE = {
        "name": _optional(_text),
        "index": _optional(_integer),
        "dof": _optional(_integer),
        "alpha": _optional(_real),
        "device": _optional(_mass_damper),
        "model": _optional(_mass_damper),
        "operator": _optional(_operator),
        "delays": _optional(_delays),
        "origin": _optional(_vector),
    }


_user: Callable[[str, object], User] = _node_coercer(User)


def _users(label: str, v: object) -> list[User]:
    if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, (Sequence, np.ndarray)):
        raise TypeError(f"{label} must be a list of User (got {type(v).__name__})")
    return [_user(f"{label}[{i}]", u) for i, u in enumerate(v)]


def _world(label: str, v: object) -> dict[str, Any] | None:
    if v is None:
        return None
    if not isinstance(v, Mapping):
        raise TypeError(f"{label}: expected a mapping (the [world] table) or None")
    return copy.deepcopy(dict(v))


# ---------------------------------------------------------------------------------------------
# The scenario


@dataclass(init=False, eq=False, repr=False)
class Scenario(_Node):
    """One experiment: device, model, operator, virtual environment and delays.

    Build one from a preset (:meth:`preset`), a TOML file or string (:meth:`load`,
    :meth:`from_toml`), a dict (:meth:`from_dict`) or keyword arguments::

        s = Scenario(
            duration=10.0,
            force=SinusoidSignal(amplitude=1.0, frequency=0.25, offset=0.5),  # or an array
            environment=Environment(walls=[Wall([0.2], [-1.0], stiffness=3000.0)]),
            delays=Delays(tau1=1.0, tau2=0.5),
        )

    Only ``duration`` and the operator (``operator=`` or ``force=``, with an optional
    ``direction=``) are required. Defaults: ``name="custom"``, ``dt=0.001`` (1 kHz), ``dof=1``,
    ``alpha=1.0``, ``device=MassDamper(0.2, 3.0)`` (the paper's arm), ``model`` = a copy of the
    device (matched model), ``environment=Environment()`` (the presets' coupling and probe, free
    space) and ``delays=Delays(0.0, 0.0)``.

    The values are validated by the Rust core on construction and again when the scenario is
    used; an invalid value raises :class:`steadyhand.Error` naming the field.
    """

    name: str
    description: str
    duration: float
    dt: float
    dof: int
    alpha: float
    device: MassDamper
    model: MassDamper
    operator: Operator
    environment: Environment
    delays: Delays
    baselines: dict[str, Any] | None
    """Settings of the baseline compensators (the ``[baselines]`` table: ``smith``, ``wave``,
    ``tdpa``), as plain data; None for the defaults."""
    users: list[User]
    """The users of a shared scenario (``[[users]]``); empty: one user, the scenario itself."""
    world: dict[str, Any] | None
    """The world the users touch (the ``[world]`` table: ``kind = "probes"`` or ``"rigid"``
    with its bodies), as plain data; None: one probe per user among ``environment.walls``."""
    _COERCE = {
        "baselines": _baselines,
        "users": _users,
        "world": _world,
        "name": _text,
        "description": _text,
        "duration": _real,
        "dt": _real,
        "dof": _integer,
        "alpha": _real,
        "device": _mass_damper,
        "model": _mass_damper,
        "operator": _operator,
        "environment": _environment,
        "delays": _delays,
    }

    def __init__(
        self,
        *,
        duration: float,
        operator: Operator | None = None,
        force: SignalLike | None = None,
        direction: VectorLike | None = None,
        name: str = "custom",
        description: str = "",
        dt: float = 0.001,
        dof: int = 1,
        alpha: float = 1.0,
        device: MassDamper | None = None,
        model: MassDamper | None = None,
        environment: Environment | None = None,
        delays: Delays | None = None,
        baselines: Mapping[str, Any] | None = None,
        users: Sequence[User | Mapping[str, Any]] = (),
        world: Mapping[str, Any] | None = None,
    ) -> None:
        if operator is not None and force is not None:
            raise Error("operator: give either operator= or force=, not both")
        if operator is None and force is None:
            raise Error("operator: give operator= (an Operator) or force= (a signal or array)")
        self.name = name
        self.description = description
        self.duration = duration
        self.dt = dt
        self.dof = dof
        self.alpha = alpha
        self.device = device if device is not None else MassDamper(0.2, 3.0)
        self.model = model if model is not None else copy.deepcopy(self.device)
        if operator is not None:
            self.operator = operator
        else:
            assert force is not None
            self.operator = ForceOperator(force, direction)
        self.environment = environment if environment is not None else Environment()
        self.delays = delays if delays is not None else Delays()
        self.baselines = baselines
        self.users = users
        self.world = world
        _native.validate(self._to_data())  # warnings wait for validate() or a run

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def _from_data(cls, data: Mapping[str, Any]) -> Scenario:
        s = cls.__new__(cls)
        s.baselines = None
        s.users = []
        s.world = None
        for name in cls._fields():
            if name in data:
                setattr(s, name, data[name])
        return s

    @classmethod
    def preset(cls, name: str) -> Scenario:
        """The built-in scenario ``name`` (see :func:`steadyhand.presets`): ``fig4``,
        ``fig5-tau1``, ``fig5-tau2``, ``fig5-both``, ``fig6``, ``fig4-3dof`` (fig4 with its
        wall and force on the diagonal of a 3-DOF device). Raises Error for an unknown
        name."""
        return cls._from_data(_native.preset(name))

    @classmethod
    def from_toml(cls, text: str) -> Scenario:
        """Parses and validates a scenario from TOML text (the format of
        ``steadyhand presets --toml``)."""
        return cls._from_data(_native.from_toml(text))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Scenario:
        """Reads a scenario TOML file."""
        text = Path(path).read_text(encoding="utf-8")
        try:
            return cls.from_toml(text)
        except Error as e:
            raise Error(f"{os.fspath(path)}: {e}") from None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        """Builds and validates a scenario from data in the scenario file format (what
        :meth:`to_dict` returns)."""
        return cls._from_data(_native.normalize(_data(dict(data))))

    # -- output -------------------------------------------------------------------------------

    def to_toml(self) -> str:
        """The scenario as TOML text (validated first)."""
        return _native.to_toml(self._to_data())

    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes the scenario as a TOML file (validated first)."""
        Path(path).write_text(self.to_toml(), encoding="utf-8")

    @staticmethod
    def json_schema() -> dict[str, Any]:
        """The scenario file format as a JSON Schema (draft 2020-12), derived from the Rust
        types that define it (``crates/steadyhand-core``): for editors, validators and code
        generators. These classes are tested against it (python/tests/test_schema.py)."""
        schema: dict[str, Any] = json.loads(_native.scenario_schema())
        return schema

    def validate(self) -> list[str]:
        """Checks every value with the Rust core; raises :class:`steadyhand.Error` naming the
        first invalid field (e.g. ``device.mass must be positive and finite (got -0.2)``).

        Returns :attr:`warnings` (what is valid but outside the paper's assumptions), each
        also issued as a :class:`ScenarioWarning`."""
        found: list[str] = _native.validate(self._to_data())
        for w in found:
            warnings.warn(w, ScenarioWarning, stacklevel=2)
        return found

    @property
    def warnings(self) -> list[str]:
        """What is valid but outside the paper's assumptions, one line each (empty when
        nothing is): a non-causal delay of the top level or of a user, e.g. ``delays.tau2
        is not causal: its rate reaches 1.571 (τ̇ ≥ 1), ...``. The CLI's ``sim`` prints the
        same lines. Raises Error for an invalid scenario."""
        return list(_native.validate(self._to_data()))

    def normalized(self) -> Scenario:
        """A validated copy in canonical form: per-step arrays carry their ``dt``."""
        return Scenario._from_data(_native.normalize(self._to_data()))

    def _repr_html_(self) -> str:
        """A notebook's view: name, description, duration and step, the delays, and the
        whole scenario as TOML in a collapsed block."""
        import html

        try:
            toml = self.to_toml()
        except Error as e:
            toml = f"# invalid: {e}"
        warned = "".join(f"<p>⚠ {html.escape(w)}</p>" for w in _native_warnings(self))
        return (
            f"<b>Scenario</b> <code>{html.escape(self.name)}</code>: "
            f"{html.escape(self.description)}<br/>{self.duration:g} s in steps of {self.dt:g} s, "
            f"{self.dof} DOF · τ1: {html.escape(_short_repr(self.delays.tau1))} · "
            f"τ2: {html.escape(_short_repr(self.delays.tau2))}{warned}"
            f"<details><summary>TOML</summary><pre>{html.escape(toml)}</pre></details>"
        )

    # -- conveniences -------------------------------------------------------------------------

    @property
    def steps(self) -> int:
        """Number of simulation steps, ``round(duration / dt)``."""
        return _native.step_count(self.duration, self.dt)

    @property
    def time(self) -> FloatArray:
        """The time of each step, ``k·dt`` (s), as the simulator computes it."""
        return np.arange(self.steps, dtype=np.float64) * self.dt

    def set_force(self, force: SignalLike, direction: VectorLike | None = None) -> None:
        """Drives the device with a force: a signal, a constant (N) or an array with one value
        per step (along ``direction``, default the first axis)."""
        self.operator = ForceOperator(force, direction)
