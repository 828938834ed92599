"""Scenarios: presets, keyword construction, TOML, attribute access, per-step arrays."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

import steadyhand as sh


def test_every_preset_loads_and_round_trips_through_toml() -> None:
    assert sh.presets() == [
        "fig4", "fig5-tau1", "fig5-tau2", "fig5-both", "fig6", "fig4-3dof",
        "shared-walls", "shared-push", "shared-squeeze", "hand-contact", "hand-contact-aware",
        "hand-contact-online", "arm2",
    ]
    for name in sh.presets():
        s = sh.Scenario.preset(name)
        assert s.name == name
        back = sh.Scenario.from_toml(s.to_toml())
        assert back == s
        assert sh.Scenario.from_dict(s.to_dict()) == s


def test_preset_fields_are_attributes_with_the_core_values() -> None:
    s = sh.Scenario.preset("fig4")
    assert (s.duration, s.dt, s.dof, s.alpha) == (20.0, 0.001, 1, 1.0)
    assert (s.device.mass, s.device.friction) == (0.2, 3.0)
    assert s.model == sh.Model(s.device.mass, s.device.friction)
    assert isinstance(s.operator, sh.ForceOperator)
    assert s.operator.signal == sh.SinusoidSignal(1.0, 0.25, phase=0.0, offset=0.5)
    assert s.environment.coupling == sh.Coupling(1000.0, 10.0)
    assert s.environment.probe == sh.Probe(0.02, 0.5)
    assert s.environment.walls == [sh.Wall([0.2], [-1.0], 3000.0, 2.0)]
    assert s.delays.tau1 == sh.ConstantDelay(1.0)
    assert s.delays.tau2 == sh.ConstantDelay(0.5)
    assert s.steps == 20_000
    assert s.time[-1] == 19_999 * 0.001
    fig5 = sh.Scenario.preset("fig5-tau1")
    assert isinstance(fig5.delays.tau1, sh.PiecewiseLinearDelay)
    assert fig5.delays.tau1.points.shape[1] == 2
    assert sh.Scenario.preset("fig6").model == sh.Model(0.3, 5.0)


def test_nested_fields_are_settable_and_reach_the_simulator() -> None:
    s = sh.Scenario.preset("fig4")
    s.device.mass = 0.3
    s.model.mass = 0.3
    s.delays.tau1 = 0.25  # a number is a constant delay
    s.environment.walls[0].stiffness = 5000.0
    s.operator.signal.amplitude = 0.8  # type: ignore[union-attr]
    assert s.delays.tau1 == sh.ConstantDelay(0.25)
    text = s.to_toml()
    assert "mass = 0.3" in text and "stiffness = 5000.0" in text and "delay = 0.25" in text
    trace = sh.simulate(s)
    assert trace.scenario.device.mass == 0.3
    assert trace.tau1[0] == 0.25
    assert trace.f_h.max() == pytest.approx(0.5 + 0.8)


def test_keyword_construction_with_defaults() -> None:
    s = sh.Scenario(duration=2.0, force=1.0)
    assert s.name == "custom" and s.dt == 0.001 and s.dof == 1
    assert s.device == sh.MassDamper(0.2, 3.0) and s.model == sh.Model(0.2, 3.0, hand=None)
    assert s.model is not s.device
    assert s.environment.walls == [] and s.delays.tau1 == sh.ConstantDelay(0.0)
    assert s.operator == sh.ForceOperator(sh.ConstantSignal(1.0))
    full = sh.Scenario(
        name="mine",
        duration=5.0,
        dt=0.002,
        device=sh.MassDamper(mass=0.25, friction=2.0),
        model=sh.MassDamper(0.3, 2.5),
        operator=sh.ImpedanceOperator(200.0, 5.0, sh.RampSignal(0.1, 0.5, 2.0)),
        environment=sh.Environment(walls=[sh.Wall([0.15], [-1.0], stiffness=2000.0)]),
        delays=sh.Delays(tau1=sh.SinusoidDelay(0.5, 0.2, 4.0), tau2=0.3),
    )
    assert full.steps == 2500
    back = sh.Scenario.from_toml(full.to_toml())
    assert back == full
    trace = sh.simulate(full)
    assert trace.metrics.steps == 2500


def test_repr_shows_the_fields() -> None:
    s = sh.Scenario.preset("fig4")
    r = repr(s)
    for text in ("Scenario(name='fig4'", "MassDamper(mass=0.2, friction=3.0)", "ConstantDelay(delay=1.0)",
                 "Wall(position=[0.2], normal=[-1.0], stiffness=3000.0, damping=2.0)"):
        assert text in r
    s.delays.tau2 = np.full(s.steps, 0.5)
    assert "PerStepDelay(values=array([0.5, 0.5, ..., 0.5, 0.5], shape=(20000,)), dt=None)" in repr(s)


def test_toml_file_round_trip(tmp_path: Path) -> None:
    s = sh.Scenario.preset("fig5-both")
    path = tmp_path / "mine.toml"
    s.save(path)
    assert sh.Scenario.load(path) == s
    text = """
name = "tiny"
duration = 1.0
device = { mass = 0.2, friction = 3.0 }
model  = { mass = 0.2, friction = 3.0 }
[operator]
kind = "force"
signal = { kind = "step", amplitude = 1.0, at = 0.1 }
[environment]
coupling = { stiffness = 1000.0, damping = 10.0 }
probe = { mass = 0.02, damping = 0.5 }
[delays]
tau1 = { kind = "constant", delay = 0.1 }
tau2 = { kind = "constant", delay = 0.1 }
"""
    tiny = sh.Scenario.from_toml(text)
    assert tiny.dt == 0.001 and tiny.environment.walls == []
    assert tiny.operator.signal == sh.StepSignal(1.0, 0.1)  # type: ignore[union-attr]


def test_arrays_become_per_step_profiles() -> None:
    s = sh.Scenario.preset("fig4")
    s.delays.tau1 = np.full(s.steps, 1.0)
    assert isinstance(s.delays.tau1, sh.PerStepDelay) and s.delays.tau1.dt is None
    s.set_force(np.zeros(s.steps))
    assert isinstance(s.operator, sh.ForceOperator)
    assert isinstance(s.operator.signal, sh.SampledSignal)
    norm = s.normalized()
    assert norm.delays.tau1.dt == 0.001  # type: ignore[union-attr]
    assert norm.operator.signal.dt == 0.001  # type: ignore[union-attr]
    # the values are a float64 copy
    raw = [1, 2, 3]
    p = sh.PerStepDelay(raw)  # type: ignore[arg-type]
    assert p.values.dtype == np.float64 and p.values.tolist() == [1.0, 2.0, 3.0]
    # with an explicit dt any length is allowed (the last value holds)
    s.delays.tau2 = sh.PerStepDelay(np.array([0.1, 0.2]), dt=5.0)
    s.validate()


def test_keyword_force_array_and_copy_independence() -> None:
    n = 1000
    force = np.linspace(0.0, 1.0, n)
    s = sh.Scenario(duration=1.0, force=force)
    force[:] = 99.0  # the scenario keeps its own copy
    assert s.operator.signal.values[-1] == 1.0  # type: ignore[union-attr]
    c = s.copy()
    c.device.mass = 1.0
    assert s.device.mass == 0.2
    assert copy.deepcopy(s) == s


def test_unknown_attributes_and_wrong_types_are_rejected_at_once() -> None:
    s = sh.Scenario.preset("fig4")
    with pytest.raises(AttributeError, match="mas"):
        s.device.mas = 0.3  # type: ignore[attr-defined]
    with pytest.raises(TypeError, match="MassDamper.mass must be a number"):
        s.device.mass = "heavy"  # type: ignore[assignment]
    with pytest.raises(TypeError, match="Scenario.device must be a MassDamper"):
        s.device = 0.3  # type: ignore[assignment]
    with pytest.raises(TypeError, match="Delays.tau1"):
        s.delays.tau1 = "slow"  # type: ignore[assignment]
    with pytest.raises(sh.Error, match="1-D"):
        s.delays.tau1 = np.zeros((3, 3))


# --- Causality: the paper's τ̇ < 1, reported where a user looks ------------------------------


def test_a_non_causal_delay_is_warned_about_by_validate_simulate_and_the_trace() -> None:
    import warnings

    s = sh.Scenario.preset("fig5-tau1")
    s.duration = 2.0
    assert s.delays.tau1.is_causal() and s.warnings == [] and s.validate() == []
    # τ2 = 0.5 + 0.5·sin(2πt/2): τ̇ reaches 2π·0.5/2 = π/2.
    s.delays.tau2 = sh.SinusoidDelay(0.5, 0.5, 2.0)
    assert not s.delays.tau2.is_causal()
    assert s.delays.tau2.max_rate() == pytest.approx(np.pi / 2)
    expected = "delays.tau2 is not causal: its rate reaches 1.571 (τ̇ ≥ 1)"
    assert len(s.warnings) == 1 and s.warnings[0].startswith(expected)
    with pytest.warns(sh.ScenarioWarning, match=r"^delays\.tau2 is not causal"):
        assert s.validate() == s.warnings
    with pytest.warns(sh.ScenarioWarning, match=r"^delays\.tau2 is not causal"):
        t = sh.simulate(s)
    assert t.steps == 2000 and t.warnings == s.warnings
    # A causal run warns of nothing.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert sh.simulate("fig5-tau1", "mmsp").warnings == []


def test_the_rate_of_a_per_step_delay_needs_its_step() -> None:
    # 0.1 s then 0.5 s, 0.1 s apart: τ̇ = 4.
    assert sh.PerStepDelay([0.1, 0.5], dt=0.1).max_rate() == pytest.approx(4.0)
    assert sh.PerStepDelay([0.1, 0.5]).max_rate(dt=0.1) == pytest.approx(4.0)
    with pytest.raises(sh.Error, match=r"^delay\.dt: a per-step array without its own dt"):
        sh.PerStepDelay([0.1, 0.5]).is_causal()
    assert sh.ConstantDelay(0.5).is_causal()
    assert sh.PiecewiseLinearDelay([[0, 0.1], [1, 0.5]]).max_rate() == pytest.approx(0.4)
    with pytest.raises(sh.Error, match=r"^delay\.mean - \|amplitude\| must be non-negative"):
        sh.SinusoidDelay(0.1, 0.5, 1.0).max_rate()


def test_the_package_namespace_has_no_stray_names() -> None:
    assert "annotations" not in dir(sh)
    assert set(sh.__all__) <= set(dir(sh))
