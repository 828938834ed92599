"""Invalid inputs raise steadyhand.Error (a ValueError) naming the field and the constraint."""

from __future__ import annotations

from typing import Any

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
        r"^device\.mass = 5e3 kg is outside the plausible range \[1e-6, 1e3\] kg$": (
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


# --- Values the core used to accept silently, arguments named in their errors ---------------


@pytest.mark.parametrize(
    ("delay", "dt", "message"),
    [
        (1.0, 0.0, r"^dt = 0 s is outside the plausible range \[1e-6, 1\] s$"),
        (-1.0, 1e-3, r"^delay = -1 s is outside the plausible range \[0, 60\] s$"),
        (float("nan"), 1e-3, r"^delay must be finite \(got NaN\)$"),
        (1e6, 1e-3, r"^delay = 1e6 s is outside"),
    ],
)
def test_delay_steps_refuses_what_has_no_step_count(delay: float, dt: float, message: str) -> None:
    assert sh.delay_steps(1.0, 1e-3) == 1000
    with pytest.raises(sh.Error, match=message):
        sh.delay_steps(delay, dt)


@pytest.mark.parametrize("alpha", [-1.0, 0.0])
def test_a_force_gain_that_feeds_back_nothing_is_refused(alpha: float) -> None:
    s = sh.Scenario.preset("fig4")
    s.alpha = alpha
    with pytest.raises(sh.Error, match=r"^alpha = -?[01] is outside the plausible range \(0, 100\]$"):
        sh.simulate(s)


def test_margins_without_a_wall_say_there_is_no_contact() -> None:
    s = sh.Scenario.preset("fig4")
    s.environment.walls = []
    with pytest.raises(sh.Error, match=r"^environment\.walls: none: there is no contact to analyse"):
        sh.margins(s)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: sh.simulate("fig4", None), r"^compensator must be a compensator name such as 'mmsp'"),
        (lambda: sh.simulate("fig4", 3), r"^compensator must be a compensator name.*got int 3$"),
        (lambda: sh.margins("fig4", order=2.5), r"^order must be an integer \(got 2\.5\)$"),
        (lambda: sh.margins("fig4", order=True), r"^order must be an integer \(got True\)$"),
        (lambda: sh.margins("fig4", hand=(1, 2, 3)), r"^hand must be \(K_h, B_h\): two numbers \(got \(1, 2, 3\)\)$"),
        (lambda: sh.margins("fig4", hand="stiff"), r"^hand must be \(K_h, B_h\)"),
        (lambda: sh.margins("fig4", round_trip="1"), r"^round_trip must be a number \(got '1'\)$"),
        (lambda: sh.margins("fig4", None), r"^compensator must be a compensator name"),
        (lambda: sh.compare("fig4", [1]), r"^compensators\[0\] must be a compensator name"),
        (lambda: sh.compare("fig4", delay_estimate="0.5"), r"^delay_estimate must be a number \(got '0\.5'\)$"),
        (
            lambda: sh.sweep("fig4", {"delays.tau1.delay": [0.5]}),  # type: ignore[arg-type]
            r"^sweep's second argument is the compensator's name; give the axes as keywords",
        ),
        (lambda: sh.sweep("fig4", None, delays__tau1__delay=[0.5]), r"^compensator must be"),
    ],
)
def test_a_wrong_argument_type_names_the_argument(call: Any, message: str) -> None:
    with pytest.raises(TypeError, match=message):
        call()


def test_compare_takes_one_name_as_well_as_a_list() -> None:
    s = sh.Scenario.preset("fig4")
    s.duration = 2.0
    one = sh.compare(s, "mmsp")
    assert one.compensators == ["mmsp"]
    assert one.metrics["mmsp"] == sh.compare(s, ["mmsp"]).metrics["mmsp"]


def test_an_optional_table_left_out_can_be_swept_at_its_defaults() -> None:
    # fig4 has no [baselines] table: its Smith estimate is the default τ1(0) + τ2(0) = 1.5 s.
    s = sh.Scenario.preset("fig4")
    s.duration = 6.0
    assert "baselines" not in s.to_dict()
    r = sh.sweep(s, "smith", progress=False, **{"baselines.smith.delay_estimate": [0.25, 1.5]})
    assert r.bounded.tolist() == [False, True], "a 0.25 s estimate of 1.5 s destabilizes Smith"
    # A misspelt table is still an error naming it.
    with pytest.raises(sh.Error, match=r"unknown field `baselinez`"):
        sh.sweep(s, progress=False, **{"baselinez.smith.delay_estimate": [0.5]})


# --- Huge delays: a clear error, never an allocation abort ------------------------------------


@pytest.mark.parametrize(
    ("set_delay", "message"),
    [
        (lambda s: setattr(s.delays, "tau1", 1e6), r"^delays\.tau1\.delay = 1e6 s is outside the plausible range \[0, 60\] s$"),
        (lambda s: setattr(s.delays, "tau2", 1e7), r"^delays\.tau2\.delay = 1e7 s is outside"),
        (lambda s: setattr(s.delays, "tau1", sh.SinusoidDelay(1e6, 1, 2)), r"^delays\.tau1\.mean = 1e6 s is outside"),
        (lambda s: setattr(s.delays, "tau1", sh.PerStepDelay([0.5, 1e6], dt=10)), r"^delays\.tau1\.values\[1\] = 1e6 s is outside"),
    ],
)
def test_a_huge_delay_is_a_clear_error(set_delay: Any, message: str) -> None:
    s = sh.Scenario.preset("fig4")
    set_delay(s)
    with pytest.raises(sh.Error, match=message):
        sh.simulate(s)


def test_a_huge_swept_delay_is_a_clear_error() -> None:
    with pytest.raises(sh.Error, match=r"sweep axis `delays\.tau1\.delay` value 1000000: delays\.tau1\.delay = 1e6 s is outside"):
        sh.sweep("fig4", progress=False, **{"delays.tau1.delay": [1e6]})


def test_the_longest_delay_at_the_finest_step_runs_in_the_memory_of_its_run() -> None:
    # 60 s of delay at 1 µs steps spans 6·10⁷ steps; a 2 ms run has 2000 samples in flight.
    s = sh.Scenario.preset("fig4")
    s.dt, s.duration = 1e-6, 2e-3
    s.delays.tau1 = 60.0
    t = sh.simulate(s)
    assert t.steps == 2000 and not t.f_e.any()


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("watchdog_timeout", -1.0, r"^watchdog_timeout must be a non-negative number of seconds \(got -1\)$"),
        ("watchdog_ramp", float("nan"), r"^watchdog_ramp must be a non-negative number of seconds \(got NaN\)$"),
        ("max_force", -5.0, r"max_force"),
        # A limit far above any device's is no limit: the CLI's range, (0, 1000] N.
        ("max_force", 1e300, r"^device\.max_force = 1e300 N is outside the plausible range \(0, 1e3\] N$"),
        # A zero timeout would call the link lost between any two packets.
        ("watchdog_timeout", 0.0, r"^watchdog\.timeout: must be in \[1 ms, 60 s\] \(got 0 s\)$"),
        ("watchdog_ramp", 61.0, r"^watchdog\.ramp: must be in \[0 ms, 60 s\] \(got 61 s\)$"),
    ],
)
def test_a_bad_device_option_is_named(option: str, value: float, message: str) -> None:
    with pytest.raises(sh.Error, match=message):
        sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, **{option: value})


@pytest.mark.parametrize(
    ("make", "message"),
    [
        # α ≤ 0 turns the fed-back force off or around (here it flipped its sign).
        (lambda: sh.DeviceHalf("mmsp", mass=0.2, friction=3.0, alpha=-1.0), r"^alpha = -1 is outside the plausible range \(0, 100\]$"),
        (lambda: sh.EnvironmentHalf("mmsp", mass=0.2, friction=3.0, alpha=1e300), r"^alpha = 1e300 is outside"),
        (lambda: sh.DeviceHalf("mmsp", mass=1e300, friction=3.0), r"^model\.mass = 1e300 kg is outside the plausible range \[1e-6, 1e3\] kg$"),
        (lambda: sh.DeviceHalf("tdpa", mass=0.2, friction=1e300), r"^model\.friction = 1e300 N·s/m is outside"),
        (lambda: sh.EnvironmentHalf("mmsp", mass=0.2, friction=3.0, dt=1e300), r"^dt = 1e300 s is outside"),
    ],
)
def test_a_compensator_half_takes_what_a_scenario_would(make: Any, message: str) -> None:
    with pytest.raises(sh.Error, match=message):
        make()


def test_a_half_s_and_a_ve_s_inputs_are_finite_and_plausible() -> None:
    device = sh.DeviceHalf("mmsp", mass=0.2, friction=3.0)
    with pytest.raises(sh.Error, match=r"^energy must be finite \(got NaN\)$"):
        device.step([0.0], [0.0], [1.0], energy=float("nan"))
    with pytest.raises(sh.Error, match=r"^x_m\[0\] = 1e300 m is outside the plausible range \[-100, 100\] m$"):
        device.step([1e300], [0.0], [1.0])
    with pytest.raises(sh.Error, match=r"^f_e\[0\] = 1e300 N is outside"):
        device.step([0.0], [0.0], [1e300])
    ve_half = sh.EnvironmentHalf("mmsp", mass=0.2, friction=3.0)
    with pytest.raises(sh.Error, match=r"^energy must be finite \(got inf\)$"):
        ve_half.reference([0.0], [0.0], energy=float("inf"))
    with pytest.raises(sh.Error, match=r"^f_e\[0\] = -1e300 N is outside"):
        ve_half.feedback([-1e300])
    ve = sh.VirtualEnvironment("fig4")
    with pytest.raises(sh.Error, match=r"^x_mr\[0\] = 1e300 m is outside"):
        ve.step([1e300], [0.0])
    # In range, each still steps.
    assert ve.step([0.0], [0.0]) == [0.0]
    assert len(device.step([0.01], [0.0], [1.0])) == 4


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: sh.identify("fig4", max_force=1e300), r"device\.max_force = 1e300 N is outside"),
        (lambda: sh.margins("fig4", mass_ratios=[1e300]), r"mass_ratios\[0\] = 1e300 is outside the plausible range \[0.001, 1e3\]"),
        (lambda: sh.workspace_map("arm2", reaches=[1e300], angles=[0.0]), r"workspace\.reaches\[0\] = 1e300 m is outside"),
        (lambda: sh.EnvironmentNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, delay=1e300),
         r"emulator delay: a one-way delay of up to 1e300 s; a live node's is at most 60 s"),
        (lambda: sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", key="k", peer_key="0" * 64),
         r"a key of all zeros is a placeholder, not a key"),
    ],
)
def test_the_python_api_holds_values_to_the_cli_s_ranges(call: Any, message: str) -> None:
    with pytest.raises(sh.Error, match=message):
        call()


def test_node_time_never_goes_back() -> None:
    ve = sh.EnvironmentNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True)
    ve.step(1.0)
    ve.step(1.0)  # the same instant again is allowed
    with pytest.raises(sh.Error, match=r"^now = 0\.5 s is before the last call's 1 s: node time never goes back$"):
        ve.step(0.5)
    ve.step(1.001)  # and the node goes on from there
    with pytest.raises(sh.Error, match="never goes back"):
        ve.finish(0.0)
    assert ve.finish(1.002) is None
    with pytest.raises(sh.Error, match="closed"):
        ve.step(1.003)
