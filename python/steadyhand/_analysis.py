"""Compensators side by side, and the linear stability map of the paper's figure 7.

- :func:`compare` — one scenario under several compensators (``none``, ``smith``, ``wave``,
  ``tdpa``, ``mmsp``): the stability verdict, transparency and energy metrics of each, the
  table ``steadyhand compare`` prints, and a bar-chart plot;
- :func:`margins` — where in the (m̂/m, b̂/b) plane the linearized loop is stable, with the
  delays replaced by a Padé approximant (the paper's 4th order by default), with the paper's
  force input or an impedance hand; plotted as a map.

Both run in Rust (``steadyhand_core::compare``, ``steadyhand_core::analysis``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeAlias, cast

import numpy as np
from numpy.typing import NDArray

from . import _args, _native
from ._native import Error
from ._scenario import CompensatorName, Scenario
from ._sim import Metrics, _scenario_arg

if TYPE_CHECKING:
    import matplotlib.axes
    import matplotlib.figure
    import pandas
else:
    from ._optional import OptionalModule

    matplotlib = OptionalModule("matplotlib")
    pandas = OptionalModule("pandas")

__all__ = ["Comparison", "Judgement", "MapAxes", "StabilityMap", "Verdict", "compare", "margins"]

COMPARE_METRICS: tuple[str, ...] = (
    "force_ratio",
    "free_motion_force_rms",
    "felt_stiffness",
    "contact_discrepancy_rms",
    "force_error_rms",
    "energy_injected",
)
"""The metrics :meth:`Comparison.plot` draws, one panel each."""

_LABELS = {
    "force_ratio": "peak $F_e$ / peak $F_h$",
    "free_motion_force_rms": "force felt in free motion (N)",
    "felt_stiffness": "felt wall stiffness (N/m)",
    "contact_discrepancy_rms": "$x_m - x_e$ in contact (m)",
    "force_error_rms": r"$F_h(t-\tau_1) - F_e$ (N)",
    "energy_injected": "energy injected (J)",
}


def _pyplot() -> Any:
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:
        raise ImportError(
            "plotting needs matplotlib: pip install 'steadyhand[plot]' (or pip install matplotlib)"
        ) from e
    return plt


def _scenario_data(scenario: Scenario | str) -> tuple[Any, str]:
    s = _scenario_arg(scenario)
    return s._to_data(), s.name


Verdict: TypeAlias = Literal["stable", "limit-cycle", "divergent"]
"""A run's verdict against its zero-delay reference (:class:`Judgement`)."""


@dataclass(frozen=True)
class Judgement:
    """A run judged against the scenario's zero-delay reference (the same scenario with
    τ1 = τ2 = 0 and no compensation): ``divergent`` when its peak force or position is far
    beyond the reference's, ``limit-cycle`` when its contact force oscillates where the
    reference's does not (``chatter``, the RMS of the high-passed ``F_e − F_e,ref(t − τ1)``
    over contact steps, in N), ``stable`` otherwise. An impedance hand cannot fool it the way it
    fools ``bounded``, whose ratio divides by the operator's own force."""

    verdict: Verdict
    chatter: float
    force_multiple: float
    """Peak ‖F_e‖ divided by the reference's."""
    reference_contact_force_rms: float
    """The reference's RMS contact force (N): what the chatter is compared with."""


@dataclass(frozen=True)
class Comparison:
    """The metrics of one scenario under several compensators."""

    scenario: str
    """Scenario name."""
    metrics: dict[str, Metrics]
    """Compensator name → its :class:`Metrics`, in the order asked for."""
    table: str
    """What ``steadyhand compare`` prints: a title line (scenario, duration, the Smith
    predictor's delay estimate), then the table (header, units, one line per compensator)."""
    judgements: dict[str, Judgement]
    """Compensator name → its :class:`Judgement` against the zero-delay reference."""

    @property
    def compensators(self) -> list[str]:
        """The compensators, in order."""
        return list(self.metrics)

    def __str__(self) -> str:
        return self.table

    def to_pandas(self) -> pandas.DataFrame:
        """One row per compensator (the index, in the order asked for), one column per metric.
        Needs pandas."""
        rows = [
            {"verdict": self.judgements[n].verdict, "chatter": self.judgements[n].chatter}
            | self.metrics[n].as_dict()
            for n in self.compensators
        ]
        return pandas.DataFrame(rows, index=pandas.Index(self.compensators, name="compensator"))

    def _repr_html_(self) -> str:
        """A notebook's view: the title line and the table of the verdict, chatter and
        :data:`COMPARE_METRICS` (plus bounded); divergent rows in red, limit cycles in
        orange."""
        import html

        title, *_ = self.table.splitlines()
        names = ("bounded", *COMPARE_METRICS)
        header = "".join(f"<th>{html.escape(_LABELS.get(n, n))}</th>" for n in names)
        header = f"<th>verdict</th><th>chatter (N)</th>{header}"
        colours = {"divergent": ' style="color:#c00"', "limit-cycle": ' style="color:#c60"'}
        body = []
        for comp in self.compensators:
            m = self.metrics[comp].as_dict()
            j = self.judgements[comp]
            style = colours.get(j.verdict, "")
            cells = f"<td>{j.verdict}</td><td>{j.chatter:.4g}</td>" + "".join(
                f"<td>{'yes' if m[n] else 'no'}</td>" if isinstance(m[n], bool)
                else f"<td>{float(m[n]):.4g}</td>"
                for n in names
            )
            body.append(f"<tr{style}><td>{html.escape(comp)}</td>{cells}</tr>")
        return (
            f"<b>{html.escape(title)}</b><table><tr><th>compensator</th>{header}</tr>"
            + "".join(body) + "</table>"
        )

    def plot(self, metrics: Sequence[str] = COMPARE_METRICS) -> matplotlib.figure.Figure:
        """One bar chart per metric, one bar per compensator; unbounded runs are hatched.
        Panels whose values span more than a factor 30 use a symmetric log scale (without
        compensation the forces are orders of magnitude larger)."""
        plt = _pyplot()
        cols = min(3, len(metrics))
        rows = math.ceil(len(metrics) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 3.2 * rows), squeeze=False)
        names = self.compensators
        for ax, key in zip(axes.flat, metrics, strict=False):
            values = [float(getattr(self.metrics[n], key)) for n in names]
            bars = ax.bar(names, values, color="tab:blue")
            for bar, n in zip(bars, names, strict=True):
                bar.set_gid(f"{n}:{key}")
                if not self.metrics[n].bounded:
                    # The hatch is drawn in the edge colour: it must differ from the fill.
                    bar.set_hatch("//")
                    bar.set_facecolor("tab:red")
                    bar.set_edgecolor("black")
            finite = [abs(v) for v in values if math.isfinite(v) and v != 0.0]
            symlog = bool(finite) and max(finite) / min(finite) > 30.0
            if symlog:
                ax.set_yscale("symlog", linthresh=min(finite))
            # A negative value (wave variables' passive energy) must show below the axis:
            # the bars' sticky edge at 0 would otherwise clip the autoscaled view there.
            lowest = min((v for v in values if math.isfinite(v)), default=0.0)
            if lowest < 0.0:
                ax.axhline(0.0, color="black", linewidth=0.6)
                ax.set_ylim(bottom=lowest * (3.0 if symlog else 1.15))
            ax.set_title(_LABELS.get(key, key), fontsize=10)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.set_visible(False)
        fig.suptitle(f"{self.scenario}: compensators compared (red: not bounded)")
        fig.tight_layout()
        return cast("matplotlib.figure.Figure", fig)


def compare(
    scenario: Scenario | str = "fig4",
    compensators: CompensatorName | Sequence[CompensatorName] | None = None,
    *,
    delay_estimate: float | None = None,
) -> Comparison:
    """Simulates ``scenario`` (a :class:`Scenario` or a preset name) once per compensator (all
    of them by default; one name or a list of names) and returns their metrics;
    ``delay_estimate`` (s) overrides the classic
    Smith predictor's estimate of τ1 + τ2 (default τ1(0) + τ2(0))."""
    data, name = _scenario_data(scenario)
    rows, table = _native.compare(
        data,
        _args.compensators("compensators", compensators),
        _args.optional_number("delay_estimate", delay_estimate),
    )
    return Comparison(
        scenario=name,
        metrics={n: Metrics._from_dict(m) for n, m, _ in rows},
        table=table,
        judgements={
            n: Judgement(
                verdict=cast(Verdict, j["verdict"]),
                chatter=float(j["chatter"]),
                force_multiple=float(j["force_multiple"]),
                reference_contact_force_rms=float(j["reference_contact_force_rms"]),
            )
            for n, _, j in rows
        },
    )


MapAxes: TypeAlias = Literal["model", "hand"]
"""What a :class:`StabilityMap` varies: the device model (m̂/m, b̂/b) or MMSP's hand estimate
(K̂_h/K_h, B̂_h/B_h)."""


@dataclass(frozen=True)
class StabilityMap:
    """The stability verdict of the linearized loop over model errors (paper figure 7), or over
    the errors of operator-aware MMSP's hand estimate (``axes="hand"``)."""

    scenario: str
    """Scenario name."""
    compensator: str
    """The scheme analysed (``none``, ``smith`` or ``mmsp``)."""
    axes: MapAxes
    """What the rows and columns vary."""
    rows: NDArray[np.float64]
    """The ratio of each row: m̂/m, or K̂_h/K_h."""
    columns: NDArray[np.float64]
    """The ratio of each column: b̂/b, or B̂_h/B_h."""
    abscissa: NDArray[np.float64]
    """Largest real part of the closed-loop roots (1/s), shape (rows, columns); < 0 stable."""
    round_trip: float
    """T = τ1 + τ2 analysed (s)."""
    order: int
    """Order of the delay approximation."""
    approximation: str
    """``"pade"`` or ``"cascade"`` (the paper's written formula)."""
    hand: tuple[float, float] | None
    """The impedance hand (K_h, B_h), or None for the paper's force input."""
    hand_estimate: tuple[float, float] | None = None
    """MMSP's hand estimate (K̂_h, B̂_h) of a model map (the scenario's ``[model.hand]``), or
    None."""

    def _ratios(self, axes: MapAxes, which: NDArray[np.float64], name: str) -> NDArray[np.float64]:
        if self.axes != axes:
            raise Error(f"a map over the {self.axes} has no {name}: use rows and columns")
        return which

    @property
    def mass_ratios(self) -> NDArray[np.float64]:
        """m̂/m of each row (a model map)."""
        return self._ratios("model", self.rows, "mass_ratios")

    @property
    def friction_ratios(self) -> NDArray[np.float64]:
        """b̂/b of each column (a model map)."""
        return self._ratios("model", self.columns, "friction_ratios")

    @property
    def stiffness_ratios(self) -> NDArray[np.float64]:
        """K̂_h/K_h of each row (a hand map)."""
        return self._ratios("hand", self.rows, "stiffness_ratios")

    @property
    def damping_ratios(self) -> NDArray[np.float64]:
        """B̂_h/B_h of each column (a hand map)."""
        return self._ratios("hand", self.columns, "damping_ratios")

    @property
    def stable(self) -> NDArray[np.bool_]:
        """Boolean map, True where every closed-loop root has a negative real part."""
        return self.abscissa < 0.0

    @property
    def stable_fraction(self) -> float:
        """Share of grid points that are stable."""
        return float(self.stable.mean())

    @property
    def faithful_below(self) -> float:
        """About n/T (rad/s): the approximation follows e^{−sT} only below this frequency."""
        return self.order / self.round_trip if self.round_trip > 0 else math.inf

    def plot(self, ax: matplotlib.axes.Axes | None = None) -> matplotlib.figure.Figure:
        """The map: colour = decay rate −max Re(s) (1/s, green stable, red unstable), the
        boundary as a black contour, the true model (or the matched hand estimate) (1, 1) as a
        cross."""
        plt = _pyplot()
        if ax is None:
            fig, ax = plt.subplots(figsize=(6.4, 5.0))
        else:
            fig = ax.figure
        margin = -self.abscissa
        finite = margin[np.isfinite(margin)]
        lim = float(np.max(np.abs(finite))) if finite.size else 1.0
        mesh = ax.pcolormesh(
            self.columns,
            self.rows,
            np.clip(margin, -lim, lim),
            cmap="RdYlGn",
            vmin=-lim,
            vmax=lim,
            shading="nearest",
        )
        mesh.set_gid("margin")
        if self.stable.any() and (~self.stable).any() and min(self.abscissa.shape) > 1:
            contour = ax.contour(
                self.columns, self.rows, margin, levels=[0.0], colors="k"
            )
            contour.set_gid("boundary")
        ax.plot([1.0], [1.0], "kx", markersize=10, gid="true-model")
        ax.set_xscale("log")
        ax.set_yscale("log")
        from matplotlib.ticker import FixedLocator, NullLocator, ScalarFormatter

        for axis, values in ((ax.xaxis, self.columns), (ax.yaxis, self.rows)):
            ticks = [t for t in (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0) if values.min() <= t <= values.max()]
            axis.set_major_locator(FixedLocator(ticks))
            axis.set_major_formatter(ScalarFormatter())
            axis.set_minor_locator(NullLocator())
        if self.axes == "hand":
            ax.set_xlabel(r"$\hat B_h / B_h$")
            ax.set_ylabel(r"$\hat K_h / K_h$")
        else:
            ax.set_xlabel(r"$\hat b / b$")
            ax.set_ylabel(r"$\hat m / m$")
        source = "force input" if self.hand is None else f"hand K_h={self.hand[0]:g}, B_h={self.hand[1]:g}"
        ax.set_title(
            f"{self.scenario} · {self.compensator} · T = {self.round_trip:g} s · "
            f"{self.approximation} {self.order} · {source}",
            fontsize=9,
        )
        fig.colorbar(mesh, ax=ax, label=r"decay rate $-\max\,\mathrm{Re}\,s$ (1/s)")
        fig.tight_layout()
        return cast("matplotlib.figure.Figure", fig)


def margins(
    scenario: Scenario | str = "fig4",
    compensator: CompensatorName = "mmsp",
    *,
    mass_ratios: Sequence[float] | NDArray[np.float64] | None = None,
    friction_ratios: Sequence[float] | NDArray[np.float64] | None = None,
    stiffness_ratios: Sequence[float] | NDArray[np.float64] | None = None,
    damping_ratios: Sequence[float] | NDArray[np.float64] | None = None,
    order: int = 4,
    cascade: bool = False,
    round_trip: float | None = None,
    hand: tuple[float, float] | None = None,
    force_input: bool = False,
    delay_estimate: float | None = None,
) -> StabilityMap:
    """The stability map of ``scenario``'s loop linearized in contact with its first wall.

    The ratios default to 25 × 49 log-spaced values between 0.25 and 4. ``round_trip``
    overrides T = τ1(0) + τ2(0); ``hand = (K_h, B_h)`` analyses an impedance hand instead of the
    paper's force input (``force_input=True`` forces the latter when the scenario's operator is
    a hand); ``order``/``cascade`` choose the delay approximation. At long delays raise the
    order: the approximation is faithful only below about ``order / T`` rad/s.

    With ``stiffness_ratios`` and/or ``damping_ratios`` the map is over operator-aware MMSP's
    hand estimate instead, K̂_h/K_h × B̂_h/B_h against the loop's hand (the device model stays
    the scenario's); a model map of a scenario with ``[model.hand]`` keeps its estimate."""
    data, name = _scenario_data(scenario)
    over_hand = stiffness_ratios is not None or damping_ratios is not None
    if over_hand and (mass_ratios is not None or friction_ratios is not None):
        raise Error("margins: give mass/friction ratios (a model map) or stiffness/damping "
                    "ratios (a hand map), not both")
    row_ratios = stiffness_ratios if over_hand else mass_ratios
    column_ratios = damping_ratios if over_hand else friction_ratios
    mr = np.geomspace(0.25, 4.0, 25) if row_ratios is None else np.asarray(row_ratios, float)
    fr = np.geomspace(0.25, 4.0, 49) if column_ratios is None else np.asarray(column_ratios, float)
    out = _native.stability_map(
        data,
        _args.compensator("compensator", compensator),
        [float(x) for x in mr],
        [float(x) for x in fr],
        _args.integer("order", order),
        bool(cascade),
        _args.optional_number("round_trip", round_trip),
        _args.number_pair("hand", hand, "(K_h, B_h)"),
        bool(force_input),
        _args.optional_number("delay_estimate", delay_estimate),
        "hand" if over_hand else "model",
    )
    rows, cols = len(out["rows"]), len(out["columns"])
    h, e = out["hand"], out["hand_estimate"]
    return StabilityMap(
        scenario=name,
        compensator=str(out["compensator"]),
        axes=cast(MapAxes, out["axes"]),
        rows=np.asarray(out["rows"], dtype=float),
        columns=np.asarray(out["columns"], dtype=float),
        abscissa=np.asarray(out["abscissa"], dtype=float).reshape(rows, cols),
        round_trip=float(out["round_trip"]),
        order=int(out["order"]),
        approximation=str(out["approximation"]),
        hand=None if h is None else (float(h[0]), float(h[1])),
        hand_estimate=None if e is None else (float(e[0]), float(e[1])),
    )
