"""Scenarios as Python objects.

A :class:`Scenario` is a tree of small classes, one per table of the scenario file format,
generated from the Rust types that define the format (their JSON Schema:
:meth:`Scenario.json_schema`; ``python/tools/gen_scenario.py`` writes ``_scenario_types.py``):
device and model (:class:`MassDamper`), the operator (:class:`ForceOperator` or
:class:`ImpedanceOperator`, driven by a signal), the virtual environment (:class:`Environment`:
:class:`Coupling`, :class:`Probe`, :class:`Wall` list), the two channel delays
(:class:`Delays`, each a delay profile), the baselines' settings (:class:`Baselines`), and for a
shared scenario its users (:class:`User`) and world (:class:`ProbesWorld` or
:class:`RigidWorld` with its :class:`Body` list).

Every field is a plain attribute, readable and settable (``s.device.mass = 0.3``,
``s.delays.tau1 = 0.5``, ``s.delays.tau1 = np.full(s.steps, 0.5)``). Setting a field checks
its *type* at once (a table also takes a dict of its fields); the *values* are validated by the
Rust core when the scenario is used (:meth:`Scenario.validate`, :func:`steadyhand.simulate`,
:meth:`Scenario.to_toml` ...), which raises :class:`steadyhand.Error` (a ``ValueError``) naming
the field and the constraint, e.g. ``device.mass must be positive and finite (got -0.2)``.

Arrays with one value per step: a numpy array (or list) given where a delay profile or an
operator signal is expected becomes a :class:`PerStepDelay` / :class:`SampledSignal` without its
own ``dt``, meaning "one value per simulation step"; such an array must have exactly
:attr:`Scenario.steps` values.
"""

from __future__ import annotations

import copy
import json
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, TypeAlias

import numpy as np

from . import _native
from ._native import Error
from ._scenario_base import (
    ArrayLike1D,
    FloatArray,
    PointsLike,
    VectorLike,
    _data,
    _short_repr,
)
from ._scenario_types import (
    Arm,
    Baselines,
    Delays,
    Environment,
    ForceOperator,
    MassDamper,
    Model,
    Operator,
    SignalLike,
    User,
    World,
    _ScenarioFields,
)

CompensatorName: TypeAlias = Literal["none", "smith", "wave", "tdpa", "mmsp"]
"""A compensator's name (:func:`steadyhand.compensators`), so that a typo fails type checking;
at run time an unknown name raises :class:`steadyhand.Error`."""

__all__ = [
    "ArrayLike1D",
    "CompensatorName",
    "FloatArray",
    "PointsLike",
    "Scenario",
    "ScenarioWarning",
    "VectorLike",
]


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


# ---------------------------------------------------------------------------------------------
# The scenario


class Scenario(_ScenarioFields):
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
        arm: Arm | Mapping[str, Any] | None = None,
        model: Model | MassDamper | None = None,
        environment: Environment | None = None,
        delays: Delays | None = None,
        baselines: Baselines | Mapping[str, Any] | None = None,
        users: Sequence[User | Mapping[str, Any]] = (),
        world: World | Mapping[str, Any] | None = None,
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
        self.arm = arm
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
        s.users = []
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
