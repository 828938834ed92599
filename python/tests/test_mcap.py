"""MCAP recordings: ``simulate(..., record=path)`` read back by the independent ``mcap``
package (every message validated against its channel's JSON schema with ``jsonschema``) and by
``steadyhand.read_mcap``, both reproducing the simulated trace exactly."""

from __future__ import annotations

import json
import struct
import subprocess
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

import steadyhand as sh

# Trace column -> (topic, JSON field) as the recording documents them.
FIELDS = {
    "t": ("/device", "t"),
    "x_m": ("/device", "x_m"),
    "v_m": ("/device", "v_m"),
    "x_h": ("/device", "x_h"),
    "v_h": ("/device", "v_h"),
    "x_mr": ("/ve", "x_mr"),
    "v_mr": ("/ve", "v_mr"),
    "x_e": ("/ve", "x_e"),
    "v_e": ("/ve", "v_e"),
    "f_h": ("/forces", "f_h"),
    "f_e": ("/forces", "f_e"),
    "f_e_recv": ("/forces", "f_e_recv"),
    "tau1": ("/delays", "tau1"),
    "tau2": ("/delays", "tau2"),
}


def _three_dof() -> sh.Scenario:
    s = sh.Scenario.preset("fig4-3dof")
    s.duration = 2.0
    return s


def _scenarios() -> list[tuple[sh.Scenario, str]]:
    fig5 = sh.Scenario.preset("fig5-both")
    fig5.duration = 3.0
    fig6 = sh.Scenario.preset("fig6")
    fig6.duration = 2.0
    return [(fig5, "mmsp"), (fig6, "none"), (_three_dof(), "mmsp")]


def _read_independently(path: Path) -> tuple[dict[str, list[tuple[int, dict]]], dict, dict]:
    """Messages per topic as (log_time, decoded JSON), validated against their schema; the
    schemas; and the metadata records, all with the mcap package alone."""
    messages: dict[str, list[tuple[int, dict]]] = {}
    schemas: dict[str, dict] = {}
    validators: dict[str, jsonschema.Draft202012Validator] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding != "json":
                continue
            assert schema is not None and schema.encoding == "jsonschema"
            if channel.topic not in schemas:
                parsed = json.loads(schema.data)
                assert parsed["type"] == "object" and "$ref" not in schema.data.decode()
                jsonschema.Draft202012Validator.check_schema(parsed)
                schemas[channel.topic] = parsed
                validators[channel.topic] = jsonschema.Draft202012Validator(parsed)
            value = json.loads(message.data)
            validators[channel.topic].validate(value)
            messages.setdefault(channel.topic, []).append((message.log_time, value))
    return messages, schemas, metadata


@pytest.mark.parametrize("case", range(3))
def test_a_recorded_simulation_reads_back_exactly_with_the_mcap_package(tmp_path: Path, case: int) -> None:
    scenario, compensator = _scenarios()[case]
    path = tmp_path / "run.mcap"
    trace = sh.simulate(scenario, compensator, record=path)
    messages, _, metadata = _read_independently(path)

    steps = trace.steps
    for topic in ("/device", "/ve", "/forces", "/delays"):
        assert len(messages[topic]) == steps, topic
        # log_time is the simulation time in ns.
        times = [t for t, _ in messages[topic]]
        assert times == [round(k * scenario.dt * 1e9) for k in range(steps)]
    for column, (topic, field) in FIELDS.items():
        values = np.array([m[field] for _, m in messages[topic]], dtype=np.float64)
        expected = trace.column(column)
        if trace.dof == 1 and expected.ndim == 1 and values.ndim == 2:
            values = values[:, 0]
        # Exactly: Python's float parsing of the shortest-repr JSON numbers is exact.
        assert np.array_equal(values, expected), column

    session = metadata["steadyhand.session"]
    assert session["role"] == "sim"
    assert session["compensator"] == compensator
    assert int(session["dof"]) == trace.dof
    assert float(session["dt"]) == scenario.dt
    assert sh.Scenario.from_toml(session["scenario"]).to_dict() == scenario.to_dict()
    assert metadata["steadyhand.recorder"]["dropped"] == "0"


def test_read_mcap_returns_the_arrays_simulate_returned(tmp_path: Path) -> None:
    for i, (scenario, compensator) in enumerate(_scenarios()):
        path = tmp_path / f"run{i}.mcap"
        trace = sh.simulate(scenario, compensator, record=path)
        back = sh.read_mcap(path)
        assert back.dof == trace.dof and back.dt == trace.dt
        assert back.compensator == compensator
        assert back.scenario.to_dict() == scenario.to_dict()
        for name in sh.COLUMNS:
            a, b = back.column(name), trace.column(name)
            assert a.shape == b.shape and np.array_equal(a, b), name
        assert back.metrics == trace.metrics


def test_every_schema_lets_foxglove_plot_its_numbers(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    s = sh.Scenario.preset("fig4")
    s.duration = 0.5
    sh.simulate(s, record=path)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic: c for c in summary.channels.values()}
    for topic in ("/device", "/ve", "/forces", "/delays", "/loop", "/link", "/watchdog", "/recorder"):
        channel = topics[topic]
        schema = summary.schemas[channel.schema_id]
        parsed = json.loads(schema.data)
        assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
        assert parsed["type"] == "object" and "$ref" not in schema.data.decode()
        for name, prop in parsed["properties"].items():
            assert prop["type"] in ("number", "integer", "string", "array"), (topic, name)
            if prop["type"] == "array":
                assert prop["items"] == {"type": "number"}
    # The raw packet channels document their layout in their schema.
    wire = summary.schemas[topics["/packets/tx"].schema_id]
    assert wire.encoding == "steadyhand-wire" and b"CRC-32C" in wire.data
    assert topics["/packets/rx"].metadata["direction"] == "rx"


def test_a_live_demo_recording_validates_and_its_frames_decode_by_the_documented_layout(
    tmp_path: Path, steadyhand_bin: Path
) -> None:
    path = tmp_path / "demo.mcap"
    subprocess.run(
        [str(steadyhand_bin), "demo", "--duration", "1.5", "--delay", "0.02", "--json", "--record", str(path)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    for file, role in ((path, "device"), (tmp_path / "demo.ve.mcap", "ve")):
        messages, _, metadata = _read_independently(file)  # validates every JSON message
        assert metadata["steadyhand.session"]["role"] == role
        assert metadata["steadyhand.session"]["log_time"] == "monotonic"
        assert len(messages["/loop"]) > 1000
        assert "/link" in messages
        kinds = set()
        with open(file, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(topics=["/packets/tx"]):
                frame = message.data
                magic, version, kind, dof, flags = struct.unpack_from("<4sBBBB", frame)
                (n,) = struct.unpack_from("<H", frame, 32)
                assert (magic, version, dof, flags) == (b"SHND", 2, 1, 0)
                assert len(frame) == 36 + n + 4
                if kind == 1:  # Hello: session id, rate, seat (user, users), 4 zero bytes
                    assert n == 24
                    user, users, pad = struct.unpack_from("<HHI", frame, 36 + 16)
                    assert pad == 0
                    # The device asks for any user; the single-user VE gives it user 0 of 1.
                    assert (user, users) == ((0xFFFF, 0) if role == "device" else (0, 1))
                kinds.add(kind)
        # Hello and Bye, and the state this node sends: DeviceState (4) or EnvironmentForce (5).
        assert {1, 2, 4 if role == "device" else 5} <= kinds
    device, _, _ = _read_independently(path)
    forces = [m for _, m in device["/forces"]]
    assert all(set(m) == {"t", "f_h", "f_e_recv", "force", "gain"} for m in forces)
    assert all(m["tau1"] == 0.02 for _, m in device["/delays"])

    # The same live recordings through steadyhand's own reader: per-topic arrays that hold
    # exactly what the independent reader decoded.
    for file, role, state in ((path, "device", "/device"), (tmp_path / "demo.ve.mcap", "ve", "/ve")):
        rec = sh.read_mcap(file)
        assert isinstance(rec, sh.Recording) and rec.role == role and rec.complete, rec
        assert rec.dropped == 0 and rec.session["security"] == "authenticated"
        independent, _, _ = _read_independently(file)
        for topic in (state, "/forces", "/loop", "/link"):
            got = rec.topic(topic)
            rows = independent[topic]
            assert got.rows == len(rows) and got.log_time.tolist() == [t for t, _ in rows], topic
            for name, value in rows[-1][1].items():
                if isinstance(value, list):  # a vector field: one (rows, dof) array
                    assert got[name].shape == (len(rows), 1), (topic, name)
                    assert got[name][-1].tolist() == value, (topic, name)
                elif isinstance(value, (int, float)):
                    assert got[name][-1] == value, (topic, name)
        # The loop timing and the link counters as arrays, one row per tick / report.
        assert rec.loop.rows > 1000 and np.isfinite(rec.loop["period_error_us"]).all()
        assert np.all(np.diff(rec.link["packets_sent"]) >= 0), "counters only grow"
        assert rec.link["authenticated"][-1] == 1
        frames = rec.frames("/packets/tx")
        assert len(frames) == len(rec.frame_times("/packets/tx")) > 1000
        kinds = {p.kind for p in rec.packets("/packets/tx")}
        assert {"hello", "bye"} <= kinds
        with pytest.raises(KeyError, match=r"has no messages on /nowhere \(topics: "):
            rec.topic("/nowhere")
    # A simulation's recording still reads back as its trace, a shared one as topics.
    shared = tmp_path / "shared.mcap"
    s = sh.Scenario.preset("shared-walls")
    s.duration = 0.2
    sh.simulate(s, record=shared)
    rec = sh.read_mcap(shared)
    assert isinstance(rec, sh.Recording) and rec.role == "sim"
    assert rec.topic("/users/1/device")["x_m"].shape == (200, 1)


def test_read_mcap_errors_are_typed(tmp_path: Path) -> None:
    with pytest.raises(OSError):
        sh.read_mcap(tmp_path / "missing.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    with pytest.raises(sh.Error):
        sh.read_mcap(junk)
    with pytest.raises(OSError):
        sh.simulate("fig4", record=tmp_path / "no-such-dir" / "x.mcap")
