"""Type stubs of the compiled extension ``steadyhand._native`` (crates/steadyhand-py).

Scenario data crosses the boundary as plain data in the scenario file format: nested dicts,
lists, numbers, strings and numpy arrays.
"""

from collections.abc import Callable, Sequence
from typing import Any, Final, Literal, TypeAlias

import numpy as np
from numpy.typing import NDArray

__version__: Final[str]
MAX_TRACE_BYTES: Final[int]
"""Largest trace (bytes) one run may allocate; a longer run raises Error."""
COLUMNS: Final[list[str]]
"""Trace column names, in CSV order."""

CompensatorName: TypeAlias = Literal["none", "smith", "wave", "tdpa", "mmsp"]
PacketKind: TypeAlias = Literal["hello", "bye", "heartbeat", "device_state", "environment_force"]

class Error(ValueError):
    """An invalid scenario, value or name; the message names the field and the constraint."""

def preset_names() -> list[str]:
    """Names of the built-in scenarios."""

def compensator_names() -> list[str]:
    """Names of the compensators ``simulate`` accepts."""

def preset(name: str) -> dict[str, Any]:
    """The data of the built-in scenario ``name``."""

def from_toml(text: str) -> dict[str, Any]:
    """Parses and validates scenario TOML text; returns its data."""

def to_toml(scenario: Any) -> str:
    """Validates scenario data and returns it as TOML text."""

def validate(scenario: Any) -> list[str]:
    """Validates scenario data; raises Error naming the first invalid field. Returns the
    scenario's warnings (valid, outside the paper's assumptions), one line each."""

def scenario_schema() -> str:
    """The scenario format's JSON Schema (derived from the Rust types), as JSON text."""

def delay_rate(profile: Any, dt: float | None = None) -> float:
    """The largest rate τ̇ of one delay profile's data; ``dt`` for a per-step array without
    its own."""

def normalize(scenario: Any) -> dict[str, Any]:
    """Validates scenario data and returns it in canonical form."""

def step_count(duration: float, dt: float) -> int:
    """``round(duration / dt)``; raises Error for non-positive or non-finite values."""

def delay_steps(delay: float, dt: float) -> int:
    """Steps a sample with delay ``delay`` spends in a channel stepping at ``dt``; raises
    Error for a delay or step outside their plausible ranges."""

def simulate(
    scenario: Any, compensator: str, record: str | None = None
) -> tuple[dict[str, NDArray[np.float64]], dict[str, bool | int | float], int, float, list[str]]:
    """Simulates scenario data; returns ``(columns, metrics, dof, dt, warnings)``. With
    ``record``, also writes the trace to that MCAP file."""

def simulate_shared(
    scenario: Any, compensators: Sequence[str], record: str | None = None
) -> dict[str, Any]:
    """Simulates a shared scenario; returns a dict with ``users`` (a list of ``(columns,
    metrics)``), ``names``, ``bodies`` (name → ``(positions, rotations)``), ``energy`` and
    ``target`` (dicts or None), ``dof`` and ``dt``."""

def write_csv(path: str, columns: dict[str, NDArray[np.float64]], dof: int, dt: float) -> None:
    """Writes trace columns as the CSV ``steadyhand sim --csv`` writes."""

def read_recording(path: str) -> dict[str, Any]:
    """Reads any recording; returns a dict: ``complete``, ``stopped_at``, ``session``,
    ``dropped``, ``tables`` (topic → ``(log_time, columns)``), ``frames`` (topic →
    ``(log_time, [bytes])``) and ``trace`` (``(columns, metrics, dof, dt, compensator)`` for a
    single user's simulation, else None)."""

class Sweep:
    """A prepared parameter sweep over dotted field paths."""

    def __init__(
        self, scenario: Any, compensator: str, axes: Sequence[tuple[str, Sequence[Any]]]
    ) -> None: ...
    @property
    def size(self) -> int:
        """Number of grid points."""
    @property
    def shape(self) -> list[int]:
        """Grid shape."""
    @property
    def users(self) -> int:
        """Users of a shared base scenario (a last axis of the results), 0 otherwise."""
    @property
    def paths(self) -> list[str]:
        """The axes' field paths in the core's style."""
    def run(self, start: int, stop: int) -> dict[str, NDArray[Any]]:
        """Simulates flat points ``start..stop`` in parallel; flat metric arrays."""

# --- comparison and linear analysis (crates/steadyhand-py/src/analysis.rs) ---

def compare(
    scenario: Any, compensators: Sequence[str] | None = None, delay_estimate: float | None = None
) -> tuple[list[tuple[str, dict[str, bool | int | float], dict[str, str | float]]], str]:
    """Simulates scenario data once per compensator; returns ``(rows, table)``, each row
    ``(name, metrics, judgement)``."""

def stability_map(
    scenario: Any,
    compensator: str,
    rows: Sequence[float],
    columns: Sequence[float],
    order: int = 4,
    cascade: bool = False,
    round_trip: float | None = None,
    hand: tuple[float, float] | None = None,
    force_input: bool = False,
    delay_estimate: float | None = None,
    axes: str = "model",
) -> dict[str, Any]:
    """The linear stability map over (m̂/m, b̂/b) or, with ``axes="hand"``, over
    (K̂_h/K_h, B̂_h/B_h); ``abscissa`` is flat, row-major."""

# --- live use (crates/steadyhand-py/src/live.rs) ---

class DecodeError(Error):
    """A datagram that is not a valid steadyhand packet; the message names the cause."""

class Packet:
    """A decoded packet; payload fields the kind does not carry are None."""

    @property
    def kind(self) -> PacketKind: ...
    @property
    def dof(self) -> int: ...
    @property
    def sequence(self) -> int: ...
    @property
    def sent_ns(self) -> int: ...
    @property
    def echo_ns(self) -> int: ...
    @property
    def x(self) -> list[float] | None: ...
    @property
    def v(self) -> list[float] | None: ...
    @property
    def f(self) -> list[float] | None: ...
    @property
    def energy(self) -> float | None: ...
    @property
    def hand(self) -> tuple[float, float] | None:
        """The online hand estimate (K̂_h, B̂_h) a device_state carries, if any."""
    @property
    def session_id(self) -> int | None: ...
    @property
    def rate_hz(self) -> float | None: ...
    @property
    def user(self) -> int | None: ...
    @property
    def users(self) -> int | None: ...
    @property
    def reason(self) -> str | None: ...

def encode_packet(
    kind: PacketKind,
    dof: int,
    sequence: int,
    sent_ns: int,
    echo_ns: int = 0,
    *,
    x: Sequence[float] | None = None,
    v: Sequence[float] | None = None,
    f: Sequence[float] | None = None,
    energy: float = 0.0,
    session_id: int = 0,
    rate_hz: float = 1000.0,
    user: int = 65535,
    users: int = 0,
    reason: str | None = None,
    hand: tuple[float, float] | None = None,
) -> bytes:
    """Encodes one packet ("hello", "bye", "heartbeat", "device_state", "environment_force",
    "refused"); ``hand`` = (K̂_h, B̂_h) adds an online hand estimate to a device_state."""

def decode_packet(data: bytes, dof: int | None = None) -> Packet:
    """Decodes one datagram; raises DecodeError naming the cause."""

def keygen(path: str) -> str:
    """Writes a key pair (``path`` mode 0600, ``path.pub``); returns the public key in hex."""

class DeviceHalf:
    """A compensator's device half (MMSP: eq. 4)."""

    def __init__(
        self,
        compensator: CompensatorName = "mmsp",
        *,
        mass: float | None = None,
        friction: float | None = None,
        alpha: float = 1.0,
        dof: int = 1,
        dt: float = 0.001,
        scenario: Any = None,
    ) -> None: ...
    def step(
        self,
        x_m: Sequence[float],
        v_m: Sequence[float],
        f_e: Sequence[float] | None = None,
        energy: float = 0.0,
    ) -> tuple[list[float], list[float], list[float], float]:
        """Returns ``(f_e_recv, x_h, v_h, energy)``; push the device with ``-f_e_recv`` (α F_e(t − τ2))."""

class EnvironmentHalf:
    """A compensator's VE half (MMSP: eq. 5)."""

    def __init__(
        self,
        compensator: CompensatorName = "mmsp",
        *,
        mass: float | None = None,
        friction: float | None = None,
        alpha: float = 1.0,
        dof: int = 1,
        dt: float = 0.001,
        scenario: Any = None,
    ) -> None: ...
    def reference(
        self,
        x_h: Sequence[float] | None = None,
        v_h: Sequence[float] | None = None,
        energy: float = 0.0,
    ) -> tuple[list[float], list[float]]:
        """The VE's reference ``(x_mr, v_mr)`` from the newest device sample."""
    def feedback(self, f_e: Sequence[float]) -> tuple[list[float], float]:
        """Takes F_e; returns ``(f, energy)`` to send back."""

class VirtualEnvironment:
    def __init__(self, scenario: Any) -> None: ...
    def step(self, x_mr: Sequence[float], v_mr: Sequence[float]) -> list[float]: ...
    @property
    def x_e(self) -> list[float]: ...
    @property
    def v_e(self) -> list[float]: ...
    @property
    def penetration(self) -> float: ...

class EnvironmentNode:
    def __init__(
        self,
        scenario: Any,
        compensator: CompensatorName = "mmsp",
        *,
        transport: str = "udp",
        bind: str | None = None,
        peer: str | None = None,
        service: str = "steadyhand",
        with_shm: bool = False,
        delay: float | None = None,
        profile: Any = None,
        jitter: float = 0.0,
        loss: float = 0.0,
        seed: int = 1,
        record: str | None = None,
        key: str | None = None,
        peer_key: str | Sequence[str] | None = None,
        authorized_keys: str | None = None,
        psk: str | None = None,
        insecure: bool = False,
        zenoh_mode: str = "peer",
        zenoh_connect: list[str] = ...,
        zenoh_listen: list[str] = ...,
        zenoh_scouting: bool = False,
        zenoh_scene: str = "default",
        zenoh_user: str | None = None,
    ) -> None: ...
    def step(self, now: float) -> dict[str, Any]: ...
    def peer_left(self) -> bool: ...
    def stats(self) -> dict[str, Any]: ...
    def finish(self, now: float) -> dict[str, Any] | None: ...
    def finished(self) -> bool: ...

class DeviceNode:
    def __init__(
        self,
        scenario: Any,
        compensator: CompensatorName = "mmsp",
        *,
        transport: str = "udp",
        bind: str | None = None,
        peer: str | None = None,
        service: str = "steadyhand",
        delay: float | None = None,
        profile: Any = None,
        jitter: float = 0.0,
        loss: float = 0.0,
        seed: int = 1,
        max_force: float = 20.0,
        watchdog_timeout: float = 0.1,
        watchdog_ramp: float = 0.2,
        record: str | None = None,
        user: int | None = None,
        key: str | None = None,
        peer_key: str | None = None,
        psk: str | None = None,
        insecure: bool = False,
        zenoh_mode: str = "peer",
        zenoh_connect: list[str] = ...,
        zenoh_listen: list[str] = ...,
        zenoh_scouting: bool = False,
        zenoh_scene: str = "default",
        zenoh_user: str | None = None,
    ) -> None: ...
    def handshake(self, now: float) -> bool: ...
    def step(self, now: float) -> dict[str, Any]: ...
    def stats(self) -> dict[str, Any]: ...
    def finish(self, now: float) -> dict[str, Any] | None: ...
    def finished(self) -> bool: ...

def run_paced(
    callback: Callable[[float], bool | None], rate_hz: float = 1000.0, duration: float | None = None
) -> dict[str, Any]:
    """Calls ``callback(now)`` at ``rate_hz`` with the runtime's pacer; returns its timing."""

def identify_device(
    scenario: dict[str, Any],
    kind: str,
    amplitude: float,
    f_min: float,
    f_max: float,
    duration: float,
    max_force: float,
    position_noise: float,
    velocity_noise: float,
    seed: int,
) -> dict[str, Any]:
    """Drives a scenario's simulated device with a force excitation and fits M̂, B̂."""

def identify_fit(dt: float, dof: int, v: list[float], u: list[float]) -> dict[str, Any]:
    """Fits M̂, B̂ to velocities and held forces (steps × dof, flat)."""

def workspace_map(
    scenario: dict[str, Any], compensator: str, reaches: list[float], angles: list[float]
) -> str:
    """The arm's workspace map as JSON text."""

def enter_realtime(priority: int | None = None, cpu: int | None = None) -> str:
    """Runs the calling thread in real time (SCHED_FIFO, memory locked) and/or pinned."""
