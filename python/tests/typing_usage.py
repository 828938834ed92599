"""A small program using the public API, type-checked with `mypy --strict` by test_typing.py.

It is not run by pytest (its name does not start with test_); it shows that the shipped type
information (py.typed, inline annotations, _native.pyi) is real: the asserted types below must
be what mypy infers.
"""

from __future__ import annotations

from typing import assert_type

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

import steadyhand as sh
from steadyhand import plot

s = sh.Scenario.preset("fig4")
s.device.mass = 0.3
s.delays.tau1 = 0.5
s.delays.tau1 = np.full(s.steps, 0.5)
s.delays.tau2 = sh.PiecewiseLinearDelay(np.array([[0.0, 0.5], [10.0, 1.0]]))
s.environment.walls[0].stiffness = 5000.0
s.set_force(np.zeros(s.steps))
assert_type(s.delays.tau1, sh.DelayProfile)
assert_type(s.steps, int)
assert_type(s.time, NDArray[np.float64])

custom = sh.Scenario(
    duration=5.0,
    force=sh.SinusoidSignal(amplitude=1.0, frequency=0.25, offset=0.5),
    environment=sh.Environment(walls=[sh.Wall([0.2], [-1.0], stiffness=3000.0)]),
    delays=sh.Delays(tau1=1.0, tau2=sh.ConstantDelay(0.5)),
)
text: str = custom.to_toml()
again: sh.Scenario = sh.Scenario.from_toml(text)

trace = sh.simulate(again, compensator="mmsp")
assert_type(trace, sh.Trace)
assert_type(trace.x_m, NDArray[np.float64])
assert_type(trace.metrics, sh.Metrics)
assert_type(trace.metrics.bounded, bool)
assert_type(trace.metrics.peak_f_e, float)
metrics: dict[str, bool | int | float] = trace.metrics.as_dict()
columns: dict[str, NDArray[np.float64]] = trace.to_dict()

# (with a type checker, pass the axes as grids=: a **{...} dict would also be matched against
# the keyword options progress/grids/chunk_size)
result = sh.sweep(s, "mmsp", progress=False, grids={"delays.tau1.delay": [0.1, 0.5]})
assert_type(result, sh.SweepResult)
bounded: NDArray[np.bool_] = result["bounded"]
shape: tuple[int, ...] = result.shape

names: list[str] = [*sh.presets(), *sh.compensators()]
for name in sh.compensators():  # each a CompensatorName, so simulate takes it
    assert_type(sh.simulate(s, name), sh.Trace)
steps: int = sh.delay_steps(1.0, 0.001)
warnings_of_run: list[str] = trace.warnings
causal: bool = sh.SinusoidDelay(0.5, 0.1, 10.0).is_causal()

# The generated classes of the optional tables and the shared world are typed too.
push = sh.Scenario.preset("shared-push")
assert_type(push.world, sh.World | None)
if isinstance(push.world, sh.RigidWorld):
    body = push.world.bodies[0]
    assert_type(body, sh.Body)
    assert_type(body.motion, sh.Motion)
    assert_type(body.shape.kind, sh.ShapeKind)
    assert_type(push.world.solver.iterations, int)
push.baselines = sh.Baselines(smith={"delay_estimate": 0.2})
assert push.baselines is not None
assert_type(push.baselines.smith.delay_estimate, float | None)


def live_forces(path: str) -> NDArray[np.float64]:
    back = sh.read_mcap(path)
    if isinstance(back, sh.Recording):
        return back.forces["f_e_recv"]
    return back.f_e_recv


ds = result.to_xarray()
sweep_fig: Figure = result.plot("peak_f_e")
trace_fig: Figure = trace.plot()
with sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True) as node:
    closed: bool = node.closed

fig = plot.figure4(trace)
assert_type(fig, Figure)
assert_type(plot.compare("fig4"), Figure)

try:
    sh.simulate(s, compensator="smith")
except sh.Error as e:
    message: str = str(e)

# Live use: packets, halves, VE, nodes.
frame: bytes = sh.encode_packet("device_state", 1, 1, 10, x=[0.1], v=[0.0])
packet = sh.decode_packet(frame, dof=1)
assert_type(packet, sh.Packet)
assert_type(packet.x, list[float] | None)
half = sh.EnvironmentHalf("mmsp", mass=0.2, friction=3.0)
x_mr, v_mr = half.reference(packet.x, packet.v)
assert_type(x_mr, list[float])
ve = sh.VirtualEnvironment(s)
f_e: list[float] = ve.step(x_mr, v_mr)
reply: tuple[list[float], float] = half.feedback(f_e)
feedback, x_h, v_h, energy = sh.DeviceHalf("mmsp", mass=0.2, friction=3.0).step([0.0], [0.0])
assert_type(energy, float)
node_type: type[sh.EnvironmentNode] = sh.EnvironmentNode
