"""Simulation, traces, metrics and parameter sweeps."""

from __future__ import annotations

import itertools
import math
import numbers
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from . import _args, _native, _recording
from ._native import Error
from ._recording import Recording
from ._scenario import (
    CompensatorName,
    FloatArray,
    Scenario,
    ScenarioWarning,
)
from ._scenario_base import _data
from ._scenario_types import _delay_profile, _signal

if TYPE_CHECKING:
    import matplotlib.axes
    import matplotlib.figure
    import pandas
    import xarray
else:
    from ._optional import OptionalModule

    matplotlib = OptionalModule("matplotlib")
    pandas = OptionalModule("pandas")
    xarray = OptionalModule("xarray")

__all__ = [
    "BodyTrack",
    "Metrics",
    "SharedTrace",
    "SweepResult",
    "TargetReport",
    "Trace",
    "WorldEnergy",
    "simulate",
    "simulate_shared",
    "sweep",
]


@dataclass(frozen=True)
class Metrics:
    """Numbers that summarize one run (``steadyhand_core::Metrics``; vector quantities by their
    Euclidean norm). Frozen: read the attributes or :meth:`as_dict`."""

    bounded: bool
    """The stability verdict: every value finite, peak ‖F_e‖ ≤ 10 · max(peak ‖F_h‖, 0.1 N) and
    ‖x_m‖, ‖x_e‖ ≤ 10 m."""
    steps: int
    """Steps in the trace."""
    peak_f_e: float
    """Largest ‖F_e‖ at the VE (N)."""
    peak_f_h: float
    """Largest ‖F_h‖ (N)."""
    force_ratio: float
    """peak ‖F_e‖ / max(peak ‖F_h‖, 0.1 N): the force-kick measure of the verdict."""
    peak_x_m: float
    """Largest ‖x_m‖ (m)."""
    peak_penetration: float
    """Deepest probe penetration into a wall (m)."""
    contact_fraction: float
    """Share of steps with the probe in contact."""
    contact_discrepancy_rms: float
    """RMS of ‖x_m − x_e‖ over contact steps (m)."""
    contact_discrepancy_max: float
    """Largest ‖x_m − x_e‖ over contact steps (m)."""
    force_error_rms: float
    """RMS over contact steps of ‖F_h(t − τ1) − F_e(t)‖ (N)."""
    free_motion_force_rms: float
    """RMS of the felt force ‖f_e_recv‖ over free-motion steps, those whose felt force was
    produced with the probe out of contact (N); ideally ~0."""
    felt_stiffness: float
    """Slope of the felt normal force over the device's penetration into a wall,
    Σ d_m F_n / Σ d_m² (N/m); 0 without contact."""
    felt_stiffness_ratio: float
    """``felt_stiffness`` / K_e of the walls (weighted by d_m²)."""
    energy_injected: float
    """Net energy the channel + compensator put into the loop (J); ≤ 0 for a passive two-port."""

    @classmethod
    def _from_dict(cls, data: Mapping[str, Any]) -> Metrics:
        names = [f.name for f in fields(cls)]
        if sorted(names) != sorted(data):
            raise RuntimeError(  # the bindings and the core disagree: a build problem
                f"steadyhand._native returned metrics {sorted(data)}, expected {sorted(names)}"
            )
        return cls(**{n: data[n] for n in names})

    def as_dict(self) -> dict[str, bool | int | float]:
        """The metrics as a dict (name → value), in the core's table order."""
        return asdict(self)


class Trace:
    """A recorded run: one numpy float64 array per column of ``steadyhand_core::trace::COLUMNS``
    (1-D of length ``steps`` for a 1-DOF run and for ``t``, ``tau1``, ``tau2``; shape
    ``(steps, dof)`` for the vector columns of an N-DOF run), the run's :class:`Metrics`, and the
    scenario and compensator that produced it.
    """

    COLUMNS: ClassVar[tuple[str, ...]] = tuple(_native.COLUMNS)
    """Column names, in CSV order."""

    t: FloatArray
    """Time (s)."""
    f_h: FloatArray
    """Operator force F_h (N)."""
    x_m: FloatArray
    """Device position x_m (m)."""
    v_m: FloatArray
    """Device velocity ẋ_m (m/s)."""
    x_h: FloatArray
    """Position sent to the VE: x_h = x_m + x_c (MMSP) or x_m (none) (m)."""
    v_h: FloatArray
    """Its velocity (m/s)."""
    x_mr: FloatArray
    """Reference fed to the VE, x_mr (m)."""
    v_mr: FloatArray
    """Its velocity (m/s)."""
    x_e: FloatArray
    """Probe position x_e (m)."""
    v_e: FloatArray
    """Probe velocity (m/s)."""
    f_e: FloatArray
    """F_e computed by the VE (N)."""
    f_e_recv: FloatArray
    """Feedback rendered at the device, α·F_e(t − τ2) (N), in F_e's sign convention."""
    tau1: FloatArray
    """τ1 (s) for the sample sent at this step."""
    tau2: FloatArray
    """τ2 (s) for the sample sent at this step."""

    hand_estimate: FloatArray | None
    """With ``[model.hand] estimate = "online"``: the hand estimate (K̂_h, B̂_h) the model
    copies used at each step, shape ``(steps, 2)``; None otherwise (not a CSV column)."""

    metrics: Metrics
    """The run's metrics."""
    scenario: Scenario
    """A copy of the scenario that was simulated."""
    compensator: str
    """The compensator's name."""
    dof: int
    """Degrees of freedom."""
    dt: float
    """Step (s)."""

    def __init__(
        self,
        columns: Mapping[str, FloatArray],
        metrics: Metrics,
        scenario: Scenario,
        compensator: str,
        dof: int,
        dt: float,
        warnings: Sequence[str] = (),
    ) -> None:
        self._columns = dict(columns)
        self.hand_estimate = self._columns.pop("hand_estimate", None)
        for name, arr in self._columns.items():
            setattr(self, name, arr)
        self.metrics = metrics
        self.scenario = scenario
        self._warnings = list(warnings)
        self.compensator = compensator
        self.dof = dof
        self.dt = dt

    @property
    def steps(self) -> int:
        """Number of rows (steps)."""
        return len(self.t)

    @property
    def warnings(self) -> list[str]:
        """What the simulated scenario does outside the paper's assumptions (its
        :attr:`Scenario.warnings`, e.g. a non-causal delay); empty for a run the paper's
        stability argument covers."""
        return list(self._warnings)

    def __len__(self) -> int:
        return self.steps

    def column(self, name: str) -> FloatArray:
        """A column by its name (see :attr:`COLUMNS`)."""
        try:
            return self._columns[name]
        except KeyError:
            raise KeyError(f"no trace column {name!r} (columns: {', '.join(self._columns)})")

    def to_dict(self) -> dict[str, FloatArray]:
        """The columns as a dict name → array (2-D arrays for the vector columns of an N-DOF
        run)."""
        return dict(self._columns)

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Writes the trace as the CSV ``steadyhand sim --csv`` writes, byte for byte: the
        columns of :attr:`COLUMNS` (``x_m_0, …`` for N-DOF), one line per step, each number in
        the shortest form that reads back to the same float. Raises ``OSError`` if the file
        cannot be written."""
        _native.write_csv(os.fspath(path), self._columns, self.dof, self.dt)

    def to_pandas(self) -> pandas.DataFrame:
        """The trace as a pandas DataFrame with the CSV's columns (``x_m`` for 1-DOF,
        ``x_m_0, …, x_m_{N−1}`` for N-DOF). Needs pandas."""
        try:
            import pandas as pd
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError(
                "Trace.to_pandas() needs pandas: pip install pandas"
            ) from e
        data: dict[str, FloatArray] = {}
        for name, arr in self._columns.items():
            if arr.ndim == 1:
                data[name] = arr
            else:
                for i in range(arr.shape[1]):
                    data[f"{name}_{i}"] = arr[:, i]
        return pd.DataFrame(data)

    @property
    def users(self) -> list[Trace]:
        """The run's users, one trace each: ``[self]`` for a single-user run (a
        :class:`SharedTrace` has one per user), so ``trace.users[i].x_m`` reads the same for
        both."""
        return [self]

    def plot(self, *, delays: bool | None = None, axis: int = 0) -> matplotlib.figure.Figure:
        """The figure-4 layout for this trace (:func:`steadyhand.plot.plot_trace`): positions
        x_m, x_e and the walls, forces F_h, F_e, and the delays τ1(t), τ2(t) when ``delays``
        (default: when either varies). ``axis`` is the component of an N-DOF trace. Needs
        matplotlib."""
        from .plot import plot_trace

        if delays is None:
            delays = bool(np.ptp(self.tau1) > 0.0 or np.ptp(self.tau2) > 0.0)
        return plot_trace(self, delays=delays, axis=axis)

    def _repr_html_(self) -> str:
        """A notebook's view: the run, its warnings, its metrics and a small figure-4 plot
        (as an inline PNG, when matplotlib is installed)."""
        import html

        rows = "".join(
            f"<tr><td>{html.escape(k)}</td><td>{html.escape(_metric_cell(v))}</td></tr>"
            for k, v in self.metrics.as_dict().items()
        )
        warned = "".join(f"<p>⚠ {html.escape(w)}</p>" for w in self.warnings)
        return (
            f"<b>Trace</b> of <code>{html.escape(self.scenario.name)}</code> · "
            f"{html.escape(self.compensator)} · {self.steps} steps of {self.dt:g} s · "
            f"{self.dof} DOF{warned}<table>{rows}</table>{_inline_png(self)}"
        )

    def __repr__(self) -> str:
        return (
            f"Trace(scenario={self.scenario.name!r}, compensator={self.compensator!r}, "
            f"steps={self.steps}, dof={self.dof}, bounded={self.metrics.bounded})"
        )


@dataclass(frozen=True)
class BodyTrack:
    """The trajectory of one body of a rigid world: its centre ``position`` (m, shape
    ``(steps, 3)``) and orientation ``rotation`` (unit quaternion x, y, z, w, shape
    ``(steps, 4)``) after each step."""

    name: str
    position: FloatArray
    rotation: FloatArray


@dataclass(frozen=True)
class WorldEnergy:
    """The passivity bookkeeping of a rigid world (J): the energy that ``entered`` through each
    user's coupling (Σ F_e·ẋ_e dt, one entry per user), the world's ``stored`` energy at the end
    (kinetic + potential, relative to the start), what it ``dissipated`` (entered − stored),
    ``generated_max``, the largest energy the world held beyond what had entered at any step
    (≤ 0 for a passive world), and ``burst_max``, the most it produced over any stretch of the
    run (the contact solver's position correction; µJ to mJ against joules entered)."""

    entered: tuple[float, ...]
    stored: float
    dissipated: float
    generated_max: float
    burst_max: float


@dataclass(frozen=True)
class TargetReport:
    """How close the ``[world.target]`` body came to its target: its horizontal (x, y) distance
    to ``target.position`` at the end and the smallest over the run (m), the tolerance, and
    whether it ended within it."""

    final_distance: float
    min_distance: float
    tolerance: float
    reached: bool


class SharedTrace(Trace):
    """A run of a shared scenario: one :class:`Trace` per user (``users[i]``, named
    ``names[i]``), the bodies' trajectories (rigid world) and the world's energy account.

    It has no columns of its own: ``trace.x_m`` on a shared run raises an error pointing at
    ``trace.users[i].x_m``, since which user's x_m would be a guess."""

    names: list[str]
    """The users' names, in index order."""
    bodies: dict[str, BodyTrack]
    """Body name → its trajectory (empty for a probe world)."""
    energy: WorldEnergy | None
    """The rigid world's energy account (None for a probe world)."""
    target: TargetReport | None
    """With a ``[world.target]``: how close its body came (None otherwise)."""

    def __init__(
        self,
        users: Sequence[Trace],
        names: Sequence[str],
        bodies: Mapping[str, BodyTrack],
        energy: WorldEnergy | None,
        target: TargetReport | None,
        scenario: Scenario,
        compensator: str,
        dof: int,
        dt: float,
        warnings: Sequence[str] = (),
    ) -> None:
        # Deliberately not Trace.__init__: a shared run has no columns of its own.
        self._users = list(users)
        self._warnings = list(warnings)
        self._columns = {}
        self.names = list(names)
        self.bodies = dict(bodies)
        self.energy = energy
        self.target = target
        self.scenario = scenario
        self.compensator = compensator
        self.dof = dof
        self.dt = dt

    def __getattr__(self, name: str) -> Any:
        # Only called for attributes not found: the per-user columns and metrics.
        if name in Trace.COLUMNS or name == "metrics":
            raise AttributeError(
                f"a shared run has one trace per user: use trace.users[i].{name} "
                f"(users: {', '.join(self.names)})"
            )
        raise AttributeError(f"SharedTrace has no attribute {name!r}")

    @property
    def users(self) -> list[Trace]:
        """One trace per user, in index order."""
        return list(self._users)

    def user(self, key: int | str) -> Trace:
        """User ``key``: an index or a name from :attr:`names`."""
        if isinstance(key, str):
            if key not in self.names:
                raise KeyError(f"no user {key!r} (users: {', '.join(self.names)})")
            return self._users[self.names.index(key)]
        return self._users[key]

    @property
    def bounded(self) -> bool:
        """Whether every user's run is bounded."""
        return all(u.metrics.bounded for u in self._users)

    @property
    def steps(self) -> int:
        """Number of steps."""
        return self._users[0].steps if self._users else 0

    def column(self, name: str) -> FloatArray:
        """Refused: a shared run has one trace per user (see :attr:`users`)."""
        raise KeyError(f"a shared run has one trace per user: use trace.users[i].column({name!r})")

    def to_dict(self) -> dict[str, FloatArray]:
        """Refused: a shared run has one trace per user (see :attr:`users`)."""
        raise Error("a shared run has one trace per user: use trace.users[i].to_dict()")

    def to_pandas(self) -> pandas.DataFrame:
        """Refused: a shared run has one trace per user (see :attr:`users`)."""
        raise Error("a shared run has one trace per user: use trace.users[i].to_pandas()")

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Refused: a shared run has one trace per user (see :attr:`users`)."""
        raise Error("a shared run has one trace per user: use trace.users[i].to_csv(path)")

    def plot(self, *, delays: bool | None = None, axis: int = 0) -> matplotlib.figure.Figure:
        """The shared figure (:func:`steadyhand.plot.shared`): the bodies' paths seen from
        above and each user's force over time (``delays`` and ``axis`` are the single-user
        layout's and do not apply)."""
        from .plot import shared

        return shared(self)

    def __repr__(self) -> str:
        return (
            f"SharedTrace(scenario={self.scenario.name!r}, compensator={self.compensator!r}, "
            f"users={self.names!r}, steps={self.steps}, bodies={len(self.bodies)}, "
            f"bounded={self.bounded})"
        )


def _scenario_arg(scenario: Scenario | str) -> Scenario:
    if isinstance(scenario, str):
        return Scenario.preset(scenario)
    if not isinstance(scenario, Scenario):
        raise TypeError(f"expected a Scenario or a preset name (got {type(scenario).__name__})")
    return scenario


def _warn(found: Sequence[str]) -> None:
    """Issues a run's warnings (valid, outside the paper's assumptions) as
    :class:`ScenarioWarning`, attributed to the caller of ``simulate``."""
    for w in found:
        warnings.warn(w, ScenarioWarning, stacklevel=3)


def simulate(
    scenario: Scenario | str,
    compensator: CompensatorName = "mmsp",
    *,
    record: str | os.PathLike[str] | None = None,
) -> Trace:
    """Simulates ``scenario`` (a :class:`Scenario` or a preset name) for its whole duration with
    the compensator called ``compensator`` (see :func:`steadyhand.compensators`: ``"none"``,
    ``"mmsp"``, ...). The Rust simulator runs with the GIL released.

    With ``record``, the whole trace is also written to that MCAP file (one JSON message per
    step on ``/device``, ``/ve``, ``/forces``, ``/delays``; log time = simulation time; see
    ``steadyhand inspect``); :func:`read_mcap` reads it back.

    Raises :class:`steadyhand.Error` for an invalid scenario or an unknown compensator, and
    ``OSError`` if the recording cannot be written.
    """
    scenario = _scenario_arg(scenario)
    compensator = _args.compensator("compensator", compensator)
    if scenario.users or scenario.world is not None:
        shared = _run_shared(scenario, compensator, record)
        _warn(shared.warnings)
        return shared
    path = None if record is None else os.fspath(record)
    columns, metrics, dof, dt, found = _native.simulate(scenario._to_data(), compensator, path)
    _warn(found)
    return Trace(columns, Metrics._from_dict(metrics), scenario.copy(), compensator, dof, dt, found)


def simulate_shared(
    scenario: Scenario | str,
    compensator: CompensatorName | Sequence[CompensatorName] = "mmsp",
    *,
    record: str | os.PathLike[str] | None = None,
) -> SharedTrace:
    """Simulates a shared scenario (``[[users]]`` and/or ``[world]``): every user with their own
    device, model, operator and delays in one world, in one deterministic run with the GIL
    released. ``compensator`` is one name for all users or one per user. A single-user scenario
    runs as a shared one with one user.

    Returns a :class:`SharedTrace`: ``trace.users[i]`` is user i's :class:`Trace`,
    ``trace.bodies`` the rigid world's body trajectories and ``trace.energy`` its energy
    account. With ``record``, the run is also written to that MCAP file: each user's
    ``/device``, ``/ve``, ``/forces`` and ``/delays`` under ``/users/{i}/`` and a rigid world's
    bodies and probes on ``/scene`` as Foxglove ``SceneUpdate`` messages (Foxglove's 3D panel
    draws them; ``docs/foxglove-shared-layout.json`` is a layout for it).

    Raises :class:`steadyhand.Error` for an invalid scenario and ``OSError`` if the recording
    cannot be written."""
    scenario = _scenario_arg(scenario)
    if not isinstance(compensator, str):
        compensator = _args.compensators("compensator", compensator) or []
    shared = _run_shared(scenario, compensator, record)
    _warn(shared.warnings)
    return shared


def _run_shared(
    scenario: Scenario,
    compensator: str | Sequence[str],
    record: str | os.PathLike[str] | None,
) -> SharedTrace:
    """:func:`simulate_shared` without issuing its warnings (its callers do, so that they
    point at the user's call)."""
    kinds = [compensator] if isinstance(compensator, str) else list(compensator)
    path = None if record is None else os.fspath(record)
    out = _native.simulate_shared(scenario._to_data(), kinds, path)
    dof, dt = out["dof"], out["dt"]
    names = out["names"]
    users = [
        Trace(
            columns, Metrics._from_dict(metrics), scenario.copy(),
            kinds[min(i, len(kinds) - 1)], dof, dt, out["warnings"],
        )
        for i, (columns, metrics) in enumerate(out["users"])
    ]
    bodies = {
        name: BodyTrack(name, position, rotation)
        for name, (position, rotation) in out["bodies"].items()
    }
    energy = None
    if out["energy"] is not None:
        e = out["energy"]
        energy = WorldEnergy(
            tuple(e["entered"]), e["stored"], e["dissipated"], e["generated_max"], e["burst_max"]
        )
    target = None if out["target"] is None else TargetReport(**out["target"])
    label = compensator if isinstance(compensator, str) else ",".join(kinds)
    return SharedTrace(
        users, names, bodies, energy, target, scenario.copy(), label, dof, dt, out["warnings"]
    )


def read_mcap(path: str | os.PathLike[str]) -> Trace | Recording:
    """Reads a recording back.

    A single user's simulation (``simulate(..., record=path)`` or ``steadyhand sim
    --record``) comes back as a :class:`Trace`: the same arrays, bit for bit, that
    :func:`simulate` returned, the scenario and compensator stored in the file, and the
    metrics recomputed from the recorded trace. Anything else (a live node's recording, which
    holds its half of the loop, its loop timing and link counters; a shared simulation) comes
    back as a :class:`Recording` of per-topic arrays (:func:`read_recording` always returns
    that).

    Raises ``OSError`` if the file cannot be read and :class:`steadyhand.Error` if it is not
    MCAP, or a simulation recording whose trace is incomplete.
    """
    p, data = _recording._read(path)
    if data["trace"] is None:
        return Recording(p, data)
    columns, metrics, dof, dt, compensator = data["trace"]
    scenario = Scenario.from_toml(data["session"].get("scenario", ""))
    return Trace(
        columns, Metrics._from_dict(metrics), scenario, compensator, dof, dt, scenario.warnings
    )


# ---------------------------------------------------------------------------------------------
# Sweeps


class SweepResult:
    """The outcome of :func:`sweep`: the grid axes and one numpy array per metric, shaped like
    the grid (axis i has ``len(axes[path_i])`` entries, in the order the axes were given).

    ``result["bounded"]``, ``result.bounded`` and ``result.metrics["bounded"]`` are the same
    array; ``bounded`` is bool, ``steps`` int64, every other metric float64.
    """

    axes: dict[str, NDArray[Any]]
    """Field path → the values swept along that axis (numbers as a numeric array, anything else
    as an object array), in grid order."""
    metrics: dict[str, NDArray[Any]]
    """Metric name → array shaped like the grid."""
    shape: tuple[int, ...]
    """Grid shape."""
    scenario: Scenario
    """A copy of the base scenario."""
    compensator: str
    """The compensator's name."""
    elapsed: float
    """Wall-clock time the sweep took (s)."""

    def __init__(
        self,
        axes: dict[str, NDArray[Any]],
        metrics: dict[str, NDArray[Any]],
        shape: tuple[int, ...],
        scenario: Scenario,
        compensator: str,
        elapsed: float,
    ) -> None:
        self.axes = axes
        self.metrics = metrics
        self.shape = shape
        self.scenario = scenario
        self.compensator = compensator
        self.elapsed = elapsed

    @property
    def size(self) -> int:
        """Number of grid points."""
        return math.prod(self.shape)

    def __getitem__(self, metric: str) -> NDArray[Any]:
        try:
            return self.metrics[metric]
        except KeyError:
            raise KeyError(
                f"no metric {metric!r} (metrics: {', '.join(self.metrics)})"
            ) from None

    def __getattr__(self, name: str) -> NDArray[Any]:
        metrics = self.__dict__.get("metrics")
        if metrics is not None and name in metrics:
            return metrics[name]  # type: ignore[no-any-return]
        raise AttributeError(f"SweepResult has no attribute or metric {name!r}")

    def point(self, index: Sequence[int]) -> dict[str, Any]:
        """The axis values of the grid point at ``index`` (one index per axis)."""
        return {path: values[i] for (path, values), i in zip(self.axes.items(), index)}

    def to_dict(self) -> dict[str, Any]:
        """``{"axes": {...}, "metrics": {...}, "shape": (...), "compensator": ...}``."""
        return {
            "axes": dict(self.axes),
            "metrics": dict(self.metrics),
            "shape": self.shape,
            "compensator": self.compensator,
        }

    def to_pandas(self) -> pandas.DataFrame:
        """One row per grid point: a column per axis (named by its path) and per metric.
        Needs pandas."""
        try:
            import pandas as pd
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("SweepResult.to_pandas() needs pandas: pip install pandas") from e
        cols: dict[str, Any] = {}
        grids = np.meshgrid(*[np.arange(n) for n in self.shape], indexing="ij")
        for (path, values), idx in zip(self.axes.items(), grids):
            cols[path] = values[idx.ravel()]
        for name, arr in self.metrics.items():
            cols[name] = arr.ravel()
        return pd.DataFrame(cols)

    @property
    def users(self) -> int:
        """Users of a shared base scenario (the metrics' last axis), 0 for a single user."""
        first = next(iter(self.metrics.values()), None)
        return 0 if first is None or first.ndim == len(self.shape) else int(first.shape[-1])

    def to_xarray(self) -> xarray.Dataset:
        """The sweep as a labelled N-dimensional ``xarray.Dataset``: one dimension per axis
        (named by its path, its values as the coordinate), plus ``user`` for a shared
        scenario; one data variable per metric. ``ds.bounded.sel({"delays.tau1.delay":
        0.5})`` picks by value. Needs xarray (``pip install xarray``)."""
        dims = list(self.axes)
        coords: dict[str, Any] = dict(self.axes)
        if self.users:
            dims.append("user")
            coords["user"] = np.arange(self.users)
        data = {name: (dims, arr) for name, arr in self.metrics.items()}
        attrs = {"scenario": self.scenario.name, "compensator": self.compensator}
        return xarray.Dataset(data, coords=coords, attrs=attrs)

    def plot(
        self,
        metric: str = "bounded",
        *,
        user: int = 0,
        ax: matplotlib.axes.Axes | None = None,
    ) -> matplotlib.figure.Figure:
        """The metric over the sweep's axes: over two axes a map (``bounded``: the stability
        map, green bounded / red not; any other metric: a heat map with a colour bar, NaN
        blank), over one axis a line (``bounded`` as 1/0). Rows are the first axis, columns
        the second, each labelled with its values. ``user`` picks the user of a shared sweep.
        Raises Error for more than two axes (select with :meth:`to_xarray` first). Needs
        matplotlib."""
        from .plot import _pyplot

        values = self[metric]
        if self.users:
            if not 0 <= user < self.users:
                raise Error(f"user {user}: the sweep has {self.users} users (0..{self.users - 1})")
            values = values[..., user]
        paths = list(self.axes)
        if len(paths) not in (1, 2):
            raise Error(
                f"SweepResult.plot draws one or two axes, this sweep has {len(paths)}: "
                "select the others first (to_xarray().sel(...))"
            )
        plt = _pyplot()
        if ax is None:
            fig, ax = plt.subplots(figsize=(6.4, 4.8))
        else:
            fig = ax.figure
        labels = [[_tick_label(v) for v in self.axes[p]] for p in paths]
        title = f"{self.scenario.name} · {self.compensator} · {metric}"
        if self.users:
            title += f" · user {user}"
        if len(paths) == 1:
            y = values.astype(float)
            ax.plot(np.arange(len(y)), y, marker="o", gid=metric)
            ax.set_xticks(np.arange(len(y)), labels[0])
            ax.set_xlabel(paths[0])
            ax.set_ylabel(metric)
        else:
            if values.dtype == np.bool_:
                from matplotlib.colors import ListedColormap

                mesh = ax.imshow(
                    values.astype(float), cmap=ListedColormap(["tab:red", "tab:green"]),
                    vmin=0.0, vmax=1.0, origin="lower", aspect="auto",
                )
                title += " (green: bounded)"
            else:
                mesh = ax.imshow(values.astype(float), origin="lower", aspect="auto", cmap="viridis")
                fig.colorbar(mesh, ax=ax, label=metric)
            mesh.set_gid(metric)
            ax.set_yticks(np.arange(len(labels[0])), labels[0])
            ax.set_xticks(np.arange(len(labels[1])), labels[1])
            ax.set_ylabel(paths[0])
            ax.set_xlabel(paths[1])
        ax.set_title(title, fontsize=10)
        fig.tight_layout()
        return fig  # type: ignore[no-any-return]

    def _repr_html_(self) -> str:
        """A notebook's view: the axes and, for up to 400 points, the table of every point."""
        import html

        axes = "".join(
            f"<li><code>{html.escape(p)}</code>: {len(v)} values "
            f"({html.escape(', '.join(_tick_label(x) for x in v[:8]))}"
            f"{', …' if len(v) > 8 else ''})</li>"
            for p, v in self.axes.items()
        )
        head = (
            f"<b>SweepResult</b> of <code>{html.escape(self.scenario.name)}</code> · "
            f"{html.escape(self.compensator)} · {self.size} points in {self.elapsed:.2f} s"
            f"<ul>{axes}</ul>"
        )
        if self.size > 400 or self.users:
            return head
        rows = []
        for index in np.ndindex(*self.shape):
            cells = [_tick_label(v) for v in self.point(index).values()]
            cells += [_metric_cell(self.metrics[m][index]) for m in _HTML_METRICS if m in self.metrics]
            rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
        header = [*self.axes, *(m for m in _HTML_METRICS if m in self.metrics)]
        return (
            head + "<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header)
            + "</tr>" + "".join(rows) + "</table>"
        )

    def __repr__(self) -> str:
        axes = ", ".join(f"{p}: {len(v)}" for p, v in self.axes.items())
        return (
            f"SweepResult(shape={self.shape}, axes={{{axes}}}, compensator={self.compensator!r}, "
            f"elapsed={self.elapsed:.2f} s)"
        )


_HTML_METRICS = ("bounded", "peak_f_e", "force_ratio", "contact_discrepancy_rms", "energy_injected")
"""The metrics the notebook tables show."""


def _inline_png(trace: Trace) -> str:
    """A small plot of ``trace`` as an ``<img>`` with the PNG inline; empty without
    matplotlib."""
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        return ""
    import base64
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .plot import _draw_forces, _draw_positions

    # An Agg figure of its own, not pyplot's: a notebook's display must not open a window.
    fig = Figure(figsize=(6.0, 3.2), dpi=80)
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True)
    _draw_positions(top, trace, 0)
    _draw_forces(bottom, trace, 0)
    bottom.set_xlabel("t (s)")
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png")
    return f'<img src="data:image/png;base64,{base64.b64encode(out.getvalue()).decode()}"/>'


def _tick_label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, (float, np.floating)) else str(v)


def _metric_cell(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    return f"{float(v):.4g}"


def _axis_value(path: str, v: Any) -> Any:
    last = path.replace("[", ".").split(".")[-1]
    parent = path.split(".")[0]
    if parent == "delays" and last in ("tau1", "tau2"):
        return _delay_profile(path, v)._to_data()
    if parent == "operator" and last in ("signal", "target"):
        return _signal(path, v)._to_data()
    if isinstance(v, np.generic):
        return v.item()
    return _data(v)


def _axis_array(values: Sequence[Any]) -> NDArray[Any]:
    def plain_number(x: object) -> bool:
        return isinstance(x, (numbers.Number, np.generic))

    if values and all(plain_number(x) for x in values):
        return np.asarray(values)
    out = np.empty(len(values), dtype=object)
    for i, x in enumerate(values):
        out[i] = x
    return out


ProgressCallback = Callable[[int, int], None]
"""Called as ``callback(done, total)`` after each chunk of a sweep."""


def _progress_bar(
    progress: bool | ProgressCallback, total: int
) -> tuple[ProgressCallback, Callable[[], None]]:
    """``(update, close)`` for a sweep of ``total`` points: ``progress`` itself when it is a
    callable; a tqdm bar when tqdm is installed, else one plain line on stderr rewritten in
    place; nothing for ``progress=False``."""
    if callable(progress):
        return progress, lambda: None
    if not progress:
        return (lambda done, total: None), lambda: None
    try:
        from tqdm.auto import tqdm  # type: ignore[import-untyped,unused-ignore]
    except ImportError:
        return _text_progress(total)
    bar = tqdm(total=total, desc="sweep", unit="run")

    def update(done: int, _total: int) -> None:
        bar.update(done - bar.n)

    return update, bar.close


def _text_progress(total: int) -> tuple[ProgressCallback, Callable[[], None]]:
    """The progress line without tqdm: ``sweep: 120/400 runs (30 %), 2.1 s`` on stderr, ended
    with a newline when the sweep ends (or is interrupted)."""
    start = time.perf_counter()
    shown = [False]

    def update(done: int, _total: int) -> None:
        elapsed = time.perf_counter() - start
        percent = 100.0 * done / total if total else 100.0
        sys.stderr.write(f"\rsweep: {done}/{total} runs ({percent:.0f} %), {elapsed:.1f} s")
        sys.stderr.flush()
        shown[0] = True

    def close() -> None:
        if shown[0]:
            sys.stderr.write("\n")
            sys.stderr.flush()

    return update, close


def sweep(
    scenario: Scenario | str,
    compensator: CompensatorName = "mmsp",
    *,
    progress: bool | ProgressCallback = True,
    grids: Mapping[str, Iterable[Any]] | None = None,
    chunk_size: int | None = None,
    **axes: Iterable[Any],
) -> SweepResult:
    """Runs ``scenario`` over the cartesian product of parameter grids and returns every run's
    metrics, shaped like the grid.

    Each grid axis is a dotted field path with its values, given as keyword arguments
    (``sweep(s, **{"delays.tau1.delay": [0.1, 0.5, 1.0]})``; in a plain keyword ``__`` stands
    for ``.``: ``delays__tau1__delay=[...]``) and/or as the ``grids=`` dict; array entries are
    indexed ``environment.walls.0.stiffness`` or ``environment.walls[0].stiffness``. A whole
    delay or signal may be swept too: ``**{"delays.tau1": [0.5, 1.0]}`` (numbers are constant
    delays). Axes keep their order (``grids`` first, then the keywords): axis i of each result
    array is the i-th path. Under a type checker prefer ``grids=``, since a ``**{...}`` dict is
    also matched against the keyword options.

    The points run in parallel on all cores (Rust, rayon, GIL released), in chunks of
    ``chunk_size`` points; between chunks the progress is reported when ``progress`` is
    true: as a tqdm bar when tqdm is installed (``pip install 'steadyhand[progress]'``), else
    as one plain line on stderr; or to ``progress(done, total)`` when it is a callable.
    Ctrl-C stops the sweep at the next chunk.

    A shared base scenario (``[[users]]``) sweeps user parameters too
    (``"users[1].delays.tau1.delay"``), and every metric array gains a last axis with one entry
    per user: ``result.bounded[..., i]`` is user i's verdict.

    Raises :class:`steadyhand.Error` for an invalid base scenario, path or value (every axis
    value is checked before anything runs) or an unknown compensator.
    """
    base = _scenario_arg(scenario)
    if isinstance(compensator, Mapping):
        raise TypeError(
            "sweep's second argument is the compensator's name; give the axes as keywords "
            "(sweep(s, **{'delays.tau1.delay': [...]})) or as grids={...}"
        )
    compensator = _args.compensator("compensator", compensator)
    if chunk_size is not None:
        chunk_size = _args.integer("chunk_size", chunk_size)
    named: dict[str, list[Any]] = {}
    for raw_path, values in itertools.chain((grids or {}).items(), axes.items()):
        path = raw_path.replace("__", ".")
        if path in named:
            raise Error(f"sweep axis `{path}` is given twice")
        if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
            raise TypeError(f"sweep axis `{path}` needs a sequence of values (got {values!r})")
        named[path] = list(values)
    axis_data = [(p, [_axis_value(p, v) for v in vals]) for p, vals in named.items()]
    plan = _native.Sweep(base._to_data(), compensator, axis_data)
    total = plan.size
    if chunk_size is None:
        threads = os.cpu_count() or 1
        chunk_size = max(4 * threads, min(1000, math.ceil(total / 100)))
    if chunk_size < 1:
        raise Error(f"chunk_size must be at least 1 (got {chunk_size})")

    start_time = time.perf_counter()
    parts: dict[str, list[NDArray[Any]]] = {}
    update, close = _progress_bar(progress, total)
    try:
        for start in range(0, total, chunk_size):
            chunk = plan.run(start, min(start + chunk_size, total))
            for name, arr in chunk.items():
                parts.setdefault(name, []).append(arr)
            update(min(start + chunk_size, total), total)
    finally:
        close()
    elapsed = time.perf_counter() - start_time
    shape = tuple(plan.shape)
    # A shared scenario: one value per user at every point, on a last axis.
    full = shape + ((plan.users,) if plan.users else ())
    metrics = {name: np.concatenate(arrs).reshape(full) for name, arrs in parts.items()}
    return SweepResult(
        {p: _axis_array(v) for p, v in named.items()},
        metrics,
        shape,
        base.copy(),
        compensator,
        elapsed,
    )

