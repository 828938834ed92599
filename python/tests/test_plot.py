"""steadyhand.plot and `python -m steadyhand.figures`."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import steadyhand as sh

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from steadyhand import plot  # noqa: E402

EXPECTED = {
    "fig4.png": (800, 600),
    "fig5-tau1.png": (800, 600),
    "fig5-tau2.png": (800, 600),
    "fig5-both.png": (800, 600),
    "fig6.png": (800, 600),
    "compare.png": (1100, 600),
    "shared-push.png": (1100, 600),
    "hand-contact.png": (1100, 600),
    "hand-estimate.png": (800, 600),
    "arm2-workspace.png": (800, 600),
}


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def test_figures_module_writes_every_png(tmp_path: Path) -> None:
    out = tmp_path / "figs"
    proc = subprocess.run(
        [sys.executable, "-m", "steadyhand.figures", str(out)],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(EXPECTED)
    for name, size in EXPECTED.items():
        assert _png_size(out / name) == size, name
        img = matplotlib.image.imread(out / name)
        assert img.shape[:2] == (size[1], size[0])
        assert img[..., :3].std() > 0.05, f"{name} looks blank"


def _lines(fig: object) -> dict[str, object]:
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines()}  # type: ignore[attr-defined]


def test_figure4_plots_the_simulated_trace() -> None:
    trace = sh.simulate("fig4")
    fig = plot.figure4(trace)
    try:
        lines = _lines(fig)
        for col in ("x_m", "x_e", "f_h", "f_e"):
            line = lines[col]
            np.testing.assert_array_equal(line.get_xdata(), trace.t)  # type: ignore[attr-defined]
            np.testing.assert_array_equal(line.get_ydata(), getattr(trace, col))  # type: ignore[attr-defined]
        wall = lines["wall"]
        assert set(wall.get_ydata()) == {0.2}  # type: ignore[attr-defined]
        assert "Figure 4" in fig._suptitle.get_text()  # type: ignore[attr-defined]
    finally:
        plt.close(fig)
    # without a trace it simulates the preset itself: same data
    fig = plot.figure4()
    try:
        np.testing.assert_array_equal(_lines(fig)["f_e"].get_ydata(), trace.f_e)  # type: ignore[attr-defined]
    finally:
        plt.close(fig)


@pytest.mark.parametrize("case", ["tau1", "tau2", "both"])
def test_figure5_adds_the_delays(case: str) -> None:
    trace = sh.simulate(f"fig5-{case}")
    fig = plot.figure5(case, trace)  # type: ignore[arg-type]
    try:
        assert len(fig.axes) == 3
        lines = _lines(fig)
        for col in ("x_m", "x_e", "f_h", "f_e", "tau1", "tau2"):
            np.testing.assert_array_equal(lines[col].get_ydata(), getattr(trace, col))  # type: ignore[attr-defined]
        varying = {"tau1": ["tau1"], "tau2": ["tau2"], "both": ["tau1", "tau2"]}[case]
        for col in varying:
            assert np.ptp(getattr(trace, col)) > 0.1
    finally:
        plt.close(fig)


def test_figure6_and_compare() -> None:
    fig = plot.figure6()
    try:
        trace = sh.simulate("fig6")
        np.testing.assert_array_equal(_lines(fig)["x_m"].get_ydata(), trace.x_m)  # type: ignore[attr-defined]
    finally:
        plt.close(fig)
    fig = plot.compare("fig4", ["none", "mmsp"])
    try:
        lines = _lines(fig)
        for comp in ("none", "mmsp"):
            trace = sh.simulate("fig4", comp)
            for col in ("x_m", "x_e", "f_h", "f_e"):
                np.testing.assert_array_equal(lines[f"{comp}:{col}"].get_ydata(), getattr(trace, col))  # type: ignore[attr-defined]
    finally:
        plt.close(fig)


def test_plot_trace_draws_one_component_of_an_n_dof_trace() -> None:
    from conftest import three_dof

    trace = sh.simulate(three_dof(2.0))
    fig = plot.plot_trace(trace, axis=1, delays=True)
    try:
        lines = _lines(fig)
        np.testing.assert_array_equal(lines["x_m"].get_ydata(), trace.x_m[:, 1])  # type: ignore[attr-defined]
        assert set(lines["wall"].get_ydata()) == {0.15}  # type: ignore[attr-defined]
    finally:
        plt.close(fig)


def test_missing_matplotlib_gives_a_clear_error() -> None:
    code = (
        "import sys; sys.modules['matplotlib'] = None; sys.modules['matplotlib.pyplot'] = None\n"
        "import steadyhand as sh\nfrom steadyhand import plot\n"
        "try:\n    plot.figure4()\nexcept ImportError as e:\n    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "steadyhand.plot needs matplotlib" in out.stdout


def test_shared_figure_draws_the_box_path_and_each_users_force() -> None:
    trace = sh.simulate_shared("shared-push")
    fig = plot.shared(trace)
    try:
        lines = _lines(fig)
        box = lines["body:box"]
        np.testing.assert_array_equal(box.get_xdata(), trace.bodies["box"].position[:, 0])  # type: ignore[attr-defined]
        assert "body:floor" not in lines, "bodies that did not move are left out"
        for name, user in zip(trace.names, trace.users):
            f = lines[f"force:{name}"]
            np.testing.assert_allclose(f.get_ydata(), np.linalg.norm(user.f_e_recv, axis=1))  # type: ignore[attr-defined]
            assert f"probe:{name}" in lines
        assert "2 users" in fig._suptitle.get_text()  # type: ignore[attr-defined]
    finally:
        plt.close(fig)


def test_comparison_plot_shows_negative_energy_and_hatches_unbounded_bars() -> None:
    from matplotlib.colors import to_rgba

    c = sh.compare("fig4", ["none", "wave", "mmsp"])
    wave_energy = c.metrics["wave"].energy_injected
    assert wave_energy < 0.0, "wave variables are passive: they absorb energy in contact"
    fig = c.plot()
    try:
        bars = {p.get_gid(): p for ax in fig.axes for p in ax.patches if p.get_gid()}
        energy = bars["wave:energy_injected"]
        assert energy.get_height() == wave_energy
        bottom, _ = energy.axes.get_ylim()
        assert bottom < wave_energy, f"the view starts at {bottom}, above wave's {wave_energy} J"
        unbounded = bars["none:force_ratio"]
        assert unbounded.get_hatch() == "//"
        assert to_rgba(unbounded.get_edgecolor()) != to_rgba(unbounded.get_facecolor()), (
            "a hatch drawn in the fill colour is invisible"
        )
        assert not bars["mmsp:force_ratio"].get_hatch()
    finally:
        plt.close(fig)


def test_the_plot_functions_type_hints_resolve_at_run_time() -> None:
    import typing

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    for f in (plot.figure4, plot.figure5, plot.figure6, plot.compare, plot.shared, plot.plot_trace):
        assert typing.get_type_hints(f)["return"] is Figure, f.__name__
    assert typing.get_type_hints(sh.Comparison.plot)["return"] is Figure
    hints = typing.get_type_hints(sh.StabilityMap.plot)
    assert hints["return"] is Figure and hints["ax"] == Axes | None
    import pandas
    assert typing.get_type_hints(sh.Trace.to_pandas)["return"] is pandas.DataFrame


def test_the_hand_figures_draw_the_runs_they_name() -> None:
    fig = plot.hand_contact()
    try:
        lines = _lines(fig)
        aware = sh.Scenario.preset("hand-contact-aware")
        np.testing.assert_array_equal(lines["mmsp-aware"].get_ydata(), sh.simulate(aware).f_e)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(lines["mmsp"].get_ydata(), sh.simulate("hand-contact").f_e)  # type: ignore[attr-defined]
        assert {"wave", "undelayed"} <= set(lines)
    finally:
        plt.close(fig)
    trace = sh.simulate("hand-contact-online")
    fig = plot.hand_estimate(trace)
    try:
        lines = _lines(fig)
        assert trace.hand_estimate is not None
        np.testing.assert_array_equal(lines["stiffness"].get_ydata(), trace.hand_estimate[:, 0])  # type: ignore[attr-defined]
        np.testing.assert_array_equal(lines["damping"].get_ydata(), trace.hand_estimate[:, 1])  # type: ignore[attr-defined]
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="no online hand estimate"):
        plot.hand_estimate(sh.simulate("hand-contact"))


def test_the_workspace_figure_marks_each_pose_by_its_verdict() -> None:
    wmap = sh.workspace_map(reaches=[0.28, 0.36], angles=np.radians([-10.0, 0.0]))
    fig = plot.workspace(wmap)
    try:
        lines = _lines(fig)
        stable = lines["stable"]
        xs = np.asarray(stable.get_xdata())  # type: ignore[attr-defined]
        assert len(xs) == int((wmap.outcome == "stable").sum()) == 2
        np.testing.assert_allclose(np.hypot(xs, stable.get_ydata()), 0.28)  # type: ignore[attr-defined]
        assert len(lines["limit-cycle"].get_xdata()) == 2  # type: ignore[attr-defined]
    finally:
        plt.close(fig)
