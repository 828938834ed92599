"""sweep(): grid shapes, agreement with individual simulate() calls, progress, errors."""

from __future__ import annotations

import numpy as np
import pytest

import steadyhand as sh
from conftest import wall_scenario

TAU1 = [0.0, 0.3, 1.0]
STIFFNESS = [200.0, 3000.0, 20_000.0]


def _base() -> sh.Scenario:
    return wall_scenario(3000.0, duration=4.0)


@pytest.mark.parametrize("compensator", ["mmsp", "none"])
def test_small_grid_matches_individual_runs(compensator: str) -> None:
    base = _base()
    result = sh.sweep(
        base,
        compensator,
        progress=False,
        **{"delays.tau1.delay": TAU1, "environment.walls.0.stiffness": STIFFNESS},
    )
    assert result.shape == (3, 3) and result.size == 9
    assert list(result.axes) == ["delays.tau1.delay", "environment.walls.0.stiffness"]
    np.testing.assert_array_equal(result.axes["delays.tau1.delay"], TAU1)
    assert set(result.metrics) == set(sh.Metrics.__dataclass_fields__)
    assert result["bounded"].dtype == np.bool_ and result.bounded is result["bounded"]
    assert result["steps"].dtype == np.int64 and result["peak_f_e"].dtype == np.float64
    for name, arr in result.metrics.items():
        assert arr.shape == (3, 3), name
    for i, tau in enumerate(TAU1):
        for j, k in enumerate(STIFFNESS):
            s = base.copy()
            s.delays.tau1 = tau
            s.environment.walls[0].stiffness = k
            single = sh.simulate(s, compensator).metrics.as_dict()
            assert result.point((i, j)) == {
                "delays.tau1.delay": tau, "environment.walls.0.stiffness": k,
            }
            for name, value in single.items():
                assert result[name][i, j] == value, (name, tau, k)


def test_grids_dict_bracket_paths_whole_delays_and_progress_callback() -> None:
    seen: list[tuple[int, int]] = []
    result = sh.sweep(
        "fig4",
        grids={"environment.walls[0].stiffness": [1000.0, 2000.0]},
        progress=lambda done, total: seen.append((done, total)),
        chunk_size=3,
        duration=[1.0, 2.0, 3.0],
        delays__tau2=[0.1, sh.SinusoidDelay(0.5, 0.2, 2.0)],
    )
    assert result.shape == (2, 3, 2)
    assert list(result.axes) == ["environment.walls[0].stiffness", "duration", "delays.tau2"]
    assert seen[-1] == (12, 12) and [d for d, _ in seen] == [3, 6, 9, 12]
    np.testing.assert_array_equal(result["steps"][0, :, 0], [1000, 2000, 3000])
    assert result.axes["delays.tau2"].dtype == object
    s = sh.Scenario.preset("fig4")
    s.environment.walls[0].stiffness = 2000.0
    s.duration = 2.0
    s.delays.tau2 = sh.SinusoidDelay(0.5, 0.2, 2.0)
    assert result["peak_f_e"][1, 1, 1] == sh.simulate(s).metrics.peak_f_e


def test_stability_map_mmsp_versus_none() -> None:
    grids = {"delays.tau1.delay": [0.0, 0.5, 1.0], "environment.walls.0.stiffness": STIFFNESS}
    mmsp = sh.sweep(_base(), "mmsp", progress=False, grids=grids)
    none = sh.sweep(_base(), "none", progress=False, grids=grids)
    assert mmsp.bounded.all()
    assert not none.bounded[1:, :].any(), "without compensation the delayed contact is unstable"


def test_progress_true_draws_a_tqdm_bar_when_tqdm_is_installed(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # tqdm is in the test extras, so this fails where they are missing; the line drawn
    # without tqdm is `test_progress_without_tqdm_is_one_plain_line_on_stderr`'s.
    import tqdm  # noqa: F401
    result = sh.sweep(_base(), progress=True, duration=[0.5, 1.0])
    assert result.shape == (2,) and bool(result.bounded.all())
    # tqdm writes to stderr; its last state names the sweep, both runs done and the rate in
    # its own unit (`run/s`), which the plain line without tqdm does not print.
    err = capsys.readouterr().err
    assert "sweep" in err and "2/2" in err and "run/s" in err, err


def test_no_axes_is_a_single_run() -> None:
    result = sh.sweep(_base(), progress=False)
    assert result.shape == () and bool(result.bounded) is True


def test_invalid_sweeps_are_rejected_before_running() -> None:
    with pytest.raises(sh.Error, match=r"sweep axis `delays\.tau1\.delay` value -1: "
                                       r"delays\.tau1\.delay must be non-negative"):
        sh.sweep(_base(), progress=False, **{"delays.tau1.delay": [0.5, -1]})
    with pytest.raises(sh.Error, match=r"unknown field `devise`"):
        sh.sweep(_base(), progress=False, **{"devise.mass": [0.1]})
    with pytest.raises(sh.Error, match=r"out of range"):
        sh.sweep(_base(), progress=False, **{"environment.walls.2.stiffness": [0.1]})
    with pytest.raises(sh.Error, match=r"mas"):
        sh.sweep(_base(), progress=False, **{"device.mas": [0.1]})
    with pytest.raises(sh.Error, match=r"has no values"):
        sh.sweep(_base(), progress=False, duration=[])
    with pytest.raises(sh.Error, match=r"given twice"):
        sh.sweep(_base(), progress=False, grids={"duration": [1.0]}, duration=[2.0])
    bad = _base()
    bad.device.mass = 0.0
    with pytest.raises(sh.Error, match=r"device\.mass"):
        sh.sweep(bad, progress=False, duration=[1.0])
    # a combination that is only invalid together is reported with its point
    with pytest.raises(sh.Error, match=r"sweep point \(duration=2, delays\.tau1=.*\): "
                                       r"delays\.tau1\.values: has 4000 values"):
        sh.sweep(
            _base(),
            progress=False,
            duration=[4.0, 2.0],
            delays__tau1=[0.5, np.full(4000, 0.5)],
        )


def test_progress_without_tqdm_is_one_plain_line_on_stderr() -> None:
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['tqdm'] = None; sys.modules['tqdm.auto'] = None\n"
        "import steadyhand as sh\n"
        "r = sh.sweep('fig4', chunk_size=2, duration=[0.5, 1.0, 1.5])\n"
        "print(r.bounded.tolist())\n"
    )
    # Bytes, not text: text mode would turn each \r into a newline.
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, check=True)
    assert out.stdout == b"[True, True, True]\n"
    stderr = out.stderr.decode()
    # Rewritten in place (\r), one update per chunk of 2, ended by a newline.
    updates = stderr.rstrip("\n").split("\r")[1:]
    assert [u.split(" runs")[0] for u in updates] == ["sweep: 2/3", "sweep: 3/3"], stderr
    assert updates[-1].startswith("sweep: 3/3 runs (100 %), ") and stderr.endswith(" s\n")
