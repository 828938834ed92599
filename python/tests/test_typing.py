"""The shipped type information is real: `mypy --strict` passes on typing_usage.py."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def test_mypy_strict_passes_on_the_usage_file(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable, "-m", "mypy", "--strict", "--no-incremental",
            "--cache-dir", str(tmp_path / "mypy-cache"),
            str(HERE / "typing_usage.py"),
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,  # so that only the installed package (not ../steadyhand) is found
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_mypy_catches_a_wrong_use(tmp_path: Path) -> None:
    """…and the stubs are not just Any: a misuse is reported."""
    bad = tmp_path / "bad_usage.py"
    bad.write_text(
        "import steadyhand as sh\n"
        "t = sh.simulate(sh.Scenario.preset('fig4'))\n"
        "x: str = t.metrics.peak_f_e\n"
        "sh.simulate(42)\n"
        "sh.simulate('fig4', 'mmps')\n"
        "sh.compare('fig4', ['none', 'wavee'])\n"
        "sh.encode_packet('helo', 1, 0, 0)\n"
        "k: sh.OperatorKind = sh.ForceOperator(1.0).kind\n"
    )
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--no-incremental",
         "--cache-dir", str(tmp_path / "mypy-cache"), str(bad)],
        capture_output=True, text=True, cwd=tmp_path, check=False,
    )
    assert proc.returncode == 1, proc.stdout
    for line in (3, 4, 5, 6, 7):  # a typo in a compensator's or a packet kind's name too
        assert f"bad_usage.py:{line}: error" in proc.stdout, proc.stdout
    assert "bad_usage.py:8:" not in proc.stdout, proc.stdout
