"""The matched-model invariants (docs/ARCHITECTURE.md, "Discrete time: rules and invariants"),
checked from Python with numpy.

With M̂ = M and B̂ = B (paper eq. 4–8):

1. the x_h stream does not depend on the virtual environment at all;
2. with constant delays the VE sees a local, undelayed loop: x_mr[k] is the position of the
   device simulated locally, with no delay and no compensation, driven by F_h[k − d1] against
   the same VE, where d1 = delay_steps(τ1, dt).

About the reference of (2). The simulator holds one step of *computational* delay on the
device's force path even when τ2 = 0 (the device reads the newest F_e before the VE computes
this step's, sim.rs): a zero-delay run with compensator "none" therefore pushes the device
with F_e[k − 1], not F_e[k]. The VE side of MMSP has no such step (its model copy is advanced
with F_e[k] of the same step). So the exact reference is the local loop in which the VE force
acts on the device in the same step. Two ways to get it, both checked to 1e-9:

- the simulator itself, with zero delays, compensator "mmsp", matched model and the sampled
  force F_h shifted by d1 steps: its x_mr is that local loop (eq. 8 with τ1 = 0);
- an independent numpy re-implementation of the device (exact ZOH of M ẍ + B ẋ = u) against
  the 1-DOF VE (backward-Euler probe, unilateral wall), with a ``lag`` of 0 or 1 steps on the
  force path. With lag 1 it reproduces the zero-delay "none" run too, which pins down that
  one step of computational delay (and shows why "none" at zero delay is not the reference).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import steadyhand as sh
from conftest import wall_scenario

WALLS = [None, 200.0, 3000.0, 10_000.0]


def test_x_h_does_not_depend_on_the_environment() -> None:
    traces = {k: sh.simulate(wall_scenario(k, 30.0), "mmsp") for k in WALLS}
    free = traces[None]
    for k, trace in traces.items():
        assert np.max(np.abs(trace.x_h - free.x_h)) <= 1e-12, k
        assert np.max(np.abs(trace.v_h - free.v_h)) <= 1e-12, k
    # not vacuous: the walls push back and the device motion differs
    assert np.max(np.abs(traces[10_000.0].f_e_recv)) > 1.0
    assert np.max(np.abs(traces[10_000.0].x_m - free.x_m)) > 0.01


def _shifted(f_h: np.ndarray, d: int) -> np.ndarray:
    out = np.zeros_like(f_h)
    out[d:] = f_h[: len(f_h) - d]
    return out


def _local_scenario(s: sh.Scenario, force: np.ndarray) -> sh.Scenario:
    local = s.copy()
    local.delays = sh.Delays(0.0, 0.0)
    local.set_force(force)
    return local


@pytest.mark.parametrize("stiffness", WALLS)
def test_x_mr_is_the_undelayed_local_loop_driven_by_the_delayed_force(
    stiffness: float | None,
) -> None:
    s = wall_scenario(stiffness)
    trace = sh.simulate(s, "mmsp")
    d1 = sh.delay_steps(s.delays.tau1.delay, s.dt)  # type: ignore[union-attr]
    assert d1 == 1000
    local = sh.simulate(_local_scenario(s, _shifted(trace.f_h, d1)), "mmsp")
    assert np.max(np.abs(trace.x_mr - local.x_mr)) <= 1e-9
    # not vacuous: the reference reaches the wall region and the VE pushes back
    assert trace.x_mr.max() > 0.19
    if stiffness is not None:
        assert trace.metrics.contact_fraction > 0.1


# --- an independent numpy model of the local loop (1-DOF) --------------------------------------


class _Device:
    """Exact zero-order hold of M ẍ + B ẋ = u (model.rs), for a·dt ≥ 1e-3."""

    def __init__(self, m: float, b: float, dt: float) -> None:
        a = b / m
        assert a * dt >= 1e-3
        ome = -math.expm1(-a * dt)
        self.xv, self.xu = ome / a, (dt - ome / a) / b
        self.vv, self.vu = 1.0 - ome, ome / b
        self.x = self.v = 0.0

    def step(self, u: float) -> None:
        self.x, self.v = self.x + self.v * self.xv + u * self.xu, self.v * self.vv + u * self.vu


class _Ve1d:
    """The 1-DOF VE of environment.rs: backward-Euler probe, coupling, unilateral walls."""

    def __init__(self, env: sh.Environment, dt: float) -> None:
        self.kc, self.bc = env.coupling.stiffness, env.coupling.damping
        self.m, self.be = env.probe.mass, env.probe.damping
        self.walls = [
            (w.position[0], w.normal[0] / abs(w.normal[0]), w.stiffness, w.damping)
            for w in env.walls
        ]
        self.dt, self.x, self.v = dt, 0.0, 0.0

    @staticmethod
    def _depth(wall: tuple[float, float, float, float], x: float) -> float:
        p, n, _, _ = wall
        return -n * (x - p)

    def _solve(self, x_mr: float, v_mr: float, active: list[bool]) -> float:
        dt = self.dt
        a = self.m + dt * (self.bc + self.be) + dt * dt * self.kc
        rhs = self.v * self.m + (self.kc * (x_mr - self.x) + v_mr * self.bc) * dt
        for on, w in zip(active, self.walls):
            if on:
                _, n, k, b = w
                a += n * n * (dt * (k * dt + b))
                rhs += n * (k * self._depth(w, self.x) * dt)
        root = math.sqrt(a)  # the 1×1 Cholesky solve of the Rust code
        return rhs / root / root

    def step(self, x_mr: float, v_mr: float) -> float:
        dt = self.dt
        active = [self._depth(w, self.x + self.v * dt) > 0.0 for w in self.walls]
        v_next = self._solve(x_mr, v_mr, active)
        for _ in range(4):
            x_next = self.x + v_next * dt
            refined = []
            for on, w in zip(active, self.walls):
                _, n, k, b = w
                depth = self._depth(w, x_next)
                refined.append(depth > 0.0 and (not on or k * depth - b * n * v_next >= 0.0))
            if refined == active:
                break
            active = refined
            v_next = self._solve(x_mr, v_mr, active)
        self.v = v_next
        self.x += v_next * dt
        return self.kc * (x_mr - self.x) + self.bc * (v_mr - self.v)


def _numpy_local_loop(s: sh.Scenario, force: np.ndarray, lag: int) -> np.ndarray:
    """Device against the VE with no channel; the VE force of step k acts on the device during
    step k + lag."""
    dev = _Device(s.device.mass, s.device.friction, s.dt)
    ve = _Ve1d(s.environment, s.dt)
    xs = np.empty(len(force))
    pending = [0.0] * lag
    for k, f in enumerate(force):
        xs[k] = dev.x
        f_e = ve.step(dev.x, dev.v)
        pending.append(f_e)
        dev.step(f - s.alpha * pending.pop(0))
    return xs


@pytest.mark.parametrize("stiffness", [None, 3000.0])
def test_x_mr_matches_an_independent_numpy_local_loop(stiffness: float | None) -> None:
    s = wall_scenario(stiffness, duration=12.0)
    trace = sh.simulate(s, "mmsp")
    d1 = sh.delay_steps(1.0, s.dt)
    force = _shifted(trace.f_h, d1)
    same_step = _numpy_local_loop(s, force, lag=0)
    assert np.max(np.abs(trace.x_mr - same_step)) <= 1e-9
    # compensator "none" with zero delays is the local loop with one step of lag on the force
    # path, not the undelayed reference:
    none_local = sh.simulate(_local_scenario(s, force), "none")
    next_step = _numpy_local_loop(s, force, lag=1)
    assert np.max(np.abs(none_local.x_m - next_step)) <= 1e-9
    np.testing.assert_array_equal(none_local.x_mr, none_local.x_m)
    if stiffness is not None:
        assert np.max(np.abs(none_local.x_m - trace.x_mr)) > 1e-7
