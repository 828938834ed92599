"""sh.identify: the device model (M̂, B̂) measured from Python, by driving a scenario's
simulated device or from a trace (a simulation, a recording read back)."""

from __future__ import annotations

from pathlib import Path

import pytest

import steadyhand as sh


def test_driving_the_simulated_device_recovers_its_mass_and_friction() -> None:
    for excitation in ("multisine", "chirp"):
        found = sh.identify("fig6", excitation=excitation)
        # fig6's *model* is wrong (0.3 kg, 5 N·s/m); its device is fig4's.
        assert found.mass == pytest.approx(0.2, rel=0.01)
        assert found.friction == pytest.approx(3.0, rel=0.01)
        assert found.samples > 4000 and "[model]" in found.toml
    s = sh.Scenario.preset("fig6")
    s.model = found.model
    assert (s.model.mass, s.model.friction) == (found.mass, found.friction)
    s.validate()


def test_noise_widens_the_interval_around_the_truth() -> None:
    inside = 0
    for seed in range(1, 11):
        found = sh.identify("fig4", velocity_noise=2e-3, seed=seed)
        assert 0.0 < found.mass_interval < 0.01
        inside += abs(found.mass - 0.2) <= found.mass_interval
    assert inside >= 8


def test_a_trace_and_a_recording_identify_the_device_that_made_them(tmp_path: Path) -> None:
    path = tmp_path / "fig6.mcap"
    trace = sh.simulate("fig6", record=path)
    for source in (trace, sh.read_mcap(path)):
        assert isinstance(source, sh.Trace)
        found = sh.identify(source)
        assert found.mass == pytest.approx(0.2, rel=0.01)
        assert found.friction == pytest.approx(3.0, rel=0.01)


def test_bad_excitations_are_errors_naming_the_value() -> None:
    with pytest.raises(sh.Error, match="excitation.amplitude"):
        sh.identify("fig4", amplitude=-1.0)
    with pytest.raises(sh.Error, match="excitation.f_max"):
        sh.identify("fig4", f_min=5.0, f_max=1.0)
    with pytest.raises(sh.Error, match="unknown excitation `noise`"):
        sh.identify("fig4", excitation="noise")  # type: ignore[arg-type]
    with pytest.raises(sh.Error, match="velocity_noise"):
        sh.identify("fig4", velocity_noise=float("nan"))
    with pytest.raises(sh.Error, match="max_force"):
        sh.identify("fig4", max_force=0.0)
