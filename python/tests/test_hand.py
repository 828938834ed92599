"""Operator-aware MMSP from Python: the hand estimate is `Scenario.model.hand` (the
`[model.hand]` table), and with it the wall an impedance hand presses on stays steady."""

from __future__ import annotations

import numpy as np
import pytest

import steadyhand as sh


def _late_force(trace: sh.Trace) -> tuple[float, float]:
    late = trace.f_e[-3000:]
    return float(late.mean()), float(late.std())


def test_the_aware_preset_carries_a_matched_estimate_and_holds_the_force() -> None:
    plain = sh.Scenario.preset("hand-contact")
    aware = sh.Scenario.preset("hand-contact-aware")
    assert plain.model.hand is None
    assert aware.model.hand == sh.Hand(stiffness=1000.0, damping=5.0)
    assert isinstance(aware.operator, sh.ImpedanceOperator)
    assert (aware.operator.stiffness, aware.operator.damping) == (1000.0, 5.0)
    assert "[model.hand]" in aware.to_toml()

    mean, std = _late_force(sh.simulate(aware, "mmsp"))
    assert std < 0.1 and mean == pytest.approx(21.43, rel=0.05)
    plain_mean, plain_std = _late_force(sh.simulate(plain, "mmsp"))
    assert plain_std > 1.0 or abs(plain_mean - 21.43) > 10.0


def test_the_estimate_is_set_like_any_field_and_checked_by_the_core() -> None:
    s = sh.Scenario.preset("hand-contact")
    s.model.hand = {"stiffness": 500.0}
    assert s.model.hand == sh.Hand(stiffness=500.0, damping=0.0)
    s.model.hand.stiffness = -1.0
    with pytest.raises(sh.Error, match=r"model\.hand\.stiffness"):
        s.validate()
    with pytest.raises(TypeError, match="Hand.damping must be a number"):
        s.model.hand.damping = "soft"  # type: ignore[assignment]
    # A model given as a MassDamper (as before it had a hand) is still a model.
    s.model = sh.MassDamper(0.2, 3.0)
    assert s.model == sh.Model(0.2, 3.0) and s.model.hand is None


def test_x_h_is_the_same_at_any_delay_with_a_matched_estimate() -> None:
    runs = []
    for round_trip in (0.05, 0.4):
        s = sh.Scenario.preset("hand-contact-aware")
        s.delays = sh.Delays(round_trip / 2, round_trip / 2)
        runs.append(sh.simulate(s, "mmsp"))
    assert np.max(np.abs(runs[0].x_h - runs[1].x_h)) < 1e-9
    assert np.max(np.abs(runs[0].x_m - runs[1].x_m)) > 1e-4


def test_margins_over_the_hand_estimate() -> None:
    m = sh.margins("hand-contact", stiffness_ratios=[0.01, 1.0, 1.5], damping_ratios=[1.0, 2.0],
                   order=8)
    assert m.axes == "hand" and m.abscissa.shape == (3, 2)
    np.testing.assert_array_equal(m.stiffness_ratios, [0.01, 1.0, 1.5])
    assert not m.stable[0, 0] and m.stable[1:, :].all()
    with pytest.raises(sh.Error, match="no mass_ratios"):
        _ = m.mass_ratios
    # A model map of the aware preset keeps its estimate: the matched model is stable there,
    # where plain MMSP with the same hand is not.
    aware = sh.margins("hand-contact-aware", mass_ratios=[1.0], friction_ratios=[1.0], order=8)
    plain = sh.margins("hand-contact", mass_ratios=[1.0], friction_ratios=[1.0], order=8)
    assert aware.hand_estimate == (1000.0, 5.0) and aware.stable[0, 0]
    assert plain.hand_estimate is None and not plain.stable[0, 0]
    with pytest.raises(sh.Error, match="impedance hand"):
        sh.margins("fig4", stiffness_ratios=[1.0])
    with pytest.raises(sh.Error, match="not both"):
        sh.margins("hand-contact", mass_ratios=[1.0], stiffness_ratios=[1.0])


def test_an_online_estimate_finds_the_hand() -> None:
    s = sh.Scenario.preset("hand-contact-online")
    assert s.model.hand is not None and s.model.hand.estimate == "online"
    assert (s.model.hand.stiffness, s.model.hand.forgetting_time) == (0.0, 0.2)
    trace = sh.simulate(s, "mmsp")
    mean, std = _late_force(trace)
    assert std < 0.1 and mean == pytest.approx(21.43, rel=0.05)
    # The estimate per step: near nothing before the first contact, the hand's after it.
    assert trace.hand_estimate is not None and trace.hand_estimate.shape == (len(trace.t), 2)
    assert trace.hand_estimate[200, 0] < 200.0
    assert 500.0 < trace.hand_estimate[-1, 0] < 1500.0
    assert sh.simulate("hand-contact-aware", "mmsp").hand_estimate is None
    # A pure force operator leaves the estimate at (almost) nothing.
    fig4 = sh.Scenario.preset("fig4")
    fig4.model.hand = sh.Hand(estimate="online")
    estimate = sh.simulate(fig4, "mmsp").hand_estimate
    assert estimate is not None and estimate[:, 0].max() < 2.0
    with pytest.raises(sh.Error, match="Hand.estimate must be one of 'fixed', 'online'"):
        s.model.hand.estimate = "learned"  # type: ignore[assignment]
    s.model.hand.max_stiffness = -1.0
    with pytest.raises(sh.Error, match=r"model\.hand\.max_stiffness"):
        s.validate()
