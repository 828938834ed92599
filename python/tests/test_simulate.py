"""simulate(): agreement with the CLI, columns, dtypes and shapes, array inputs."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

import steadyhand as sh
from conftest import three_dof


def _close(a: object, b: object) -> bool:
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, int) and isinstance(b, int):
        return a == b
    assert isinstance(a, (int, float)) and isinstance(b, (int, float))
    return abs(a - b) <= 1e-12 * max(1.0, abs(a), abs(b))


@pytest.mark.parametrize("compensator", ["mmsp", "none"])
def test_metrics_equal_the_cli(steadyhand_bin: Path, compensator: str) -> None:
    out = subprocess.run(
        [str(steadyhand_bin), "sim", "fig4", "--json", "--compensator", compensator],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    cli = json.loads(out)
    ours = sh.simulate(sh.Scenario.preset("fig4"), compensator).metrics.as_dict()
    assert set(ours) == set(cli)
    for name, value in cli.items():
        if value is None:  # serde_json writes a non-finite float as null
            assert not math.isfinite(ours[name]), name
        else:
            assert _close(ours[name], value), f"{name}: python {ours[name]!r} vs cli {value!r}"


def test_cli_preset_toml_reads_back_as_the_same_scenario(steadyhand_bin: Path) -> None:
    for name in sh.presets():
        text = subprocess.run(
            [str(steadyhand_bin), "presets", "--toml", name],
            check=True, capture_output=True, text=True,
        ).stdout
        assert sh.Scenario.from_toml(text) == sh.Scenario.preset(name)


def test_columns_dtypes_and_shapes_1dof() -> None:
    trace = sh.simulate("fig4")
    assert trace.COLUMNS == sh.COLUMNS == (
        "t", "f_h", "x_m", "v_m", "x_h", "v_h", "x_mr", "v_mr", "x_e", "v_e", "f_e",
        "f_e_recv", "tau1", "tau2",
    )
    assert len(trace) == trace.steps == 20_000 and trace.dof == 1 and trace.dt == 0.001
    for name in trace.COLUMNS:
        arr = getattr(trace, name)
        assert isinstance(arr, np.ndarray) and arr.dtype == np.float64, name
        assert arr.shape == (20_000,), name
        assert arr is trace.column(name)
    np.testing.assert_array_equal(trace.t, np.arange(20_000) * 0.001)
    assert set(trace.to_dict()) == set(trace.COLUMNS)
    assert [f.name for f in dataclasses.fields(sh.Metrics)] == list(trace.metrics.as_dict())
    assert trace.metrics.bounded is True and trace.metrics.steps == 20_000
    with pytest.raises(dataclasses.FrozenInstanceError):
        trace.metrics.bounded = False  # type: ignore[misc]


def test_n_dof_shapes() -> None:
    s = three_dof()
    trace = sh.simulate(s)
    n = s.steps
    assert trace.dof == 3
    for name in trace.COLUMNS:
        arr = getattr(trace, name)
        expected = (n,) if name in ("t", "tau1", "tau2") else (n, 3)
        assert arr.shape == expected and arr.dtype == np.float64, name
    # the force runs along the given direction, scaled
    np.testing.assert_allclose(trace.f_h[:, 1], trace.f_h[:, 0] * 0.8 / 0.6, rtol=1e-12)
    assert np.all(trace.f_h[:, 2] == 0.0)
    assert trace.metrics.bounded
    assert trace.x_e[:, 0].max() <= 0.2 + 0.01 and trace.x_e[:, 1].max() <= 0.15 + 0.01


def test_to_pandas_has_the_csv_columns() -> None:
    import pandas as pd
    df = sh.simulate(three_dof(1.0)).to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns[:4]) == ["t", "f_h_0", "f_h_1", "f_h_2"]
    assert list(df.columns[-2:]) == ["tau1", "tau2"] and len(df) == 1000
    df1 = sh.simulate("fig4").to_pandas()
    assert list(df1.columns) == list(sh.COLUMNS)


def test_per_step_delay_of_constant_value_equals_the_constant_delay() -> None:
    base = sh.Scenario.preset("fig4")
    reference = sh.simulate(base)
    for field in ("tau1", "tau2"):
        s = base.copy()
        value = getattr(s.delays, field).delay
        setattr(s.delays, field, np.full(s.steps, value))
        trace = sh.simulate(s)
        for name in trace.COLUMNS:
            np.testing.assert_array_equal(getattr(trace, name), getattr(reference, name), name)


def test_sampled_force_equal_to_the_sinusoid_gives_the_same_trace() -> None:
    base = sh.Scenario.preset("fig4")
    reference = sh.simulate(base)
    sig = base.operator.signal  # type: ignore[union-attr]
    assert isinstance(sig, sh.SinusoidSignal)
    t = base.time
    s = base.copy()
    s.set_force(sig.offset + sig.amplitude * np.sin(2.0 * np.pi * sig.frequency * t + sig.phase))
    trace = sh.simulate(s)
    # The simulator advances a sinusoid by rotating (sin, cos) through each step's phase
    # increment, which agrees with numpy's sin to within a few ulps of the force (1.2e-14 N
    # over fig4's 20 s here).
    np.testing.assert_allclose(trace.f_h, reference.f_h, rtol=0, atol=1e-13)
    for name in trace.COLUMNS:
        np.testing.assert_allclose(getattr(trace, name), getattr(reference, name), rtol=0,
                                   atol=1e-9, err_msg=name)


def test_the_uncompensated_loop_goes_wrong() -> None:
    mmsp = sh.simulate("fig4", "mmsp").metrics
    none = sh.simulate("fig4", "none").metrics
    assert mmsp.bounded and not none.bounded
    assert none.peak_f_e > 50 * mmsp.peak_f_h
    assert sh.compensators() == ["none", "smith", "wave", "tdpa", "mmsp"]


def test_the_gil_is_released_while_rust_simulates() -> None:
    import threading

    s = sh.Scenario.preset("fig4")
    s.duration = 200.0
    worker = threading.Thread(target=lambda: sh.simulate(s))
    spins = 0
    worker.start()
    while worker.is_alive():
        spins += 1
    worker.join()
    # holding the GIL for the whole run would leave this thread a handful of iterations
    assert spins > 1000
