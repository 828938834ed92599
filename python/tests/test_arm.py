"""The 2-link arm from Python: ``Scenario.arm``, the preset ``arm2`` and its workspace map."""

from __future__ import annotations

import numpy as np
import pytest

import steadyhand as sh


def test_arm2_is_a_two_dof_scenario_on_the_arm() -> None:
    s = sh.Scenario.preset("arm2")
    assert s.dof == 2 and s.arm is not None
    assert list(s.arm.lengths) == [0.2, 0.2]
    trace = sh.simulate(s)
    assert trace.x_m.shape == (len(trace.t), 2)
    # The hand holds the handle 2 cm into the wall 3 cm ahead: in contact, steady.
    late = np.linalg.norm(trace.f_e[-2000:], axis=1)
    assert late.std() < 0.1 and late.mean() > 1.0
    s.arm.home = [0.0, 0.0]
    with pytest.raises(sh.Error, match=r"arm\.home\[1\]"):
        s.validate()


def test_the_workspace_map_judges_every_pose() -> None:
    wmap = sh.workspace_map("arm2", reaches=[0.28, 0.36, 0.39, 0.45], angles=[0.0])
    assert list(wmap.outcome[:, 0]) == ["stable", "limit-cycle", "no-contact", "out-of-reach"]
    assert np.isnan(wmap.apparent_mass[3, 0]).all()
    assert wmap.apparent_mass[1, 0, 1] > wmap.apparent_mass[0, 0, 1]
    assert wmap.share("stable") == pytest.approx(0.5)
    assert not np.isnan(wmap.chatter[1, 0]) and np.isnan(wmap.chatter[2, 0])
    assert "0.360  ~" in str(wmap)
    with pytest.raises(sh.Error, match=r"no \[arm\]"):
        sh.workspace_map("fig4", reaches=[0.2], angles=[0.0])
    with pytest.raises(sh.Error, match="1 to 10 000 poses"):
        sh.workspace_map("arm2", reaches=[], angles=[0.0])
    with pytest.raises(sh.Error, match="workspace.reaches"):
        sh.workspace_map("arm2", reaches=[float("nan")], angles=[0.0])
