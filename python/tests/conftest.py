"""Shared fixtures of the steadyhand Python tests (run against the installed package)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import steadyhand as sh

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def steadyhand_bin() -> Path:
    """The `steadyhand` command-line program: $STEADYHAND_BIN, default target/debug/steadyhand
    relative to the repository root."""
    raw = os.environ.get("STEADYHAND_BIN", "target/debug/steadyhand")
    path = Path(raw)
    if not path.is_absolute():
        path = REPO / path
    if not path.is_file():
        pytest.fail(
            f"the steadyhand binary is missing at {path} (build it with `cargo build --bin "
            "steadyhand` or point STEADYHAND_BIN at it)"
        )
    return path


def wall_scenario(stiffness: float | None, duration: float = 20.0) -> sh.Scenario:
    """fig4 with its wall at `stiffness` (None: free space)."""
    s = sh.Scenario.preset("fig4")
    s.duration = duration
    if stiffness is None:
        s.environment.walls = []
    else:
        s.environment.walls[0].stiffness = stiffness
    return s


def three_dof(duration: float = 5.0) -> sh.Scenario:
    """A 3-DOF scenario: a slanted force into the corner of two walls."""
    s = sh.Scenario.preset("fig4")
    s.name = "corner-3dof"
    s.duration = duration
    s.dof = 3
    s.set_force(sh.SinusoidSignal(1.0, 0.25, offset=0.5), direction=[0.6, 0.8, 0.0])
    s.environment.walls = [
        sh.Wall([0.2, 0.0, 0.0], [-1.0, 0.0, 0.0], stiffness=3000.0, damping=2.0),
        sh.Wall([0.0, 0.15, 0.0], [0.0, -1.0, 0.0], stiffness=3000.0, damping=2.0),
    ]
    return s


def run_session(device: sh.DeviceNode, ve: sh.EnvironmentNode, ticks: int, start: float) -> float:
    """Runs both nodes in this thread: the handshake (failing the test after 5 s), then
    ``ticks`` ticks of each at about 1 kHz, on the clock ``time.monotonic() - start``.
    Returns the last node time."""
    import time

    now = 0.0
    while not device.handshake(now):
        ve.step(now)
        time.sleep(0.001)
        now = time.monotonic() - start
        assert now < 5.0, "the VE never answered"
    for _ in range(ticks):
        now = time.monotonic() - start
        device.step(now)
        ve.step(now)
        time.sleep(0.001)
    return now
