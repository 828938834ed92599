"""What a haptics researcher reaches for after a run: labelled arrays, plots of any trace or
sweep, CSV, DataFrames, and notebook views."""

from __future__ import annotations

import base64
import subprocess
from pathlib import Path

import numpy as np
import pytest

import steadyhand as sh

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _sweep() -> sh.SweepResult:
    s = sh.Scenario.preset("fig4")
    s.duration = 4.0
    return sh.sweep(
        s, "none", progress=False,
        grids={"delays.tau1.delay": [0.0, 0.5], "environment.walls[0].stiffness": [100.0, 1000.0, 20000.0]},
    )


def test_a_sweep_is_a_labelled_xarray_dataset() -> None:
    import xarray as xr
    r = _sweep()
    ds = r.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert ds.sizes == {"delays.tau1.delay": 2, "environment.walls[0].stiffness": 3}
    assert ds["bounded"].dtype == bool and ds.attrs["compensator"] == "none"
    # Selecting by value is the same point as indexing the plain arrays.
    picked = ds["peak_f_e"].sel({"delays.tau1.delay": 0.5, "environment.walls[0].stiffness": 1000.0})
    assert float(picked) == r.peak_f_e[1, 1]
    np.testing.assert_array_equal(ds["bounded"].values, r.bounded)


def test_a_shared_sweep_has_a_user_dimension() -> None:
    s = sh.Scenario.preset("shared-walls")
    s.duration = 0.5
    r = sh.sweep(s, progress=False, **{"users[0].alpha": [0.5, 1.0]})
    ds = r.to_xarray()
    assert r.users == len(s.users) and ds.sizes["user"] == r.users
    assert ds["bounded"].dims == ("users[0].alpha", "user")
    np.testing.assert_array_equal(ds["peak_f_e"].sel(user=2).values, r.peak_f_e[:, 2])


def test_sweep_plot_draws_the_map_over_two_axes_and_a_line_over_one() -> None:
    r = _sweep()
    fig = r.plot()
    try:
        (ax,) = [a for a in fig.axes if a.get_images()]
        image = ax.get_images()[0]
        assert image.get_gid() == "bounded"
        np.testing.assert_array_equal(image.get_array(), r.bounded.astype(float))
        assert [t.get_text() for t in ax.get_xticklabels()] == ["100", "1000", "20000"]
        assert ax.get_ylabel() == "delays.tau1.delay"
    finally:
        plt.close(fig)
    fig = r.plot("peak_f_e")
    try:
        assert len(fig.axes) == 2, "a heat map has its colour bar"
    finally:
        plt.close(fig)
    one = sh.sweep("fig4", progress=False, duration=[1.0, 2.0])
    fig = one.plot("peak_f_e")
    try:
        line = fig.axes[0].get_lines()[0]
        np.testing.assert_array_equal(line.get_ydata(), one.peak_f_e)
    finally:
        plt.close(fig)
    three = sh.sweep("fig4", progress=False, duration=[1.0], alpha=[1.0], dt=[0.001])
    with pytest.raises(sh.Error, match="draws one or two axes, this sweep has 3"):
        three.plot()


def test_trace_plot_is_the_figure4_layout_with_delays_when_they_vary() -> None:
    trace = sh.simulate("fig5-tau1")
    fig = trace.plot()
    try:
        assert len(fig.axes) == 3, "a time-varying delay adds the delay panel"
        lines = {l.get_gid(): l for a in fig.axes for l in a.get_lines()}
        np.testing.assert_array_equal(lines["x_m"].get_ydata(), trace.x_m)
        np.testing.assert_array_equal(lines["tau1"].get_ydata(), trace.tau1)
    finally:
        plt.close(fig)
    fig = sh.simulate("fig4").plot()
    try:
        assert len(fig.axes) == 2
    finally:
        plt.close(fig)


def test_trace_to_csv_is_byte_for_byte_sims_csv(tmp_path: Path, steadyhand_bin: Path) -> None:
    for preset in ("fig4", "fig4-3dof"):
        cli = tmp_path / f"{preset}.cli.csv"
        subprocess.run(
            [str(steadyhand_bin), "sim", preset, "--duration", "2", "--csv", str(cli)],
            check=True, capture_output=True,
        )
        s = sh.Scenario.preset(preset)
        s.duration = 2.0
        ours = tmp_path / f"{preset}.py.csv"
        sh.simulate(s).to_csv(ours)
        assert ours.read_bytes() == cli.read_bytes(), preset
    with pytest.raises(OSError):
        sh.simulate(s).to_csv(tmp_path / "no-such-dir" / "x.csv")


def test_comparison_to_pandas_has_a_row_per_compensator() -> None:
    import pandas as pd
    s = sh.Scenario.preset("fig4")
    s.duration = 3.0
    c = sh.compare(s, ["none", "mmsp"])
    df = c.to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.index) == ["none", "mmsp"]
    assert df.loc["mmsp", "peak_f_e"] == c.metrics["mmsp"].peak_f_e
    assert not df.loc["none", "bounded"] and df.loc["mmsp", "bounded"]


def test_notebook_views_show_the_scenario_the_metrics_and_the_tables() -> None:
    s = sh.Scenario.preset("fig4")
    s.duration = 2.0
    html = s._repr_html_()
    assert "<details>" in html and "fig4" in html and "[device]" in html, "the TOML, collapsed"
    s.delays.tau2 = sh.SinusoidDelay(0.5, 0.5, 2.0)
    assert "not causal" in s._repr_html_()
    trace = sh.simulate("fig4")
    html = trace._repr_html_()
    assert "peak_f_e" in html and "bounded" in html
    png = html.split('src="data:image/png;base64,')[1].split('"')[0]
    assert base64.b64decode(png)[:8] == b"\x89PNG\r\n\x1a\n", "a small plot, inline"
    c = sh.compare(s, ["none", "mmsp"])
    html = c._repr_html_()
    assert html.count("<tr") == 3 and 'style="color:#c00"' in html, "none is unbounded: red"
    r = _sweep()
    html = r._repr_html_()
    assert html.count("<tr>") == 1 + r.size, "a header and one row per point"
    assert "environment.walls[0].stiffness" in html
