"""steadyhand: stable force feedback over delayed networks — the Python bindings.

Scenarios (device, model, operator, virtual environment, delays) as Python objects, the Rust
simulator of the master-model-based Smith predictor (MMSP) and the schemes it is compared with,
parallel parameter sweeps, and the paper's figures (:mod:`steadyhand.plot`, needs matplotlib)::

    import steadyhand as sh

    s = sh.Scenario.preset("fig4")          # or Scenario.load("mine.toml"), Scenario(...)
    s.device.mass = 0.25                    # every field is an attribute
    trace = sh.simulate(s, compensator="mmsp")
    trace.x_m, trace.f_e                    # numpy arrays, one value per step
    trace.metrics.bounded                   # the stability verdict

    result = sh.sweep(s, **{"delays.tau1.delay": [0.1, 0.5, 1.0],
                            "environment.walls.0.stiffness": [1e3, 3e3, 1e4]})
    result.bounded                          # a 3×3 bool array

    print(sh.compare("fig4"))               # none, smith, wave, tdpa, mmsp side by side
    sh.margins("fig4", order=10).plot()     # stability over model errors (paper figure 7)

Live use (:mod:`steadyhand.live`): packets (:func:`encode_packet`, :func:`decode_packet`), the
compensator halves (:class:`DeviceHalf`, :class:`EnvironmentHalf`), the VE
(:class:`VirtualEnvironment`) and the Rust runtime nodes (:class:`DeviceNode`,
:class:`EnvironmentNode`) over UDP or shared memory.

Every invalid value raises :class:`Error` (a ``ValueError``) naming the field and the constraint.
"""

# (No `from __future__ import annotations` here: it would leave a stray `annotations` name in
# `dir(steadyhand)`; this module's few annotations need no postponing.)
from . import _native
from ._native import Error
from . import _scenario_types
from ._scenario_types import *  # noqa: F403 (the generated scenario classes: their __all__)
from ._scenario import (
    ArrayLike1D,
    CompensatorName,
    FloatArray,
    PointsLike,
    Scenario,
    ScenarioWarning,
    VectorLike,
)
from ._analysis import Comparison, Judgement, MapAxes, StabilityMap, Verdict, compare, margins
from ._sim import (
    BodyTrack,
    Metrics,
    ProgressCallback,
    SharedTrace,
    SweepResult,
    TargetReport,
    Trace,
    WorldEnergy,
    read_mcap,
    simulate,
    simulate_shared,
    sweep,
)
from ._recording import Recording, Topic, read_recording
from ._identify import ExcitationKind, Identification, identify
from ._workspace import PoseOutcome, WorkspaceMap, workspace_map
from .live import (
    LoopSummary,
    run_paced,
    DecodeError,
    DeviceHalf,
    DeviceNode,
    EnvironmentHalf,
    EnvironmentNode,
    Packet,
    VirtualEnvironment,
    decode_packet,
    encode_packet,
    keygen,
)

__version__: str = _native.__version__

COLUMNS: tuple[str, ...] = tuple(_native.COLUMNS)
"""Trace column names, in CSV order."""


def presets() -> list[str]:
    """Names of the built-in scenarios (``Scenario.preset(name)``), in the order
    ``steadyhand presets`` lists them."""
    return _native.preset_names()


def compensators() -> list[CompensatorName]:
    """Names of the compensators :func:`simulate`, :func:`sweep` and :func:`compare` accept
    (``"none"``, ``"smith"``, ``"wave"``, ``"tdpa"``, ``"mmsp"``)."""
    return _native.compensator_names()  # type: ignore[return-value]


def scenario_schema_json() -> str:
    """The scenario format's JSON Schema as text (:meth:`Scenario.json_schema` parses it)."""
    return _native.scenario_schema()


def delay_steps(delay: float, dt: float) -> int:
    """Steps a sample sent with delay ``delay`` (s) spends in a channel stepping at ``dt`` (s):
    ``ceil(delay / dt)`` with a 1e-9-step tolerance, as the simulator computes it (a sample
    sent at step k is available from step ``k + delay_steps(τ, dt)``). Raises :class:`Error`
    for a delay outside [0, 60] s or a step outside [1e-6, 1] s (a zero step, a NaN)."""
    return _native.delay_steps(delay, dt)


__all__ = [
    "COLUMNS",
    "ExcitationKind",
    "Identification",
    "identify",
    "PoseOutcome",
    "WorkspaceMap",
    "workspace_map",
    "Comparison",
    "Judgement",
    "MapAxes",
    "StabilityMap",
    "Verdict",
    "compare",
    "margins",
    "DecodeError",
    "DeviceHalf",
    "DeviceNode",
    "EnvironmentHalf",
    "EnvironmentNode",
    "Packet",
    "VirtualEnvironment",
    "decode_packet",
    "encode_packet",
    "keygen",
    "LoopSummary",
    "run_paced",
    "Error",
    "Metrics",
    "ProgressCallback",
    "ArrayLike1D",
    "CompensatorName",
    "FloatArray",
    "PointsLike",
    "Scenario",
    "ScenarioWarning",
    "VectorLike",
    "SweepResult",
    "BodyTrack",
    "SharedTrace",
    "TargetReport",
    "WorldEnergy",
    "Trace",
    "__version__",
    "compensators",
    "delay_steps",
    "scenario_schema_json",
    "presets",
    "read_mcap",
    "read_recording",
    "Recording",
    "Topic",
    "simulate",
    "simulate_shared",
    "sweep",
]
__all__ += _scenario_types.__all__
