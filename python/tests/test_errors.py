"""Invalid inputs raise steadyhand.Error (a ValueError) naming the field and the constraint."""

from __future__ import annotations

import numpy as np
import pytest

import steadyhand as sh


def test_error_is_a_value_error() -> None:
    assert issubclass(sh.Error, ValueError)
    assert sh.Error.__module__ == "steadyhand"


def test_negative_mass() -> None:
    s = sh.Scenario.preset("fig4")
    s.device.mass = -0.2
    with pytest.raises(sh.Error, match=r"^device\.mass must be positive and finite \(got -0\.2\)$"):
        sh.simulate(s)
    with pytest.raises(ValueError, match=r"device\.mass"):
        s.validate()
    with pytest.raises(sh.Error, match=r"device\.mass"):
        s.to_toml()
    with pytest.raises(sh.Error, match=r"model\.friction must be non-negative"):
        sh.Scenario(duration=1.0, force=1.0, model=sh.MassDamper(0.2, -1.0))


def test_nan_in_the_force_array() -> None:
    s = sh.Scenario.preset("fig4")
    force = np.zeros(s.steps)
    force[7] = np.nan
    s.set_force(force)
    with pytest.raises(sh.Error, match=r"operator\.signal\.values\[7\] must be finite \(got NaN\)"):
        sh.simulate(s)
    with pytest.raises(sh.Error, match=r"operator\.signal\.values\[7\]"):
        sh.Scenario(duration=20.0, force=force)


def test_nan_and_negative_values_in_a_delay_array() -> None:
    s = sh.Scenario.preset("fig4")
    tau = np.full(s.steps, 0.5)
    tau[3] = np.nan
    s.delays.tau2 = tau
    with pytest.raises(sh.Error, match=r"delays\.tau2\.values\[3\] must be non-negative"):
        sh.simulate(s)
    tau[3] = -1.0
    s.delays.tau2 = tau
    with pytest.raises(sh.Error, match=r"delays\.tau2\.values\[3\].*got -1"):
        s.validate()


@pytest.mark.parametrize("n", [0, 19_999, 20_001])
def test_wrong_array_length(n: int) -> None:
    s = sh.Scenario.preset("fig4")
    s.set_force(np.zeros(n))
    with pytest.raises(sh.Error, match=rf"operator\.signal\.values: has {n} values but the "
                                       r"scenario has 20000 steps"):
        sh.simulate(s)
    s = sh.Scenario.preset("fig4")
    s.delays.tau1 = np.full(n, 0.5)
    with pytest.raises(sh.Error, match=r"delays\.tau1\.values: has .* 20000 steps"):
        sh.simulate(s)


def test_unknown_preset_and_compensator() -> None:
    with pytest.raises(sh.Error, match=r"unknown preset `fig99`"):
        sh.Scenario.preset("fig99")
    with pytest.raises(sh.Error, match=r"unknown preset `fig99`"):
        sh.simulate("fig99")
    with pytest.raises(sh.Error, match=r"^compensator: unknown compensator `lqr` \(expected "
                                       r"one of: none, smith, wave, tdpa, mmsp\)$"):
        sh.simulate("fig4", compensator="lqr")
    with pytest.raises(sh.Error, match="compensator"):
        sh.sweep("fig4", "lqr", progress=False, duration=[1.0])


def test_other_invalid_values_name_their_field() -> None:
    cases = {
        "duration must be positive": lambda s: setattr(s, "duration", 0.0),
        "dof: must be 1..=6": lambda s: setattr(s, "dof", 7),
        r"environment\.walls\[0\]\.stiffness must be non-negative": (
            lambda s: setattr(s.environment.walls[0], "stiffness", -5.0)
        ),
        r"environment\.walls\[0\]\.position has 1 components but the scenario has 3": (
            lambda s: setattr(s, "dof", 3)
        ),
        r"delays\.tau1\.delay must be non-negative": (
            lambda s: setattr(s.delays, "tau1", -0.1)
        ),
        r"delays\.tau2\.mean - \|amplitude\|": (
            lambda s: setattr(s.delays, "tau2", sh.SinusoidDelay(0.1, 0.5, 2.0))
        ),
        r"environment\.probe\.mass must be positive": (
            lambda s: setattr(s.environment.probe, "mass", float("inf"))
        ),
        # Finite but physically absurd: the plausible range is named.
        r"^operator\.signal\.amplitude = 1e308 N is outside the plausible range \[-1e4, 1e4\] N$": (
            lambda s: setattr(s.operator.signal, "amplitude", 1e308)
        ),
        r"^device\.mass = 5e3 kg is outside the plausible range \(0, 1e3\] kg$": (
            lambda s: setattr(s.device, "mass", 5000.0)
        ),
    }
    for pattern, mutate in cases.items():
        s = sh.Scenario.preset("fig4")
        mutate(s)
        with pytest.raises(sh.Error, match=pattern):
            sh.simulate(s)


def test_bad_toml_and_unknown_fields() -> None:
    # One line naming the line and the key.
    with pytest.raises(sh.Error, match=r"^line 1, key `name`: string values must be quoted[^\n]*$"):
        sh.Scenario.from_toml("name = ")
    text = sh.Scenario.preset("fig4").to_toml().replace("friction = 3.0", "frixion = 3.0", 1)
    with pytest.raises(sh.Error, match="frixion"):
        sh.Scenario.from_toml(text)
    with pytest.raises(sh.Error, match=r"unknown delay profile kind 'wobbly'"):
        sh.Delays(tau1={"kind": "wobbly"})  # type: ignore[arg-type]
    with pytest.raises(sh.Error, match="operator"):
        sh.Scenario(duration=1.0)


def test_huge_runs_are_refused_not_allocated() -> None:
    s = sh.Scenario.preset("fig4")
    s.duration = 1e5  # 10⁸ steps: ~11 GiB of trace
    with pytest.raises(sh.Error, match=r"duration: the trace of 100000000 steps would need"):
        sh.simulate(s)
