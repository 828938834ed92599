"""The paper's figures and compensator comparisons (needs matplotlib).

Each function returns a :class:`matplotlib.figure.Figure` (made with pyplot, so it shows in
notebooks and with ``plt.show()``; close it with ``plt.close(fig)`` when saving many). Every line
carries the trace column it draws as its ``gid`` (``"x_m"``, ``"f_e"``, ...; in
:func:`compare` prefixed with the compensator, ``"none:x_m"``) and a legend label.

- :func:`figure4` — paper figure 4: positions x_m, x_e and forces F_h, F_e over time (preset
  ``fig4``: stiff wall, constant delays τ1 = 1 s, τ2 = 0.5 s, matched model);
- :func:`figure5` — figure 5: the same plus the delays τ1(t), τ2(t) (presets ``fig5-tau1``,
  ``fig5-tau2``, ``fig5-both``);
- :func:`figure6` — figure 6: the model-error case (preset ``fig6``: m̂ = 0.3 kg, b̂ = 5 N·s/m);
- :func:`compare` — one scenario under several compensators, side by side;
- :func:`shared` — a shared scene (preset ``shared-push``): a top view of the bodies' paths
  and each user's probe, and each user's force over time;
- :func:`hand_contact` — an impedance hand on fig4's wall (preset ``hand-contact``): the
  contact force under plain MMSP, operator-aware MMSP and wave variables;
- :func:`hand_estimate` — the online hand estimate (preset ``hand-contact-online``) converging
  on the hand, and the contact force it holds;
- :func:`workspace` — the 2-link arm's workspace map (preset ``arm2``): verdicts over poses;
- :func:`plot_trace` — the layout they share, for any trace.

For N-DOF traces the component ``axis`` (default 0) is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal, cast

import numpy as np

from ._scenario import CompensatorName, Scenario
from ._scenario_types import RigidWorld
from ._sim import SharedTrace, Trace, simulate_shared

if TYPE_CHECKING:
    import matplotlib.axes
    import matplotlib.figure

    from ._workspace import WorkspaceMap
else:
    from ._optional import OptionalModule

    matplotlib = OptionalModule("matplotlib")

__all__ = [
    "compare",
    "figure4",
    "figure5",
    "figure6",
    "hand_contact",
    "hand_estimate",
    "plot_trace",
    "shared",
    "workspace",
]

FIGSIZE = (8.0, 6.0)
"""Size (inches) of the single-trace figures; at the default 100 dpi, 800 × 600 pixels."""
COMPARE_FIGSIZE = (11.0, 6.0)
"""Size (inches) of :func:`compare` figures; at 100 dpi, 1100 × 600 pixels."""


def _pyplot() -> Any:
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:
        raise ImportError(
            "steadyhand.plot needs matplotlib: pip install 'steadyhand[plot]' "
            "(or pip install matplotlib)"
        ) from e
    return plt


def _component(arr: np.ndarray[Any, Any], axis: int) -> np.ndarray[Any, Any]:
    return arr if arr.ndim == 1 else arr[:, axis]


def _wall_positions(trace: Trace, axis: int) -> list[float]:
    """Surfaces of the walls whose normal lies along ``axis`` (drawn as horizontal lines)."""
    out = []
    for w in trace.scenario.environment.walls:
        normal = np.asarray(w.normal, dtype=float)
        if np.count_nonzero(normal) == 1 and normal[axis] != 0.0:
            out.append(float(w.position[axis]))
    return out


def _draw_positions(ax: matplotlib.axes.Axes, trace: Trace, axis: int, prefix: str = "") -> None:
    t = trace.t
    ax.plot(t, _component(trace.x_m, axis), label="$x_m$ device", gid=f"{prefix}x_m", lw=1.2)
    ax.plot(t, _component(trace.x_e, axis), label="$x_e$ probe (VE)", gid=f"{prefix}x_e", lw=1.2)
    for i, p in enumerate(_wall_positions(trace, axis)):
        ax.axhline(p, color="0.4", ls=":", lw=1.0, label="wall" if i == 0 else None,
                   gid=f"{prefix}wall")
    ax.set_ylabel("position (m)")
    ax.legend(loc="upper right", fontsize="small")
    ax.grid(True, alpha=0.3)


def _draw_forces(ax: matplotlib.axes.Axes, trace: Trace, axis: int, prefix: str = "") -> None:
    t = trace.t
    ax.plot(t, _component(trace.f_h, axis), label="$F_h$ operator", gid=f"{prefix}f_h", lw=1.2)
    ax.plot(t, _component(trace.f_e, axis), label="$F_e$ environment", gid=f"{prefix}f_e", lw=1.2)
    ax.set_ylabel("force (N)")
    ax.legend(loc="upper right", fontsize="small")
    ax.grid(True, alpha=0.3)


def _draw_delays(ax: matplotlib.axes.Axes, trace: Trace, prefix: str = "") -> None:
    ax.plot(trace.t, trace.tau1, label=r"$\tau_1$ device→VE", gid=f"{prefix}tau1", lw=1.2)
    ax.plot(trace.t, trace.tau2, label=r"$\tau_2$ VE→device", gid=f"{prefix}tau2", lw=1.2)
    ax.set_ylabel("delay (s)")
    ax.legend(loc="upper right", fontsize="small")
    ax.grid(True, alpha=0.3)


def _title(trace: Trace) -> str:
    s = trace.scenario
    verdict = "bounded" if trace.metrics.bounded else "NOT bounded"
    return f"{s.name} · {trace.compensator} · {verdict}"


def plot_trace(
    trace: Trace,
    *,
    delays: bool = False,
    title: str | None = None,
    axis: int = 0,
    figsize: tuple[float, float] = FIGSIZE,
) -> matplotlib.figure.Figure:
    """Positions (x_m, x_e, wall surfaces) and forces (F_h, F_e) of ``trace`` over time, with a
    third panel of the delays τ1(t), τ2(t) when ``delays`` is true."""
    plt = _pyplot()
    rows = 3 if delays else 2
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=figsize, squeeze=False)
    ax = axes[:, 0]
    _draw_positions(ax[0], trace, axis)
    _draw_forces(ax[1], trace, axis)
    if delays:
        _draw_delays(ax[2], trace)
    ax[-1].set_xlabel("time (s)")
    fig.suptitle(title if title is not None else _title(trace))
    fig.tight_layout()
    return cast("matplotlib.figure.Figure", fig)


def _trace_of(trace: Trace | None, preset: str, compensator: str) -> Trace:
    from ._sim import simulate

    return trace if trace is not None else simulate(Scenario.preset(preset), compensator)


def figure4(trace: Trace | None = None, *, compensator: CompensatorName = "mmsp") -> matplotlib.figure.Figure:
    """Paper figure 4: contact with a stiff wall under constant delays (τ1 = 1 s, τ2 = 0.5 s),
    matched model. Simulates preset ``fig4`` unless ``trace`` is given."""
    tr = _trace_of(trace, "fig4", compensator)
    return plot_trace(tr, title=f"Figure 4 — {_title(tr)}: constant delays")


def figure5(
    case: Literal["tau1", "tau2", "both"] = "tau1",
    trace: Trace | None = None,
    *,
    compensator: CompensatorName = "mmsp",
) -> matplotlib.figure.Figure:
    """Paper figure 5: as figure 4 with time-varying delays, plus a panel of τ1(t) and τ2(t).
    ``case`` picks the preset ``fig5-tau1``, ``fig5-tau2`` or ``fig5-both``; simulated unless
    ``trace`` is given."""
    if case not in ("tau1", "tau2", "both"):
        raise ValueError(f"case must be 'tau1', 'tau2' or 'both' (got {case!r})")
    tr = _trace_of(trace, f"fig5-{case}", compensator)
    what = {"tau1": "τ1(t) varying", "tau2": "τ2(t) varying", "both": "τ1(t), τ2(t) varying"}
    return plot_trace(tr, delays=True, title=f"Figure 5 — {_title(tr)}: {what[case]}")


def figure6(trace: Trace | None = None, *, compensator: CompensatorName = "mmsp") -> matplotlib.figure.Figure:
    """Paper figure 6: figure 4 with model error (m̂ = 0.3 kg, b̂ = 5 N·s/m against
    m = 0.2 kg, b = 3 N·s/m). Simulates preset ``fig6`` unless ``trace`` is given."""
    tr = _trace_of(trace, "fig6", compensator)
    m, d = tr.scenario.model, tr.scenario.device
    return plot_trace(
        tr,
        title=(
            f"Figure 6 — {_title(tr)}: model error "
            f"(m̂ = {m.mass:g} kg, b̂ = {m.friction:g} N·s/m vs m = {d.mass:g}, b = {d.friction:g})"
        ),
    )


def compare(
    scenario: Scenario | str = "fig4",
    compensators: Sequence[CompensatorName] | None = None,
    *,
    traces: Sequence[Trace] | None = None,
    axis: int = 0,
    figsize: tuple[float, float] = COMPARE_FIGSIZE,
) -> matplotlib.figure.Figure:
    """One scenario under several compensators, one column each (positions above, forces
    below; each panel keeps its own scale, since without compensation the forces are orders of
    magnitude larger). ``compensators`` defaults to all of them; pass ``traces`` to plot runs
    already made instead."""
    plt = _pyplot()
    if traces is None:
        from . import compensators as all_compensators

        s = Scenario.preset(scenario) if isinstance(scenario, str) else scenario
        names = list(compensators) if compensators is not None else all_compensators()
        from ._sim import simulate

        traces = [simulate(s, c) for c in names]
    if not traces:
        raise ValueError("compare() needs at least one compensator or trace")
    fig, axes = plt.subplots(2, len(traces), sharex=True, figsize=figsize, squeeze=False)
    for col, tr in enumerate(traces):
        prefix = f"{tr.compensator}:"
        _draw_positions(axes[0, col], tr, axis, prefix)
        _draw_forces(axes[1, col], tr, axis, prefix)
        verdict = "bounded" if tr.metrics.bounded else "NOT bounded"
        axes[0, col].set_title(
            f"{tr.compensator}: {verdict}, peak $F_e$ = {tr.metrics.peak_f_e:.3g} N"
        )
        axes[1, col].set_xlabel("time (s)")
    fig.suptitle(f"{traces[0].scenario.name}: compensators compared")
    fig.tight_layout()
    return cast("matplotlib.figure.Figure", fig)


def shared(
    trace: SharedTrace | None = None,
    *,
    preset: str = "shared-push",
    compensator: CompensatorName = "mmsp",
    figsize: tuple[float, float] = COMPARE_FIGSIZE,
) -> matplotlib.figure.Figure:
    """A shared scene: on the left a top view (x, y) of every moving body's path (a dot where
    it started, a square where it ended), each user's probe path and the target; on the right
    each user's felt force ‖α F_e(t − τ2)‖ over time. Simulates ``preset`` (default
    ``shared-push``) unless ``trace`` is given. Lines carry ``gid``s ``"body:NAME"``,
    ``"probe:USER"`` and ``"force:USER"``."""
    plt = _pyplot()
    tr = trace if trace is not None else simulate_shared(preset, compensator)
    fig, (top, force) = plt.subplots(1, 2, figsize=figsize)
    for name, body in tr.bodies.items():
        p = body.position
        if np.ptp(p[:, :2], axis=0).max() < 1e-4:
            continue  # it did not move: the floor, a stop
        (line,) = top.plot(p[:, 0], p[:, 1], lw=2, label=name, gid=f"body:{name}")
        top.plot(p[0, 0], p[0, 1], "o", color=line.get_color())
        top.plot(p[-1, 0], p[-1, 1], "s", color=line.get_color())
    origins = [u.origin or [0.0, 0.0, 0.0] for u in tr.scenario.users] or [[0.0, 0.0, 0.0]]
    t = None
    for i, (name, user) in enumerate(zip(tr.names, tr.users)):
        x_e = user.x_e if user.x_e.ndim == 2 else user.x_e[:, None]
        if x_e.shape[1] >= 2:
            o = origins[i] if i < len(origins) else [0.0, 0.0, 0.0]
            top.plot(
                o[0] + x_e[:, 0], o[1] + x_e[:, 1], ":", lw=1, label=f"{name}'s probe",
                gid=f"probe:{name}",
            )
        f = user.f_e_recv if user.f_e_recv.ndim == 1 else np.linalg.norm(user.f_e_recv, axis=1)
        t = user.t
        rt = user.tau1[0] + user.tau2[0]
        force.plot(
            t, np.abs(f), lw=1, label=f"{name} (round trip {rt * 1000:.0f} ms)", gid=f"force:{name}"
        )
    world = tr.scenario.world
    target = world.target if isinstance(world, RigidWorld) else None
    if target is not None:
        top.plot(target.position[0], target.position[1], "x", ms=12, color="k", label="target")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    top.set_title("top view")
    top.axis("equal")
    top.legend(fontsize="small")
    force.set_xlabel("time (s)")
    force.set_ylabel("felt force (N)")
    force.set_title("each user's force")
    force.legend(fontsize="small")
    verdict = "bounded" if tr.bounded else "NOT bounded"
    fig.suptitle(f"{tr.scenario.name} · {tr.compensator} · {len(tr.users)} users · {verdict}")
    fig.tight_layout()
    return cast("matplotlib.figure.Figure", fig)


def _norm(arr: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    return arr if arr.ndim == 1 else np.linalg.norm(arr, axis=1)


def hand_contact(
    *,
    preset: str = "hand-contact",
    figsize: tuple[float, float] = COMPARE_FIGSIZE,
) -> matplotlib.figure.Figure:
    """An impedance hand held 5 cm inside fig4's wall (preset ``hand-contact``: K_h = 1000 N/m,
    50 ms of round trip): the contact force F_e under plain MMSP (a limit cycle), wave variables
    (steady, but a soft wall) and operator-aware MMSP (``hand-contact-aware``: the undelayed
    loop's force), against the undelayed loop itself. Lines carry ``gid``s ``"mmsp"``,
    ``"wave"``, ``"mmsp-aware"`` and ``"undelayed"``."""
    from ._sim import simulate

    plt = _pyplot()
    base = Scenario.preset(preset)
    aware = base.copy()
    aware.model.hand = {"stiffness": 1000.0, "damping": 5.0}
    undelayed = base.copy()
    undelayed.delays.tau1 = 0.0
    undelayed.delays.tau2 = 0.0
    runs = [
        ("undelayed", "undelayed loop (no delay)", simulate(undelayed, "none"), "k:"),
        ("mmsp", "plain MMSP", simulate(base, "mmsp"), "C3-"),
        ("wave", "wave variables", simulate(base, "wave"), "C1-"),
        ("mmsp-aware", "operator-aware MMSP", simulate(aware, "mmsp"), "C0-"),
    ]
    fig, (whole, late) = plt.subplots(1, 2, figsize=figsize)
    for gid, label, tr, style in runs:
        f = _norm(tr.f_e)
        whole.plot(tr.t, f, style, lw=1, label=label, gid=gid)
        tail = tr.t >= tr.t[-1] - 1.0
        late.plot(tr.t[tail], f[tail], style, lw=1, label=label)
    whole.set_title("contact force $F_e$")
    late.set_title("the last second")
    for ax in (whole, late):
        ax.set_xlabel("time (s)")
        ax.set_ylabel("force (N)")
    whole.legend(fontsize="small")
    rt = base.delays.tau1.delay + base.delays.tau2.delay  # type: ignore[union-attr]
    fig.suptitle(f"{preset}: an impedance hand on the wall, round trip {rt * 1000:.0f} ms")
    fig.tight_layout()
    return cast("matplotlib.figure.Figure", fig)


def hand_estimate(
    trace: Trace | None = None,
    *,
    figsize: tuple[float, float] = FIGSIZE,
) -> matplotlib.figure.Figure:
    """The online hand estimate (preset ``hand-contact-online`` unless ``trace`` is given):
    K̂_h and B̂_h over time against the true hand (dashed), and the contact force F_e the
    estimate holds. Lines carry ``gid``s ``"stiffness"``, ``"damping"`` and ``"f_e"``."""
    from ._sim import simulate

    plt = _pyplot()
    tr = trace if trace is not None else simulate("hand-contact-online", "mmsp")
    if tr.hand_estimate is None:
        raise ValueError("the trace has no online hand estimate ([model.hand] estimate = 'online')")
    hand = tr.scenario.operator
    fig, (k_ax, b_ax, f_ax) = plt.subplots(3, 1, sharex=True, figsize=figsize)
    k_ax.plot(tr.t, tr.hand_estimate[:, 0], lw=1.5, label="$\\hat K_h$", gid="stiffness")
    b_ax.plot(tr.t, tr.hand_estimate[:, 1], lw=1.5, label="$\\hat B_h$", gid="damping")
    if hand.kind == "impedance":
        k_ax.axhline(hand.stiffness, ls="--", color="k", lw=1, label="$K_h$")  # type: ignore[union-attr]
        b_ax.axhline(hand.damping, ls="--", color="k", lw=1, label="$B_h$")  # type: ignore[union-attr]
    f_ax.plot(tr.t, _norm(tr.f_e), lw=1, color="C3", label="$F_e$", gid="f_e")
    k_ax.set_ylabel("N/m")
    b_ax.set_ylabel("N·s/m")
    f_ax.set_ylabel("N")
    f_ax.set_xlabel("time (s)")
    for ax in (k_ax, b_ax, f_ax):
        ax.legend(fontsize="small", loc="lower right")
    k_ax.set_title("the hand estimate the model copies use")
    fig.suptitle(f"{tr.scenario.name}: the hand estimated online")
    fig.tight_layout()
    return cast("matplotlib.figure.Figure", fig)


_OUTCOME_STYLE = {
    "stable": ("o", "C2", "stable"),
    "limit-cycle": ("s", "C1", "limit cycle"),
    "divergent": ("X", "C3", "divergent"),
    "no-contact": ("x", "0.6", "no contact (wall out of reach)"),
}


def workspace(
    wmap: WorkspaceMap | None = None,
    *,
    figsize: tuple[float, float] = FIGSIZE,
) -> matplotlib.figure.Figure:
    """The 2-link arm's workspace map (preset ``arm2`` on the default grid unless ``wmap`` is
    given), top view: each home pose a marker coloured by verdict, on the shading of the
    largest apparent mass there; the base at the origin. Marker groups carry ``gid``s
    ``"stable"``, ``"limit-cycle"``, ``"divergent"`` and ``"no-contact"``."""
    from ._workspace import workspace_map

    plt = _pyplot()
    m = wmap if wmap is not None else workspace_map()
    r, a = np.meshgrid(m.reaches, m.angles, indexing="ij")
    x, y = r * np.cos(a), r * np.sin(a)
    fig, ax = plt.subplots(figsize=figsize)
    heavy = m.apparent_mass[..., 1]
    shade = ax.scatter(x, y, c=heavy, s=900, marker="s", cmap="Blues", alpha=0.5, vmin=0.0)
    fig.colorbar(shade, ax=ax, label="largest apparent mass (kg)")
    for outcome, (marker, color, label) in _OUTCOME_STYLE.items():
        mask = m.outcome == outcome
        if mask.any():
            ax.plot(x[mask], y[mask], marker, ls="", color=color, ms=9, label=label, gid=outcome)
    ax.plot([0.0], [0.0], "k^", ms=10, label="base")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.axis("equal")
    ax.legend(fontsize="small", loc="lower left")
    ax.set_title(
        f"constant model $\\hat M$ = {m.model[0]} kg, $\\hat B$ = {m.model[1]} N·s/m; "
        f"stable at {m.share('stable') * 100:.0f} % of the poses in contact",
        fontsize="medium",
    )
    fig.suptitle(f"{m.scenario} · {m.compensator}: the task from every home pose")
    fig.tight_layout()
    return cast("matplotlib.figure.Figure", fig)
