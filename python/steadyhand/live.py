"""Live use: the wire format, the compensator halves and the VE as building blocks, and the
runtime nodes over real links — so a VE (or a device) can be prototyped in Python against a
Rust node, or the reverse.

A VE written in Python, answering a Rust ``steadyhand device`` over UDP, is
``examples/python_ve.py`` (a complete, tested program); its core, once per 1 ms tick::

    p = sh.decode_packet(datagram, dof=1)         # raises sh.DecodeError on anything damaged
    if p.kind == "hello":                         # the handshake: answer every Hello with
        sock.sendto(sh.encode_packet("hello", 1, seq, now_ns, session_id=4242), device)
    elif p.kind == "device_state":                # ours, or the device never sends its state
        x_mr, v_mr = half.reference(p.x, p.v)     # eq. 5: x_mr = x_h(t − τ1) − x_s
        f_e = ve.step(x_mr, v_mr)
        f, energy = half.feedback(f_e)
        sock.sendto(sh.encode_packet("environment_force", 1, seq, now_ns, p.sent_ns, f=f,
                                     energy=energy), device)

Vectors are lists of ``dof`` floats. The Rust nodes (:class:`EnvironmentNode`,
:class:`DeviceNode`) do all of that, plus the session handshake and the device-side safety,
over ``transport="udp"`` (``bind=``/``peer=``), ``"shm"`` (iceoryx2, ``service=``) or
``"zenoh"`` (user ``zenoh_user`` — default ``user0``, or ``user{i}`` for a shared scene's
user i — of scene ``zenoh_scene`` on key expressions ``steadyhand/{scene}/{user}/state`` and
``…/force``; ``zenoh_mode`` "peer" or "client", ``zenoh_connect=`` / ``zenoh_listen=`` lists
of endpoints such as ``"tcp/127.0.0.1:7447"``, where without either the VE listens and the
device connects; ``zenoh_scouting=True`` turns on multicast discovery), and record every tick and packet to MCAP with ``record="node.mcap"`` (the same channels as the
command line's ``--record``). A node is a context manager: ``with sh.DeviceNode(...) as node:``
closes it at the end of the block (:meth:`DeviceNode.close`: Bye sent and delivered, the
recording closed, the socket released), and a closed node refuses to step.

Over UDP and Zenoh the nodes authenticate and seal every datagram (Noise IK): each takes its own
private key (``key=``, made with :func:`keygen`) and its peer's public key (``peer_key=``);
``insecure=True`` is clear text, for debugging only. iceoryx2 stays on this machine and is not
authenticated.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Self

from . import _native
from ._native import DecodeError, Error, Packet, decode_packet, encode_packet
from ._scenario import CompensatorName, Scenario
from ._scenario_base import _data

__all__ = [
    "LoopSummary",
    "run_paced",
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
]


@dataclass(frozen=True)
class LoopSummary:
    """How a paced loop kept time (:func:`run_paced`): period error = ``|actual period − T|``."""

    ticks: int
    """Ticks run."""
    rate_hz: float
    """Nominal rate (Hz)."""
    missed_deadlines: int
    """Ticks that started more than a period late."""
    skipped_ticks: int
    """Of those, ticks not run at all (a stall beyond the catch-up burst)."""
    period_error_p50_us: float
    """Median period error (µs)."""
    period_error_p99_us: float
    """99th percentile (µs)."""
    period_error_p999_us: float
    """99.9th percentile (µs)."""
    period_error_max_us: float
    """Largest (µs)."""


def run_paced(
    callback: Callable[[float], bool | None],
    rate_hz: float = 1000.0,
    *,
    duration: float | None = None,
) -> LoopSummary:
    """Runs ``callback(now)`` at ``rate_hz`` with the runtime's pacer (the one ``serve`` and
    ``device`` tick with: sleep, then spin to each tick; late ticks are caught up so that a
    model stepped per tick keeps the peer's time), ``now`` being the tick's scheduled time (s)
    since the start, until the callback returns ``False``, ``duration`` seconds have passed or
    Ctrl-C. The GIL is free while waiting. A Python VE then needs no timing loop::

        with sh.EnvironmentNode("fig4", bind=..., peer=..., key=..., peer_key=...) as ve:
            def tick(now: float) -> bool:
                ve.step(now)
                return not ve.peer_left()        # False ends the loop
            timing = sh.run_paced(tick, 1000.0, duration=60.0)

    Returns the loop's :class:`LoopSummary`; an exception in the callback ends the loop and
    propagates. Raises Error for a rate outside [1, 10⁶] Hz."""
    return LoopSummary(**_native.run_paced(callback, rate_hz, duration))


def keygen(path: str | os.PathLike[str]) -> str:
    """Writes a new static key pair, as ``steadyhand keygen --out path`` does: the private key
    to ``path`` (mode 0600; a node refuses a private key others may read) and the public key to
    ``path.pub``; returns the public key in hex. Never overwrites a file (``OSError``)."""
    return _native.keygen(os.fspath(path))


def _scenario_data(scenario: Scenario | str) -> Any:
    s = Scenario.preset(scenario) if isinstance(scenario, str) else scenario
    return _data(s)


class _Half:
    """What both halves share: built from an explicit model or from a scenario."""

    _NATIVE: Any = None

    def __init__(
        self,
        compensator: CompensatorName = "mmsp",
        *,
        mass: float | None = None,
        friction: float | None = None,
        alpha: float = 1.0,
        dof: int = 1,
        dt: float = 0.001,
        scenario: Scenario | str | None = None,
    ) -> None:
        data = None if scenario is None else _scenario_data(scenario)
        self._half = self._NATIVE(
            compensator, mass=mass, friction=friction, alpha=alpha, dof=dof, dt=dt, scenario=data
        )


class DeviceHalf(_Half):
    """The device half of a compensator (MMSP: paper eq. 4), stepped from Python.

    Give the model as ``mass=`` (M̂), ``friction=`` (B̂), ``alpha=``, ``dof=``, ``dt=``, or a
    ``scenario=`` (its M̂, B̂, α, baseline settings, DOF and dt — needed for smith, wave, tdpa)."""

    _NATIVE = _native.DeviceHalf
    _half: _native.DeviceHalf


    def step(
        self,
        x_m: Sequence[float],
        v_m: Sequence[float],
        f_e: Sequence[float] | None = None,
        energy: float = 0.0,
    ) -> tuple[list[float], list[float], list[float], float]:
        """One step with the device state and the force that arrived this tick (``f_e``, or
        None when nothing arrived: the newest force received so far is used again, zero before
        the first). Returns ``(f_e_recv, x_h, v_h, energy)``: push the device with
        ``-f_e_recv`` (MMSP: α F_e(t − τ2)) and send x_h, v_h, energy to the VE."""
        return self._half.step(x_m, v_m, f_e, energy)


class EnvironmentHalf(_Half):
    """The VE half of a compensator (MMSP: paper eq. 5): per tick call :meth:`reference`
    once, compute F_e, then :meth:`feedback` once. Arguments as for :class:`DeviceHalf`."""

    _NATIVE = _native.EnvironmentHalf
    _half: _native.EnvironmentHalf


    def reference(
        self,
        x_h: Sequence[float] | None = None,
        v_h: Sequence[float] | None = None,
        energy: float = 0.0,
    ) -> tuple[list[float], list[float]]:
        """The reference ``(x_mr, v_mr)`` for the VE from the device sample that arrived this
        tick (or None when nothing arrived: the newest sample received so far is used again,
        zero before the first): MMSP x_mr = x_h(t − τ1) − x_s."""
        return self._half.reference(x_h, v_h, energy)

    def feedback(self, f_e: Sequence[float]) -> tuple[list[float], float]:
        """Takes the F_e the VE computed; returns ``(f, energy)`` to send back."""
        return self._half.feedback(f_e)


class VirtualEnvironment:
    """The scenario's virtual environment (probe, coupling, walls), stepped from Python."""

    def __init__(self, scenario: Scenario | str) -> None:
        self._ve = _native.VirtualEnvironment(_scenario_data(scenario))

    def step(self, x_mr: list[float], v_mr: list[float]) -> list[float]:
        """One VE tick toward the reference (x_mr, ẋ_mr); returns the coupling force F_e."""
        return self._ve.step(list(x_mr), list(v_mr))

    @property
    def x_e(self) -> list[float]:
        """Probe position x_e (m)."""
        return self._ve.x_e

    @property
    def v_e(self) -> list[float]:
        """Probe velocity ẋ_e (m/s)."""
        return self._ve.v_e

    @property
    def penetration(self) -> float:
        """Deepest penetration of the probe into a wall (m)."""
        return self._ve.penetration


def _path(p: str | os.PathLike[str] | None) -> str | None:
    return None if p is None else os.fspath(p)


def _peer_keys(
    keys: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None,
) -> str | list[str] | None:
    if keys is None or isinstance(keys, (str, os.PathLike)):
        return _path(keys)
    return [os.fspath(k) for k in keys]


class _LiveNode:
    """What both runtime nodes share: the end of a session (:meth:`finish`, :meth:`close`)
    and the context-manager protocol."""

    _node: Any
    _now: float = 0.0
    _report: dict[str, Any] | None = None
    realtime: str = "normal"
    """How the constructing thread runs: ``"normal"``, ``"SCHED_FIFO 50, memory locked"``, …"""

    def _ticked(self, now: float, result: Any) -> Any:
        """``result`` of a tick at ``now`` (checked by the node): remembered for :meth:`close`."""
        self._now = max(self._now, now)
        return result

    @property
    def closed(self) -> bool:
        """Whether :meth:`finish` or :meth:`close` ended the session (the node steps no
        more; its socket or shared-memory ports are released)."""
        return bool(self._node.finished())

    def finish(self, now: float) -> dict[str, Any] | None:
        """Ends the session at node time ``now`` (s): sends Bye, delivers what the emulated
        delay still holds (waiting at most that delay plus 0.5 s, without further steps),
        closes the MCAP recording (``record=``) and releases the link; returns ``{"path",
        "written", "dropped"}`` when recording, else None. Afterwards the node refuses to
        step; :meth:`stats` gives the final counters."""
        self._report = self._node.finish(now)
        return self._report

    def close(self) -> dict[str, Any] | None:
        """:meth:`finish` at the latest time the node was stepped at, if the session is still
        open; else nothing more. Returns the recording's summary, as :meth:`finish` did."""
        if not self.closed:
            return self.finish(self._now)
        return self._report

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _enter_realtime(realtime: int | bool | None, cpu: int | None) -> str:
    """Applies a node constructor's ``realtime`` / ``cpu`` to the calling thread."""
    if realtime is True:
        priority: int | None = 50
    elif realtime is None or realtime is False:
        priority = None
    elif isinstance(realtime, int) and 1 <= realtime <= 99:
        priority = realtime
    else:
        raise Error(f"realtime must be a SCHED_FIFO priority in 1..=99 or True, got {realtime!r}")
    if cpu is not None and (isinstance(cpu, bool) or not isinstance(cpu, int) or cpu < 0):
        raise Error(f"cpu must be a CPU number ≥ 0, got {cpu!r}")
    return _native.enter_realtime(priority, cpu)


class EnvironmentNode(_LiveNode):
    """The Rust VE node (each user's VE half, the scenario's world, seats and the session
    handshake, driven over its link by the runtime's host, as ``steadyhand serve`` runs it);
    call :meth:`step` once per tick from your own loop with a monotonic time in seconds.

    A single-user scenario is a VE of one user, over a link to its one device (UDP: it binds
    ``bind``, default ``127.0.0.1:7700``, and answers ``peer``, default ``127.0.0.1:7701``). A
    shared scenario (``[[users]]``, ``[world]``: e.g. ``"shared-push"``) is one VE for its K
    users in one world, over one UDP socket at ``bind`` that seats each device by its address
    and the user it asks for, one Zenoh session subscribed to the scene's every user, or one
    iceoryx2 service per user (``{service}/user{i}``; ``with_shm=True`` adds these beside the
    socket).

    The link emulates a network on what this node sends, as the command line's options do:
    by default the scenario's own τ2 (each user's τ2ᵢ in a shared scene), or a constant
    ``delay`` (s), or the delay profile of the scenario ``profile`` (its τ2; a preset name or
    a :class:`Scenario`), plus an extra delay uniform in ``[0, jitter]`` s (it may reorder),
    each datagram lost with probability ``loss``, the randomness seeded with ``seed``.

    Over UDP and Zenoh every datagram is sealed and authenticated: ``key`` is this node's
    private key file (from :func:`keygen` or ``steadyhand keygen``) and ``peer_key`` the
    device's public key (a file or hex, or a list of them, one per device it lets in;
    ``authorized_keys`` a file of them, one hex key per line); ``psk`` adds a pre-shared key
    file. Without keys the node refuses to start unless ``insecure=True`` (clear text: anyone
    who can send from a device's address can then speak for it).

    ``realtime`` (a SCHED_FIFO priority 1–99, or True for 50) runs the thread that constructs
    the node — the one that should call :meth:`step` — in real time with memory locked, and
    ``cpu`` pins it to one CPU; a system that refuses raises ``OSError`` saying what and why
    (no silent fallback). ``node.realtime`` names the mode (``"normal"``, ``"SCHED_FIFO 50,
    memory locked, CPU 1"``)."""

    def __init__(
        self,
        scenario: Scenario | str,
        compensator: CompensatorName = "mmsp",
        *,
        transport: str = "udp",
        bind: str | None = None,
        peer: str | None = None,
        service: str = "steadyhand",
        with_shm: bool = False,
        delay: float | None = None,
        profile: Scenario | str | None = None,
        jitter: float = 0.0,
        loss: float = 0.0,
        seed: int = 1,
        record: str | os.PathLike[str] | None = None,
        key: str | os.PathLike[str] | None = None,
        peer_key: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None = None,
        authorized_keys: str | os.PathLike[str] | None = None,
        psk: str | os.PathLike[str] | None = None,
        insecure: bool = False,
        realtime: int | bool | None = None,
        cpu: int | None = None,
        zenoh_mode: str = "peer",
        zenoh_connect: Sequence[str] = (),
        zenoh_listen: Sequence[str] = (),
        zenoh_scouting: bool = False,
        zenoh_scene: str = "default",
        zenoh_user: str | None = None,
    ) -> None:
        self.realtime = _enter_realtime(realtime, cpu)
        self._node = _native.EnvironmentNode(
            _scenario_data(scenario),
            compensator,
            transport=transport,
            bind=bind,
            peer=peer,
            service=service,
            with_shm=with_shm,
            delay=delay,
            profile=None if profile is None else _scenario_data(profile),
            jitter=jitter,
            loss=loss,
            seed=seed,
            record=None if record is None else os.fspath(record),
            key=_path(key),
            peer_key=_peer_keys(peer_key),
            authorized_keys=_path(authorized_keys),
            psk=_path(psk),
            insecure=insecure,
            zenoh_mode=zenoh_mode,
            zenoh_connect=list(zenoh_connect),
            zenoh_listen=list(zenoh_listen),
            zenoh_scouting=zenoh_scouting,
            zenoh_scene=zenoh_scene,
            zenoh_user=zenoh_user,
        )

    def step(self, now: float) -> dict[str, Any]:
        """One tick at node time ``now`` (s): ``{"users": [...], ...}``, each user's
        ``{"active", "x_mr", "x_e", "f_e"}`` in ``users``, and user 0's (a single-user VE's
        one user) at the top."""
        return self._ticked(now, self._node.step(now))

    def peer_left(self) -> bool:
        """Whether every device that joined has ended its session with Bye (and one did)."""
        return self._node.peer_left()

    def stats(self) -> dict[str, Any]:
        """Node counters as ``serve``'s report gives them: every user's added up (steps,
        states received, peer joins, …; peak F_e the largest) at the top, each user's in
        ``users``, ``dropped_unseated``, how the datagrams were protected (``security``:
        ``authenticated``, ``insecure`` or ``local``) and the endpoint's counters
        (``handshakes``, ``dropped_unauthenticated``, ``dropped_replayed``, ``peers_refused``,
        ``peers_unreadable``, ``dropped_foreign``)."""
        return self._node.stats()



class DeviceNode(_LiveNode):
    """The Rust device node with the scenario's simulated device (plant + operator): call
    :meth:`handshake` until it returns True, then :meth:`step` once per tick. Every commanded
    force is finite and at most ``max_force``; a silent VE fades the force out.

    What it sends is delayed by the scenario's τ1 unless ``delay`` or ``profile`` says
    otherwise (as for :class:`EnvironmentNode`); over UDP it binds ``bind``, default
    ``127.0.0.1:7701``, and talks to the VE at ``peer``, default ``127.0.0.1:7700``.

    ``user`` is the user of a shared VE this device asks to be (None: any free one). With a
    shared scenario it is required, and the device is that user: their device, model,
    operator and τ1, and over iceoryx2 the service ``{service}/user{i}``. A VE that cannot
    seat the device (``server full: 2 users``, a taken or missing user) makes
    :meth:`handshake` raise ``ConnectionRefusedError`` (an ``OSError``) with its reason.

    ``key`` / ``peer_key`` (the VE's public key) / ``psk`` seal every UDP datagram as for
    :class:`EnvironmentNode` (or ``insecure=True`` for clear text); a VE that does not know
    this device's key makes :meth:`handshake` raise ``OSError`` ("handshake failed: peer key
    not authorised"). ``realtime`` and ``cpu`` run the constructing thread in real time as for
    :class:`EnvironmentNode`."""

    def __init__(
        self,
        scenario: Scenario | str,
        compensator: CompensatorName = "mmsp",
        *,
        transport: str = "udp",
        bind: str | None = None,
        peer: str | None = None,
        service: str = "steadyhand",
        delay: float | None = None,
        profile: Scenario | str | None = None,
        jitter: float = 0.0,
        loss: float = 0.0,
        seed: int = 1,
        max_force: float = 20.0,
        watchdog_timeout: float = 0.1,
        watchdog_ramp: float = 0.2,
        record: str | os.PathLike[str] | None = None,
        user: int | None = None,
        key: str | os.PathLike[str] | None = None,
        peer_key: str | os.PathLike[str] | None = None,
        psk: str | os.PathLike[str] | None = None,
        insecure: bool = False,
        realtime: int | bool | None = None,
        cpu: int | None = None,
        zenoh_mode: str = "peer",
        zenoh_connect: Sequence[str] = (),
        zenoh_listen: Sequence[str] = (),
        zenoh_scouting: bool = False,
        zenoh_scene: str = "default",
        zenoh_user: str | None = None,
    ) -> None:
        self.realtime = _enter_realtime(realtime, cpu)
        self._node = _native.DeviceNode(
            _scenario_data(scenario),
            compensator,
            transport=transport,
            bind=bind,
            peer=peer,
            service=service,
            delay=delay,
            profile=None if profile is None else _scenario_data(profile),
            jitter=jitter,
            loss=loss,
            seed=seed,
            max_force=max_force,
            watchdog_timeout=watchdog_timeout,
            watchdog_ramp=watchdog_ramp,
            record=None if record is None else os.fspath(record),
            user=user,
            key=_path(key),
            peer_key=_path(peer_key),
            psk=_path(psk),
            insecure=insecure,
            zenoh_mode=zenoh_mode,
            zenoh_connect=list(zenoh_connect),
            zenoh_listen=list(zenoh_listen),
            zenoh_scouting=zenoh_scouting,
            zenoh_scene=zenoh_scene,
            zenoh_user=zenoh_user,
        )

    def handshake(self, now: float) -> bool:
        """Runs the session handshake only; True once the VE has answered."""
        return bool(self._ticked(now, self._node.handshake(now)))

    def step(self, now: float) -> dict[str, Any]:
        """One tick: ``{"x_m", "x_h", "f_e_recv", "force", "gain", "link"}`` (``f_e_recv`` is
        α F_e(t − τ2); ``link`` is "waiting", "connected" or "lost")."""
        return self._ticked(now, self._node.step(now))

    def stats(self) -> dict[str, Any]:
        """Node counters, ``security`` and the link's counters (as
        :meth:`EnvironmentNode.stats`)."""
        return self._node.stats()

