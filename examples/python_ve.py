"""A virtual environment written in Python, answering a Rust ``steadyhand device`` over UDP.

It is the MMSP's VE side built from the package's blocks: the VE half (eq. 5, x_mr = x_h(t − τ1)
− x_s, with the model M̂, B̂ driven by the VE's own force F_e), the scenario's VE (coupling,
probe, walls) and the wire format. The session handshake is the part one forgets: the device
sends Hello until the VE answers with its own Hello; only then does it send its state.

Run a device against it (clear text: a raw-socket VE speaks no Noise)::

    python examples/python_ve.py --bind 127.0.0.1:7700 --device 127.0.0.1:7701 &
    steadyhand device --scenario fig4 --bind 127.0.0.1:7701 --peer 127.0.0.1:7700 --insecure --duration 5

It prints one JSON line when the device says Bye: ticks, contact ticks, peak F_e, the
datagrams it ignored. ``python/tests/test_live.py`` runs it against the real device.
"""

from __future__ import annotations

import argparse
import json
import socket
import time
from typing import Any

import steadyhand as sh

TICK = 0.001
"""The VE's period (s): 1 kHz, the scenario's dt."""


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host, int(port)


def run(
    bind: tuple[str, int],
    device: tuple[str, int],
    scenario: str = "fig4",
    timeout: float = 30.0,
    session_id: int = 4242,
) -> dict[str, Any]:
    """Serves ``device`` from ``bind`` until it says Bye (or ``timeout`` seconds pass); returns
    what happened."""
    s = sh.Scenario.preset(scenario)
    half = sh.EnvironmentHalf("mmsp", mass=s.model.mass, friction=s.model.friction, dt=s.dt)
    ve = sh.VirtualEnvironment(s)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(bind)
    sock.setblocking(False)
    seq = 0
    newest: sh.Packet | None = None
    joined = said_bye = False
    ticks = contact_ticks = foreign = undecodable = 0
    peak = 0.0
    start = time.monotonic()
    next_tick = start
    try:
        while not said_bye and time.monotonic() - start < timeout:
            now = time.monotonic()
            if now < next_tick:
                time.sleep(max(0.0, next_tick - now - 0.0002))
                continue
            next_tick += TICK
            now_ns = int((now - start) * 1e9) + 1
            while True:
                try:
                    data, addr = sock.recvfrom(512)
                except BlockingIOError:
                    break
                if addr != device:
                    foreign += 1
                    continue
                try:
                    p = sh.decode_packet(data, dof=s.dof)
                except sh.DecodeError:
                    undecodable += 1
                    continue
                if p.kind == "hello":
                    # The handshake: answer each Hello with ours (the answer may be lost, so
                    # answer every one); the device starts sending its state once it has it.
                    joined = True
                    seq += 1
                    hello = sh.encode_packet("hello", s.dof, seq, now_ns, session_id=session_id)
                    sock.sendto(hello, device)
                elif p.kind == "bye":
                    said_bye = True
                elif p.kind == "device_state" and (newest is None or p.sequence > newest.sequence):
                    newest = p  # newest wins: a late, older state is dropped
            if newest is None or said_bye:
                continue
            x_mr, v_mr = half.reference(newest.x, newest.v)  # eq. 5
            f_e = ve.step(x_mr, v_mr)
            f, energy = half.feedback(f_e)  # F_e back, and into the local model (eq. 6)
            seq += 1
            sock.sendto(
                sh.encode_packet(
                    "environment_force", s.dof, seq, now_ns, newest.sent_ns, f=f, energy=energy
                ),
                device,
            )
            ticks += 1
            peak = max(peak, max(abs(x) for x in f_e))
            contact_ticks += ve.penetration > 0.0
    finally:
        sock.close()
    return {
        "joined": joined,
        "said_bye": said_bye,
        "ticks": ticks,
        "contact_ticks": contact_ticks,
        "peak_f_e": peak,
        "foreign": foreign,
        "undecodable": undecodable,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bind", type=_address, default=("127.0.0.1", 7700))
    parser.add_argument("--device", type=_address, default=("127.0.0.1", 7701))
    parser.add_argument("--scenario", default="fig4")
    parser.add_argument("--timeout", type=float, default=30.0)
    args = parser.parse_args()
    print(json.dumps(run(args.bind, args.device, args.scenario, args.timeout)))


if __name__ == "__main__":
    main()
