"""Live use from Python: packets, the compensator halves, and a VE in Python against a Rust
device process over UDP on 127.0.0.1 (every wait bounded)."""

from __future__ import annotations

import json
import os
import random
import socket
import struct
import subprocess
import time
from collections import deque
from pathlib import Path

import numpy as np
import pytest

import steadyhand as sh
from conftest import run_session


def test_packets_round_trip_and_damage_is_rejected() -> None:
    frame = sh.encode_packet("device_state", 3, 42, 1_000, 7, x=[0.1, 0.2, 0.3], v=[1.0, 2.0, 3.0])
    p = sh.decode_packet(frame, dof=3)
    assert (p.kind, p.dof, p.sequence, p.sent_ns, p.echo_ns) == ("device_state", 3, 42, 1_000, 7)
    assert p.x == [0.1, 0.2, 0.3] and p.v == [1.0, 2.0, 3.0] and p.f is None
    hello = sh.decode_packet(sh.encode_packet("hello", 1, 1, 5, session_id=99, rate_hz=500.0))
    assert (hello.kind, hello.session_id, hello.rate_hz) == ("hello", 99, 500.0)
    with pytest.raises(sh.DecodeError, match="DOF"):
        sh.decode_packet(frame, dof=1)
    rng = random.Random(3)
    for _ in range(200):
        damaged = bytearray(frame)
        bit = rng.randrange(len(damaged) * 8)
        damaged[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(sh.DecodeError):
            sh.decode_packet(bytes(damaged))
    for cut in range(len(frame)):
        with pytest.raises(sh.DecodeError):
            sh.decode_packet(frame[:cut])
    with pytest.raises(sh.Error, match="finite"):
        sh.encode_packet("environment_force", 1, 1, 1, f=[float("nan")])
    with pytest.raises(sh.Error, match="components"):
        sh.encode_packet("environment_force", 2, 1, 1, f=[1.0])
    with pytest.raises(sh.Error, match="unknown packet kind"):
        sh.encode_packet("telepathy", 1, 1, 1)
    assert issubclass(sh.DecodeError, sh.Error)


def test_a_device_state_carries_an_online_hand_estimate_behind_its_flag() -> None:
    plain = sh.encode_packet("device_state", 1, 1, 1, x=[0.1], v=[0.0])
    assert sh.decode_packet(plain).hand is None and plain[7] == 0
    frame = sh.encode_packet("device_state", 1, 1, 1, x=[0.1], v=[0.0], hand=(750.0, 4.5))
    assert len(frame) == len(plain) + 16 and frame[7] == 1
    assert sh.decode_packet(frame).hand == (750.0, 4.5)
    with pytest.raises(sh.Error, match="negative hand estimate"):
        sh.encode_packet("device_state", 1, 1, 1, x=[0.1], v=[0.0], hand=(-1.0, 0.0))
    forged = bytearray(frame)
    forged[36 + 24 : 36 + 32] = struct.pack("<d", -5.0)
    forged[-4:] = struct.pack("<I", _crc32c(bytes(forged[:-4])))
    with pytest.raises(sh.DecodeError, match="negative hand estimate in payload word 3"):
        sh.decode_packet(bytes(forged))


def _crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), bitwise: the wire format's trailer."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0x82F63B78 if crc & 1 else 0)
    return crc ^ 0xFFFFFFFF


def test_halves_driven_from_python_reproduce_the_simulator() -> None:
    """The MMSP halves and the VE, stepped by a Python loop with its own delay lines, give the
    simulator's x_mr and F_e: the same compensator code, whoever owns the loop."""
    s = sh.Scenario.preset("fig4")
    s.duration = 6.0
    trace = sh.simulate(s)
    dt, d1, d2 = s.dt, sh.delay_steps(1.0, s.dt), sh.delay_steps(0.5, s.dt)
    model = dict(mass=s.model.mass, friction=s.model.friction, dt=dt)
    dev, env = sh.DeviceHalf("mmsp", **model), sh.EnvironmentHalf("mmsp", **model)
    ve = sh.VirtualEnvironment(s)
    m, b = s.device.mass, s.device.friction
    a, e = b / m, np.exp(-b / m * dt)  # the plant: exact ZOH like the core's (B > 0 here)
    x, v = 0.0, 0.0
    forward: deque[tuple[list[float], list[float]]] = deque()
    backward: deque[list[float]] = deque()
    f_recv: list[float] | None = None
    x_mr_out, f_e_out = [], []
    for k in range(trace.t.size):
        if len(backward) > d2:
            f_recv = backward.popleft()
        feedback, x_h, v_h, _ = dev.step([x], [v], f_recv)
        forward.append((x_h, v_h))
        sample = forward.popleft() if len(forward) > d1 else None
        x_mr, v_mr = env.reference(*sample) if sample else env.reference()
        f_e = ve.step(x_mr, v_mr)
        f, _ = env.feedback(f_e)
        backward.append(f)
        u = trace.f_h[k] - feedback[0]
        x, v = x + (1 - e) / a * v + (dt - (1 - e) / a) / b * u, e * v + (1 - e) / b * u
        x_mr_out.append(x_mr[0])
        f_e_out.append(f_e[0])
    np.testing.assert_allclose(x_mr_out, trace.x_mr, atol=1e-9, rtol=0)
    np.testing.assert_allclose(f_e_out, trace.f_e, atol=1e-6, rtol=0)
    assert max(abs(f) for f in f_e_out) > 1.0, "the run includes a wall contact"


def test_every_compensator_runs_as_bare_halves_from_a_scenario() -> None:
    s = sh.Scenario.preset("fig4")
    for name in sh.compensators():
        dev = sh.DeviceHalf(name, scenario=s)
        env = sh.EnvironmentHalf(name, scenario=s)
        feedback, x_h, v_h, energy = dev.step([0.01], [0.1], [0.5], 0.0)
        x_mr, v_mr = env.reference(x_h, v_h, energy)
        f, e = env.feedback([0.5])
        assert all(np.isfinite(feedback + x_h + v_h + x_mr + v_mr + f)), name
    with pytest.raises(sh.Error, match="mass= and friction="):
        sh.DeviceHalf("mmsp")


def test_baselines_table_survives_python() -> None:
    s = sh.Scenario.preset("fig4")
    text = s.to_toml() + "\n[baselines.smith]\ndelay_estimate = 1.25\n"
    again = sh.Scenario.from_toml(text)
    assert again.baselines is not None and again.baselines.smith.delay_estimate == 1.25
    assert "delay_estimate = 1.25" in again.to_toml()


def test_half_and_ve_inputs_are_validated() -> None:
    with pytest.raises(sh.Error, match="mass"):
        sh.DeviceHalf("mmsp", mass=-1.0, friction=3.0)
    with pytest.raises(sh.Error, match="unknown compensator"):
        sh.EnvironmentHalf("magic", mass=0.2, friction=3.0)
    half = sh.EnvironmentHalf("mmsp", mass=0.2, friction=3.0, dof=3)
    with pytest.raises(sh.Error, match="components"):
        half.reference([0.0], [0.0])
    with pytest.raises(sh.Error, match="finite"):
        half.feedback([0.0, float("inf"), 0.0])


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _device(
    bin_path: Path, ve_port: int, dev_port: int, seconds: float, security: list[str]
) -> subprocess.Popen[str]:
    """``steadyhand device`` against a VE on ``ve_port``; ``security`` is ``["--insecure"]``
    or its ``--key``/``--peer-key`` options."""
    args = [
        str(bin_path), "device", "--bind", f"127.0.0.1:{dev_port}", "--peer",
        f"127.0.0.1:{ve_port}", "--scenario", "fig4", "--delay", "0.05",
        "--duration", str(seconds), "--json", *security,
    ]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _report(proc: subprocess.Popen[str]) -> dict[str, object]:
    out, err = proc.communicate(timeout=40)
    assert proc.returncode == 0, err
    report: dict[str, object] = json.loads(out)
    return report


EXAMPLE_VE = Path(__file__).resolve().parents[2] / "examples" / "python_ve.py"


def test_the_python_ve_example_serves_a_rust_device_over_udp_and_stays_bounded(
    steadyhand_bin: Path,
) -> None:
    """examples/python_ve.py, run as a user runs it, against a real `steadyhand device`."""
    import sys

    ve_port, dev_port = _free_port(), _free_port()
    ve = subprocess.Popen(
        [sys.executable, str(EXAMPLE_VE), "--bind", f"127.0.0.1:{ve_port}",
         "--device", f"127.0.0.1:{dev_port}", "--timeout", "20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    # A VE made of raw datagrams speaks no Noise: the device runs in clear text for it.
    proc = _device(steadyhand_bin, ve_port, dev_port, 4.0, ["--insecure"])
    try:
        report = _report(proc)
    finally:
        out, err = ve.communicate(timeout=40)
    assert ve.returncode == 0, err
    served = json.loads(out)
    assert served["joined"] and served["said_bye"], served
    assert report["bounded"] is True, report
    assert served["contact_ticks"] > 200, "the Python VE's probe really pressed the wall"
    assert 0.5 < served["peak_f_e"] < 20.0, served
    assert isinstance(report["peak_f_e_recv"], float) and report["peak_f_e_recv"] > 0.5
    assert served["foreign"] == 0 and served["undecodable"] == 0


def test_rust_environment_node_from_python_against_a_rust_device(
    steadyhand_bin: Path, tmp_path: Path
) -> None:
    ve_port, dev_port = _free_port(), _free_port()
    record = tmp_path / "ve.mcap"
    ve_public = sh.keygen(tmp_path / "ve")
    device_public = sh.keygen(tmp_path / "device")
    node = sh.EnvironmentNode(
        "fig4", bind=f"127.0.0.1:{ve_port}", peer=f"127.0.0.1:{dev_port}", delay=0.05,
        record=record, key=tmp_path / "ve", peer_key=device_public,
    )
    keys = ["--key", str(tmp_path / "device"), "--peer-key", ve_public]
    proc = _device(steadyhand_bin, ve_port, dev_port, 3.0, keys)
    start = time.monotonic()
    next_tick, peak = start, 0.0
    try:
        while not node.peer_left() and time.monotonic() - start < 20.0:
            now = time.monotonic()
            if now < next_tick:
                time.sleep(max(0.0, next_tick - now - 0.0002))
                continue
            next_tick += 0.001
            tick = node.step(now - start)
            if tick["active"]:
                peak = max(peak, abs(tick["f_e"][0]))
        recording = node.finish(time.monotonic() - start)
    finally:
        report = _report(proc)
    stats = node.stats()
    # The recording, read by the independent `mcap` package: every active tick on /ve, the
    # packets received on /packets/rx, loop timing on /loop.
    assert recording is not None and recording["dropped"] == 0, recording
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    peak_recorded = 0.0
    with open(record, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/forces":
                f_e = json.loads(message.data).get("f_e")
                if f_e:
                    peak_recorded = max(peak_recorded, abs(f_e[0]))
    assert counts.get("/ve", 0) == stats["active_steps"], counts
    assert counts.get("/packets/rx", 0) >= stats["states_received"] and counts.get("/loop", 0) > 1000
    assert peak_recorded == pytest.approx(peak, abs=1e-12)
    assert node.peer_left()
    assert report["bounded"] is True, report
    assert stats["states_received"] > 1000 and stats["peer_joins"] == 1, stats
    assert 0.5 < peak < 20.0 and stats["all_finite"] is True
    assert steadyhand_bin.is_file() and os.access(steadyhand_bin, os.X_OK), (
        f"the device ran from {steadyhand_bin}, which must be an executable file ($STEADYHAND_BIN)"
    )


def _keygen(bin_path: Path, out: Path) -> Path:
    subprocess.run([str(bin_path), "keygen", "--out", str(out)], check=True, capture_output=True)
    return out


def test_python_nodes_with_keys_talk_sealed_and_refuse_a_key_they_do_not_know(
    steadyhand_bin: Path, tmp_path: Path
) -> None:
    ve_key = _keygen(steadyhand_bin, tmp_path / "ve")
    dev_key = _keygen(steadyhand_bin, tmp_path / "device")
    stranger = _keygen(steadyhand_bin, tmp_path / "stranger")
    ve_port, dev_port = _free_port(), _free_port()
    ve = sh.EnvironmentNode(
        "fig4", bind=f"127.0.0.1:{ve_port}", peer=f"127.0.0.1:{dev_port}", delay=0.0,
        key=ve_key, peer_key=[tmp_path / "device.pub"],
    )
    device = sh.DeviceNode(
        "fig4", bind=f"127.0.0.1:{dev_port}", peer=f"127.0.0.1:{ve_port}", delay=0.0,
        key=dev_key, peer_key=tmp_path / "ve.pub",
    )
    for k in range(2000):
        now = k * 0.001
        if k < 1000:
            device.handshake(now)
        else:
            device.step(now)
        ve.step(now)
        time.sleep(0.0002)
    assert ve.stats()["states_received"] > 500, ve.stats()
    device.finish(2.0)
    ve.finish(2.0)
    # Both say how their datagrams were protected, and count the handshake.
    for stats in (device.stats(), ve.stats()):
        assert stats["security"] == "authenticated", stats
        assert stats["handshakes"] >= 1 and stats["dropped_unauthenticated"] == 0, stats
        assert stats["peers_refused"] == 0 and stats["peers_unreadable"] == 0, stats

    # A device whose key the VE does not know: the handshake itself fails, with the reason.
    ve_port, dev_port = _free_port(), _free_port()
    ve = sh.EnvironmentNode(
        "fig4", bind=f"127.0.0.1:{ve_port}", peer=f"127.0.0.1:{dev_port}",
        key=ve_key, peer_key=tmp_path / "device.pub",
    )
    intruder = sh.DeviceNode(
        "fig4", bind=f"127.0.0.1:{dev_port}", peer=f"127.0.0.1:{ve_port}",
        key=stranger, peer_key=tmp_path / "ve.pub",
    )
    with pytest.raises(OSError, match="handshake failed: peer key not authorised"):
        for k in range(2000):
            intruder.handshake(k * 0.001)
            ve.step(k * 0.001)
            time.sleep(0.0002)
    assert ve.stats()["peer_joins"] == 0
    assert ve.stats()["peers_refused"] >= 1, ve.stats()
    with pytest.raises(sh.Error, match="key needs peer_key"):
        sh.DeviceNode("fig4", bind="127.0.0.1:9", peer="127.0.0.1:8", key=dev_key)


def _psk(path: Path, byte: int) -> Path:
    path.write_text(f"{byte:02x}" * 32 + "\n")
    path.chmod(0o600)
    return path


def test_python_nodes_with_a_pre_shared_key_talk_and_another_one_is_unreadable(
    steadyhand_bin: Path, tmp_path: Path
) -> None:
    ve_key = _keygen(steadyhand_bin, tmp_path / "ve")
    dev_key = _keygen(steadyhand_bin, tmp_path / "device")
    psk_a, psk_b = _psk(tmp_path / "a.psk", 0xA5), _psk(tmp_path / "b.psk", 0x5A)

    def pair(dev_psk: Path, ve_psk: Path) -> tuple[sh.DeviceNode, sh.EnvironmentNode]:
        ve_port, dev_port = _free_port(), _free_port()
        ve = sh.EnvironmentNode(
            "fig4", bind=f"127.0.0.1:{ve_port}", peer=f"127.0.0.1:{dev_port}", delay=0.0,
            key=ve_key, peer_key=tmp_path / "device.pub", psk=ve_psk,
        )
        device = sh.DeviceNode(
            "fig4", bind=f"127.0.0.1:{dev_port}", peer=f"127.0.0.1:{ve_port}", delay=0.0,
            key=dev_key, peer_key=tmp_path / "ve.pub", psk=dev_psk,
        )
        return device, ve

    device, ve = pair(psk_a, psk_a)
    now = run_session(device, ve, 500, time.monotonic())
    assert ve.stats()["states_received"] > 250 and ve.stats()["handshakes"] >= 1, ve.stats()
    device.finish(now)
    ve.finish(now)

    device, ve = pair(psk_b, psk_a)
    # (The reason names no command-line flag: the transport's errors are everyone's.)
    with pytest.raises(OSError, match="could not read our handshake .does it hold another public key for us, or another pre-shared key") as refused:
        for k in range(2000):
            device.handshake(k * 0.001)
            ve.step(k * 0.001)
            time.sleep(0.0002)
    assert "--" not in str(refused.value), refused.value
    assert ve.stats()["peers_unreadable"] >= 1 and ve.stats()["handshakes"] == 0, ve.stats()
    # The refused handshake did not move the device's time on: it still finishes at the time
    # of the last call that went through, as a `with` block's exit does.
    device.close()
    ve.close()
    assert device.closed and ve.closed

    psk_b.chmod(0o644)
    with pytest.raises(sh.Error, match="refusing to read pre-shared key .* mode 0644"):
        pair(psk_b, psk_a)


def test_keygen_writes_a_private_key_only_its_owner_reads_and_never_overwrites(
    tmp_path: Path,
) -> None:
    import stat

    public = sh.keygen(tmp_path / "glove")
    assert len(public) == 64 and (tmp_path / "glove.pub").read_text().strip() == public
    assert stat.S_IMODE(os.stat(tmp_path / "glove").st_mode) == 0o600
    with pytest.raises(OSError, match="exists; remove it first"):
        sh.keygen(tmp_path / "glove")


def _bindable(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def test_closing_a_node_delivers_its_bye_through_the_delay_releases_its_port_and_ends_it() -> None:
    ve_port, dev_port = _free_port(), _free_port()
    # 0.2 s of emulated delay on the device's side: its Bye is still in the emulator when
    # `close()` is called, and nothing steps the device afterwards.
    with sh.EnvironmentNode(
        "fig4", bind=f"127.0.0.1:{ve_port}", peer=f"127.0.0.1:{dev_port}", delay=0.0,
        insecure=True,
    ) as ve:
        with sh.DeviceNode(
            "fig4", bind=f"127.0.0.1:{dev_port}", peer=f"127.0.0.1:{ve_port}", delay=0.2,
            insecure=True,
        ) as device:
            start = time.monotonic()
            now = run_session(device, ve, 300, start)
            assert ve.stats()["states_received"] > 0 and not ve.peer_left()
            assert not _bindable(dev_port), "the device holds its port while open"
        # Leaving the block closed the device: Bye delivered (the VE, stepping only now,
        # reads it from its socket), port released, every later use refused.
        assert device.closed and _bindable(dev_port)
        with pytest.raises(sh.Error, match=r"^the node is closed: finish\(\) or close\(\) ended"):
            device.step(now + 1.0)
        assert device.close() is None, "closing twice is harmless"
        assert device.stats()["steps"] >= 300, "the final counters stay readable"
        deadline = time.monotonic() + 2.0
        while not ve.peer_left() and time.monotonic() < deadline:
            ve.step(time.monotonic() - start)
            time.sleep(0.001)
        assert ve.peer_left(), "the device's Bye reached the VE"
    assert ve.closed and _bindable(ve_port)
    with pytest.raises(sh.Error, match=r"^the node is closed"):
        ve.step(100.0)


def test_run_paced_calls_back_on_the_schedule_until_told_to_stop() -> None:
    seen: list[float] = []

    def tick(now: float) -> bool:
        seen.append(now)
        return len(seen) < 200

    timing = sh.run_paced(tick, 1000.0)
    assert isinstance(timing, sh.LoopSummary) and timing.ticks == 200 and timing.rate_hz == 1000.0
    # `now` is the tick's scheduled time: k periods after the start, whatever the jitter.
    np.testing.assert_allclose(np.diff(seen), 1e-3, rtol=0, atol=1e-9)
    assert 0.0 <= timing.period_error_p50_us <= timing.period_error_max_us
    # A callback without a return value runs until the duration ends.
    ticks = []
    sh.run_paced(ticks.append, 500.0, duration=0.1)
    assert 45 <= len(ticks) <= 50 and ticks[-1] < 0.1
    with pytest.raises(ZeroDivisionError):
        sh.run_paced(lambda now: 1 / 0)
    with pytest.raises(sh.Error, match=r"^rate: must be in \[1, 1000000\] Hz \(got 0\)$"):
        sh.run_paced(lambda now: False, 0.0)
    with pytest.raises(sh.Error, match=r"^duration must be positive \(got 0 s\)$"):
        sh.run_paced(lambda now: True, 1000.0, duration=0.0)
    with pytest.raises(TypeError, match="callback must be callable"):
        sh.run_paced(3)  # type: ignore[arg-type]


def test_nodes_take_the_command_lines_emulator_options(tmp_path: Path) -> None:
    ve_port, dev_port = _free_port(), _free_port()
    record = tmp_path / "device.mcap"
    # Everything the device sends is lost, its Hellos and states too: the VE (whose own
    # Hellos do arrive) never hears of it.
    with sh.EnvironmentNode(
        "fig4", bind=f"127.0.0.1:{ve_port}", peer=f"127.0.0.1:{dev_port}", delay=0.0,
        insecure=True,
    ) as ve, sh.DeviceNode(
        "fig4", bind=f"127.0.0.1:{dev_port}", peer=f"127.0.0.1:{ve_port}", insecure=True,
        profile="fig5-tau1", jitter=0.01, loss=1.0, seed=7, record=record,
    ) as device:
        connected = False
        for k in range(300):
            now = k * 1e-3
            connected = connected or device.handshake(now)
            if connected:
                device.step(now)
            ve.step(now)
            time.sleep(0.0005)
        assert connected and device.stats()["steps"] > 0
        stats = ve.stats()
        assert stats["peer_joins"] == 0 and stats["states_received"] == 0, stats
    session = sh.read_recording(record).session
    assert json.loads(session["outgoing_delay"]) == sh.Scenario.preset("fig5-tau1").delays.tau1.to_dict()
    assert (session["loss"], session["jitter"], session["seed"]) == ("1", "0.01", "7")
    with pytest.raises(sh.Error, match=r"^give delay or profile, not both$"):
        sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, delay=0.1, profile="fig4")
    with pytest.raises(sh.Error, match=r"loss\.p must be a probability in \[0, 1\] \(got 1\.5\)"):
        sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, loss=1.5)
    with pytest.raises(sh.Error, match=r"jitter\.high is invalid \(got 11\)"):
        sh.EnvironmentNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, jitter=11.0)


def test_a_node_pins_its_thread_and_refuses_what_the_system_cannot_do() -> None:
    import threading

    result: dict[str, object] = {}

    def pinned() -> None:
        # Pinning needs no privilege: the constructing thread then runs on CPU 0 only.
        node = sh.EnvironmentNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, cpu=0)
        result["mode"] = node.realtime
        result["cpus"] = os.sched_getaffinity(0)
        node.close()

    thread = threading.Thread(target=pinned)
    thread.start()
    thread.join(timeout=30)
    assert result == {"mode": "normal, CPU 0", "cpus": {0}}
    assert sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True).realtime == "normal"
    with pytest.raises(OSError, match="cannot pin the loop to CPU 100000: no such CPU"):
        sh.DeviceNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, cpu=100_000)
    with pytest.raises(sh.Error, match="realtime must be a SCHED_FIFO priority in 1..=99"):
        sh.EnvironmentNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, realtime=100)
    with pytest.raises(sh.Error, match="cpu must be a CPU number"):
        sh.EnvironmentNode("fig4", bind="127.0.0.1:0", peer="127.0.0.1:9", insecure=True, cpu=-1)


def _zenoh_endpoint() -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def test_python_nodes_over_zenoh_talk_sealed_and_refuse_settings_that_cannot_work(
    steadyhand_bin: Path, tmp_path: Path
) -> None:
    ve_key = _keygen(steadyhand_bin, tmp_path / "ve")
    dev_key = _keygen(steadyhand_bin, tmp_path / "device")
    endpoint = _zenoh_endpoint()
    with sh.EnvironmentNode(
        "fig4", transport="zenoh", zenoh_listen=[endpoint], zenoh_scene="pytest", delay=0.0,
        key=ve_key, peer_key=tmp_path / "device.pub",
    ) as ve, sh.DeviceNode(
        "fig4", transport="zenoh", zenoh_connect=[endpoint], zenoh_scene="pytest", delay=0.0,
        key=dev_key, peer_key=tmp_path / "ve.pub",
    ) as device:
        run_session(device, ve, 1500, time.monotonic())
        stats = ve.stats()
        assert stats["security"] == "authenticated" and stats["handshakes"] >= 1, stats
        assert stats["states_received"] > 500, stats
        assert device.stats()["forces_received"] > 500, device.stats()
    # A client VE has nowhere to connect to (it would listen on the default endpoint);
    # a client device with no router there fails at once and says so.
    with pytest.raises(ValueError, match="client mode needs an endpoint to connect to"):
        sh.EnvironmentNode("fig4", transport="zenoh", insecure=True, zenoh_mode="client")
    with pytest.raises(OSError, match="Unable to connect to any of"):
        sh.DeviceNode(
            "fig4", transport="zenoh", insecure=True, zenoh_mode="client",
            zenoh_connect=[_zenoh_endpoint()],
        )
    for bad, message in [
        ({"zenoh_mode": "router"}, "unknown mode `router`"),
        ({"zenoh_connect": ["127.0.0.1:7447"]}, "bad endpoint `127.0.0.1:7447`"),
    ]:
        with pytest.raises(ValueError, match=message):
            sh.DeviceNode("fig4", transport="zenoh", insecure=True, **bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="bad user name `a/b`"):
        sh.DeviceNode("fig4", transport="zenoh", insecure=True, zenoh_user="a/b")


def test_python_nodes_default_to_what_the_command_line_does_with_the_same_scenario(
    tmp_path: Path,
) -> None:
    """Without delay= or profile=, a node delays what it sends as its scenario says (fig4:
    τ1 = 1 s on the device, τ2 = 0.5 s on the VE), as `device`/`serve --scenario fig4` do;
    and over UDP they bind and talk to the command line's default addresses unless told."""
    ve_port, dev_port = _free_port(), _free_port()
    device_record, ve_record = tmp_path / "device.mcap", tmp_path / "ve.mcap"
    with sh.EnvironmentNode(
        "fig4", bind=f"127.0.0.1:{ve_port}", peer=f"127.0.0.1:{dev_port}", insecure=True,
        record=ve_record,
    ) as ve, sh.DeviceNode(
        "fig4", bind=f"127.0.0.1:{dev_port}", peer=f"127.0.0.1:{ve_port}", insecure=True,
        record=device_record,
    ) as device:
        start = time.monotonic()
        run_session(device, ve, 2600, start)
    fig4 = sh.Scenario.preset("fig4")
    for record, tau in ((device_record, fig4.delays.tau1), (ve_record, fig4.delays.tau2)):
        session = sh.read_recording(record).session
        assert json.loads(session["outgoing_delay"]) == tau.to_dict(), session
    # The round trip the device measured is at least those delays' (1.5 s).
    from mcap.reader import make_reader

    rtts = []
    with open(device_record, "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=["/link"]):
            p50 = json.loads(message.data).get("rtt_p50_ms")
            if p50 is not None:
                rtts.append(p50)
    assert rtts and rtts[-1] >= 1500.0, rtts
    # The command line's default addresses (the VE's 7700, the device's 7701), not none.
    node = sh.DeviceNode("fig4", insecure=True)
    try:
        assert not _bindable(7701), "the device binds 127.0.0.1:7701 by default"
    finally:
        node.close()
