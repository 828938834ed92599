"""steadyhand.compare and steadyhand.margins: the baselines side by side and the stability map
(paper figure 7), the same numbers as the command line."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

import steadyhand as sh


def test_every_compensator_simulates_by_name() -> None:
    s = sh.Scenario.preset("fig4")
    s.duration = 2.0
    for name in sh.compensators():
        m = sh.simulate(s, name).metrics
        assert m.steps == 2000
        assert np.isfinite([m.free_motion_force_rms, m.felt_stiffness, m.energy_injected]).all()


def test_compare_on_fig4_shows_the_papers_claims() -> None:
    c = sh.compare("fig4")
    assert c.compensators == ["none", "smith", "wave", "tdpa", "mmsp"]
    mmsp, wave, none = c.metrics["mmsp"], c.metrics["wave"], c.metrics["none"]
    assert mmsp.bounded and wave.bounded and not none.bounded
    assert mmsp.free_motion_force_rms < wave.free_motion_force_rms / 5
    assert mmsp.contact_discrepancy_rms > 5 * wave.contact_discrepancy_rms
    # The report is the command line's: a title line naming the scenario, the duration and
    # the Smith estimate (τ1(0) + τ2(0) = 1.5 s), header, units, one line per compensator.
    lines = c.table.splitlines()
    assert lines[0] == "scenario fig4 · 20 s · smith delay estimate 1.5 s"
    assert lines[1].split()[:4] == ["compensator", "verdict", "chatter", "bounded"]
    assert len(lines) == 3 + 5 and lines[7].startswith("mmsp")
    assert str(c) == c.table
    # Judged against the undelayed fig4 as well: none diverges, every scheme holds.
    assert c.judgements["none"].verdict == "divergent"
    assert all(c.judgements[n].verdict == "stable" for n in ("smith", "wave", "tdpa", "mmsp"))


def test_compare_on_a_hand_tells_limit_cycle_from_stable_and_adds_the_aware_row() -> None:
    c = sh.compare("hand-contact")
    assert c.compensators == ["none", "smith", "wave", "tdpa", "mmsp", "mmsp-aware"]
    verdicts = {n: j.verdict for n, j in c.judgements.items()}
    assert verdicts["none"] == "divergent" and c.metrics["none"].bounded  # bounded is fooled
    assert verdicts["mmsp"] == "limit-cycle" and verdicts["mmsp-aware"] == "stable"
    assert c.judgements["mmsp"].chatter > 1.0 > 100 * c.judgements["mmsp-aware"].chatter
    frame = c.to_pandas()
    assert list(frame.columns[:2]) == ["verdict", "chatter"]
    assert frame.loc["mmsp-aware", "verdict"] == "stable"
    assert "limit-cycle" in c._repr_html_()


def test_compare_agrees_with_the_command_lines_printed_report(steadyhand_bin: Path) -> None:
    out = subprocess.run(
        [str(steadyhand_bin), "compare", "fig4", "--duration", "3"],
        check=True, capture_output=True, text=True,
    )
    s = sh.Scenario.preset("fig4")
    s.duration = 3.0
    assert str(sh.compare(s)) + "\n" == out.stdout


def test_compare_matches_simulate_and_takes_a_delay_estimate() -> None:
    s = sh.Scenario.preset("fig4")
    s.duration = 6.0
    c = sh.compare(s, ["smith", "mmsp"], delay_estimate=0.25)
    assert c.metrics["mmsp"] == sh.simulate(s, "mmsp").metrics
    assert not c.metrics["smith"].bounded, "a 0.25 s estimate of 1.5 s destabilizes Smith"
    assert sh.compare(s, ["smith"]).metrics["smith"].bounded
    with pytest.raises(sh.Error, match="unknown compensator"):
        sh.compare(s, ["lqr"])


def test_compare_agrees_with_the_command_line(steadyhand_bin: Path) -> None:
    out = subprocess.run(
        [str(steadyhand_bin), "compare", "fig4", "--duration", "4", "--json"],
        check=True, capture_output=True, text=True,
    )
    cli = json.loads(out.stdout)
    s = sh.Scenario.preset("fig4")
    s.duration = 4.0
    c = sh.compare(s)
    for row in cli["rows"]:
        ours = c.metrics[row["compensator"]].as_dict()
        for key, value in row["metrics"].items():
            assert ours[key] == value, (row["compensator"], key)


def test_margins_map_of_figure_7() -> None:
    m = sh.margins("fig4", mass_ratios=[0.5, 1.0, 2.0], friction_ratios=[0.5, 1.0, 3.0])
    assert m.abscissa.shape == (3, 3)
    assert m.stable[1, 1], "the matched model is stable"
    assert not m.stable[1, 2], "b̂ = 3b is unstable at 1.5 s"
    assert 0 < m.stable_fraction < 1
    assert m.round_trip == pytest.approx(1.5) and m.order == 4 and m.hand is None
    assert m.faithful_below == pytest.approx(4 / 1.5)
    # A stiff hand at 0.2 s: the matched model is no longer stable (beyond the paper).
    h = sh.margins("fig4", mass_ratios=[1.0], friction_ratios=[1.0], hand=(200.0, 2.0),
                   round_trip=0.2, order=8)
    assert h.hand == (200.0, 2.0) and not h.stable[0, 0]
    f = sh.margins("fig4", mass_ratios=[1.0], friction_ratios=[1.0], round_trip=0.2, order=8)
    assert f.stable[0, 0]
    with pytest.raises(sh.Error):
        sh.margins("fig4", "wave")
    with pytest.raises(sh.Error):
        sh.margins("fig4", mass_ratios=[-1.0])


def test_plots() -> None:
    import matplotlib.pyplot as plt
    s = sh.Scenario.preset("fig4")
    s.duration = 3.0
    c = sh.compare(s, ["none", "wave", "mmsp"])
    fig = c.plot()
    gids = {p.get_gid() for ax in fig.axes for p in ax.patches}
    assert {"none:free_motion_force_rms", "mmsp:contact_discrepancy_rms"} <= gids
    plt.close(fig)
    m = sh.margins("fig4", mass_ratios=np.geomspace(0.5, 2, 5), friction_ratios=np.geomspace(0.5, 3, 6))
    fig = m.plot()
    ax = fig.axes[0]
    assert any(c.get_gid() == "margin" for c in ax.collections)
    assert any(line.get_gid() == "true-model" for line in ax.lines)
    plt.close(fig)
