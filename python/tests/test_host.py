"""The Python nodes run on the runtime's one host: the emulator's real counters reach the
recording, `finish()` delivers the Byes the emulator still holds, and a finished node ticks
no more. Real UDP sockets on 127.0.0.1, every wait bounded."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest

import steadyhand as sh
from conftest import run_session


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _pair(
    delay: float, record: Path | None, keys: Path
) -> tuple[sh.DeviceNode, sh.EnvironmentNode]:
    """A device and a VE on loopback, each with a fresh key pair in ``keys``."""
    ve_public = sh.keygen(keys / "ve")
    device_public = sh.keygen(keys / "device")
    ve_port, dev_port = _free_port(), _free_port()
    ve = sh.EnvironmentNode(
        "fig4", bind=f"127.0.0.1:{ve_port}", peer=f"127.0.0.1:{dev_port}", delay=0.0,
        key=keys / "ve", peer_key=device_public,
    )
    dev = sh.DeviceNode(
        "fig4", bind=f"127.0.0.1:{dev_port}", peer=f"127.0.0.1:{ve_port}", delay=delay,
        record=record, key=keys / "device", peer_key=ve_public,
    )
    return dev, ve


def test_finish_delivers_the_held_bye_and_the_recording_has_the_emulator_counters(
    tmp_path: Path,
) -> None:
    record = tmp_path / "device.mcap"
    # What the device sends is held 0.2 s by its emulator.
    dev, ve = _pair(0.2, record, tmp_path)
    start = time.monotonic()
    now = run_session(dev, ve, 600, start)
    # The device stops; its Byes sit in the emulator for 0.2 s. finish() must still send them
    # (nobody steps the device after this).
    recording = dev.finish(time.monotonic() - start)
    assert recording is not None and recording["dropped"] == 0
    deadline = time.monotonic() + 3.0
    while not ve.peer_left() and time.monotonic() < deadline:
        ve.step(time.monotonic() - start)
        time.sleep(0.001)
    assert ve.peer_left(), "the delayed Bye reached the VE"

    # /link carries the emulator's real counters: 0.2 s of 1 kHz packets held in flight.
    from mcap.reader import make_reader

    held, links = [], []
    with open(record, "rb") as f:
        reader = make_reader(f)
        session = {m.name: m.metadata for m in reader.iter_metadata()}["steadyhand.session"]
        for _schema, channel, message in reader.iter_messages(topics=["/link"]):
            links.append(json.loads(message.data))
            held.append(links[-1]["emulator_held"])
    # The handshake's outcome: the session was sealed, and /link counts it.
    assert session["security"] == "authenticated", session
    assert links[-1]["authenticated"] == 1 and links[-1]["handshakes"] >= 1, links[-1]
    assert links[-1]["dropped_unauthenticated"] == 0, links[-1]
    assert len(held) >= 4, held
    # Frames were in flight while the session ran: as many as the loop sent in 0.2 s, which
    # depends on how fast this machine runs it, so only "some" is asserted.
    assert max(held) > 0, f"the emulator held nothing? {held}"
    assert held[-1] == 0, "the final /link record comes after the drain"

    # A finished node refuses to tick, and keeps its final counters.
    with pytest.raises(sh.Error, match="closed"):
        dev.step(now + 1.0)
    assert dev.stats()["steps"] >= 600
    ve.finish(time.monotonic() - start)


def test_a_port_already_taken_or_a_bad_peer_is_an_os_error() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(OSError, match=f"cannot bind UDP 127.0.0.1:{port}"):
            sh.EnvironmentNode(
                "fig4", bind=f"127.0.0.1:{port}", peer="127.0.0.1:9", insecure=True
            )
    with pytest.raises(OSError, match="0.0.0.0:7700"):
        sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="0.0.0.0:7700", insecure=True)
    # Not an address at all is a value error, named.
    with pytest.raises(sh.Error, match="peer `nowhere`"):
        sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="nowhere", insecure=True)
    # UDP without keys and without insecure=True is refused, saying what to give.
    with pytest.raises(sh.Error, match=r"UDP sessions are authenticated: give key \(.* peer_key .* insecure=True for clear text") as refused:
        sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9")
    assert "--" not in str(refused.value), "Python's names, not the command line's flags"


def test_a_half_holds_the_newest_sample_between_arrivals() -> None:
    # A tick without a packet (None) must not be taken as "zero": under MMSP x_mr would jump
    # to −x_s on every such tick.
    env_held, env_repeated = sh.EnvironmentHalf(scenario="fig4"), sh.EnvironmentHalf(scenario="fig4")
    dev_held, dev_repeated = sh.DeviceHalf(scenario="fig4"), sh.DeviceHalf(scenario="fig4")
    for k in range(50):
        arrived = k % 3 == 0  # a slower peer: a packet every third tick
        x = [0.01 * (k // 3)]
        a = env_held.reference(x, [0.1]) if arrived else env_held.reference()
        b = env_repeated.reference(x, [0.1])
        assert a == b, k
        env_held.feedback([1.0])
        env_repeated.feedback([1.0])
        f = [0.5 + 0.1 * (k // 3)]
        c = dev_held.step([0.0], [0.0], f) if arrived else dev_held.step([0.0], [0.0])
        d = dev_repeated.step([0.0], [0.0], f)
        assert c == d, k
    # Before anything arrived, the force is zero.
    assert sh.DeviceHalf(scenario="fig4").step([0.0], [0.0])[0] == [0.0]
