"""Shared scenes from Python: users, worlds, per-user traces, bodies, sweeps over users, a
shared VE hosted in Python for Rust devices, and the guards where a device must say which
user it is."""

from __future__ import annotations

import numpy as np
import pytest

import steadyhand as sh


def _two_users_on_fig4() -> sh.Scenario:
    s = sh.Scenario.preset("fig4")
    s.duration = 6.0
    s.users = [
        sh.User(name="near", delays=sh.Delays(0.05, 0.02)),
        sh.User(name="far", delays=sh.Delays(0.4, 0.3), model=sh.MassDamper(0.2, 3.0)),
    ]
    s.world = {"kind": "probes"}
    return s


def test_a_shared_run_has_one_trace_per_user_each_their_own_loop() -> None:
    s = _two_users_on_fig4()
    run = sh.simulate(s)
    assert isinstance(run, sh.SharedTrace)
    assert run.names == ["near", "far"]
    assert len(run.users) == 2 and run.steps == 6000
    assert run.bounded
    assert run.bodies == {} and run.energy is None and run.target is None
    # Each user's loop is that user alone (the probe world's ports do not touch): the same
    # arrays as a single-user run of their own scenario.
    for i, delays in enumerate([(0.05, 0.02), (0.4, 0.3)]):
        alone = s.copy()
        alone.users = []
        alone.world = None
        alone.delays = sh.Delays(*delays)
        single = sh.simulate(alone)
        for col in ("x_h", "x_m", "f_e", "f_e_recv"):
            np.testing.assert_array_equal(getattr(run.users[i], col), getattr(single, col))
    assert not np.array_equal(run.users[0].f_e_recv, run.users[1].f_e_recv)
    assert run.user("far") is run.users[1]
    with pytest.raises(KeyError, match="no user 'mid'"):
        run.user("mid")


def test_a_shared_run_names_the_users_instead_of_guessing_whose_column() -> None:
    run = sh.simulate(_two_users_on_fig4())
    with pytest.raises(AttributeError, match=r"use trace.users\[i\].x_m"):
        run.x_m  # noqa: B018
    with pytest.raises(AttributeError, match=r"trace.users\[i\].metrics"):
        run.metrics  # noqa: B018
    with pytest.raises(sh.Error, match="one trace per user"):
        run.to_dict()
    # A single-user trace reads the same way: users == [itself].
    single = sh.simulate("fig4")
    assert single.users == [single]


def test_shared_push_moves_the_box_to_the_target_in_a_passive_world() -> None:
    run = sh.simulate_shared("shared-push")
    assert run.bounded
    box = run.bodies["box"]
    assert box.position.shape == (run.steps, 3) and box.rotation.shape == (run.steps, 4)
    assert box.position[-1, 0] - box.position[0, 0] > 0.2, "pushed along x"
    assert run.target is not None and run.target.reached
    assert run.target.final_distance <= run.target.tolerance
    e = run.energy
    assert e is not None and len(e.entered) == 2 and all(x > 0 for x in e.entered)
    assert e.generated_max <= 1e-9, "the world never held more than entered it"
    # Without compensation the same scene is not bounded.
    assert not sh.simulate_shared("shared-push", "none").bounded


def test_one_compensator_per_user_and_bad_counts_are_refused() -> None:
    s = _two_users_on_fig4()
    run = sh.simulate_shared(s, ["mmsp", "none"])
    assert run.users[0].metrics.bounded and not run.users[1].metrics.bounded
    with pytest.raises(sh.Error, match="compensator"):
        sh.simulate_shared(s, ["mmsp", "mmsp", "mmsp"])


def test_sweeps_go_over_user_parameters_with_a_users_axis() -> None:
    s = _two_users_on_fig4()
    s.duration = 3.0
    result = sh.sweep(s, grids={"users[1].delays.tau1.delay": [0.1, 0.5, 1.0]}, progress=False)
    assert result.bounded.shape == (3, 2)
    assert result.bounded.all()
    # User 0's delays do not change along the axis, so neither do their metrics; user 1's do.
    peak = result["peak_x_m"]
    np.testing.assert_array_equal(peak[:, 0], peak[0, 0])
    assert len(set(peak[:, 1])) == 3


def test_bad_users_and_worlds_are_one_line_errors_naming_the_field() -> None:
    s = _two_users_on_fig4()
    s.users[1].device = sh.MassDamper(-0.2, 3.0)
    with pytest.raises(sh.Error, match=r"^users\[1\]\.device\.mass must be positive"):
        s.validate()
    s = _two_users_on_fig4()
    s.users[0].index = 1
    with pytest.raises(sh.Error, match=r"users\[1\]\.index: user 1 is already users\[0\]"):
        s.validate()
    s = _two_users_on_fig4()
    with pytest.raises(sh.Error, match=r"^Scenario\.world\.kind: unknown world kind 'jelly'"):
        s.world = {"kind": "jelly"}
    s = _two_users_on_fig4()
    s.world = {"kind": "rigid", "probe": {"radius": 0.01}}
    with pytest.raises(sh.Error, match="a rigid world needs 3-DOF users"):
        s.validate()
    with pytest.raises(TypeError, match="must be a User"):
        sh.Scenario.preset("fig4").users = [42]


def test_the_presets_round_trip_with_their_users_and_worlds() -> None:
    for name in ("shared-walls", "shared-push", "shared-squeeze"):
        s = sh.Scenario.preset(name)
        assert len(s.users) >= 2, name
        assert sh.Scenario.from_toml(s.to_toml()) == s
    push = sh.Scenario.preset("shared-push")
    assert push.world is not None and push.world.kind == "rigid"
    assert push.users[0].origin is not None and len(push.users[0].origin) == 3


def test_a_live_device_of_a_shared_scenario_is_one_of_its_users() -> None:
    with pytest.raises(sh.Error, match="shared scenario; say which of its 3 users"):
        sh.DeviceNode(sh.Scenario.preset("shared-walls"), peer="127.0.0.1:9")
    with pytest.raises(sh.Error, match="user 5: `shared-walls` has 3 users"):
        sh.DeviceNode(sh.Scenario.preset("shared-walls"), peer="127.0.0.1:9", user=5)


def test_hello_seats_and_refusals_round_trip_through_the_wire() -> None:
    hello = sh.decode_packet(sh.encode_packet("hello", 3, 0, 0, session_id=7, user=1, users=0))
    assert (hello.kind, hello.session_id, hello.user, hello.users) == ("hello", 7, 1, 0)
    any_user = sh.decode_packet(sh.encode_packet("hello", 1, 0, 0, session_id=7))
    assert any_user.user == 65535
    refused = sh.decode_packet(
        sh.encode_packet("refused", 1, 0, 0, session_id=7, user=65535, users=2, reason="full")
    )
    assert (refused.kind, refused.reason, refused.users) == ("refused", "full", 2)
    with pytest.raises(ValueError, match="unknown refusal `maybe`"):
        sh.encode_packet("refused", 1, 0, 0, reason="maybe")
    with pytest.raises(ValueError, match="needs `reason`"):
        sh.encode_packet("refused", 1, 0, 0)


def test_a_shared_recording_reads_back_with_the_mcap_package(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json

    from mcap.reader import make_reader

    s = sh.Scenario.preset("shared-push")
    s.duration = 1.0
    path = tmp_path / "push.mcap"
    run = sh.simulate(s, record=path)
    counts: dict[str, int] = {}
    forces_1 = []
    scenes = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/users/1/forces":
                forces_1.append(json.loads(message.data)["f_e_recv"])
            if channel.topic == "/scene":
                assert schema is not None and schema.name == "foxglove.SceneUpdate"
                scenes.append(json.loads(message.data))
    for user in (0, 1):
        for topic in ("device", "ve", "forces", "delays"):
            assert counts[f"/users/{user}/{topic}"] == 1000
    # What the file holds is what simulate returned.
    np.testing.assert_array_equal(np.array(forces_1), run.users[1].f_e_recv)
    assert len(scenes) == 50
    ids = {e["id"] for e in scenes[-1]["entities"]}
    assert {"box", "floor", "probe:near", "probe:far"} <= ids


def test_a_live_shared_ves_recording_reads_back_with_the_mcap_package(tmp_path, steadyhand_bin) -> None:  # type: ignore[no-untyped-def]
    import json
    import subprocess

    from mcap.reader import make_reader

    out = subprocess.run(
        [str(steadyhand_bin), "demo", "--users", "2", "--scenario", "shared-push"]
        + ["--duration", "1.5", "--json", "--record", str(tmp_path / "push.mcap")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    demo = json.loads(out.stdout)
    counts: dict[str, int] = {}
    peak_f_e = [0.0, 0.0]
    drawn: set[str] = set()
    last_scene = None
    with open(tmp_path / "push.ve.mcap", "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            for user in (0, 1):
                if channel.topic == f"/users/{user}/forces":
                    f_e = json.loads(message.data)["f_e"]
                    peak_f_e[user] = max(peak_f_e[user], float(np.linalg.norm(f_e)))
            if channel.topic == "/scene":
                assert schema is not None and schema.name == "foxglove.SceneUpdate"
                last_scene = json.loads(message.data)
                drawn |= {e["id"] for e in last_scene["entities"]}
    for user in (0, 1):
        assert counts[f"/users/{user}/ve"] > 1000
        assert counts[f"/users/{user}/link"] > 10
        # The recording holds the force the VE reported for that user.
        assert peak_f_e[user] == pytest.approx(demo["users"][user]["peak_f_e"], rel=1e-12)
    assert "/forces" not in counts, "per-user topics live under /users/{i}/ only"
    # Both probes were drawn while their users were there; the bodies are in every scene.
    assert {"probe:near", "probe:far"} <= drawn
    assert last_scene is not None
    assert {"box", "floor"} <= {e["id"] for e in last_scene["entities"]}
    # Each device recorded itself, named after its user.
    for name in ("near", "far"):
        assert (tmp_path / f"push.{name}.mcap").stat().st_size > 0


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_python_shared_ve_serves_two_rust_devices_over_sealed_udp(tmp_path, steadyhand_bin) -> None:  # type: ignore[no-untyped-def]
    """`shared-push` (two users pushing one box in the rigid world) with the VE in Python and
    each user's device a `steadyhand device` process: one sealed socket seats each device by
    its key file's entry and the user it asks for, and each user's loop is their own."""
    import json
    import subprocess
    import time

    ve_public = sh.keygen(tmp_path / "ve")
    devices = [sh.keygen(tmp_path / f"device{i}") for i in range(2)]
    (tmp_path / "devices").write_text("".join(f"{key}  # user {i}\n" for i, key in enumerate(devices)))
    port = _free_port()
    ve = sh.EnvironmentNode(
        "shared-push", bind=f"127.0.0.1:{port}", key=tmp_path / "ve",
        authorized_keys=tmp_path / "devices",
    )
    procs = [
        subprocess.Popen(
            [str(steadyhand_bin), "device", "--scenario", "shared-push", "--user", str(i)]
            + ["--bind", f"127.0.0.1:{_free_port()}", "--peer", f"127.0.0.1:{port}"]
            + ["--duration", "3", "--wait-for-peer", "30", "--json"]
            + ["--key", str(tmp_path / f"device{i}"), "--peer-key", ve_public],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        for i in range(2)
    ]
    start = time.monotonic()
    try:
        def tick(now: float) -> bool:
            ve.step(now)
            # Until both devices said Bye (a minute: a hang bound).
            return not ve.peer_left() and time.monotonic() - start < 60.0

        timing = sh.run_paced(tick, 1000.0)
        ve.finish(time.monotonic() - start)
    finally:
        outputs = [p.communicate(timeout=60) for p in procs]
    reports = []
    for proc, (out, err) in zip(procs, outputs):
        assert proc.returncode == 0, err
        reports.append(json.loads(out))
    stats = ve.stats()
    assert timing.ticks > 2000
    assert stats["security"] == "authenticated" and stats["handshakes"] == 2, stats
    assert stats["peers_refused"] == 0 and stats["dropped_unauthenticated"] == 0, stats
    assert len(stats["users"]) == 2
    for i, (report, round_trip) in enumerate(zip(reports, (0.05, 0.3))):
        assert report["bounded"] is True and report["user"] == i, report
        assert report["steps"] >= 2900, report
        user = stats["users"][i]
        assert user["peer_joins"] == 1 and user["peer_byes"] == 1, stats
        assert user["active_steps"] > 2000 and user["peak_f_e"] > 0.1, f"user {i} pushed: {user}"
        # Each user's round trip is their own delays' (50 ms and 300 ms).
        rtt = report["rtt"]["p50_ms"] / 1000.0
        assert abs(rtt - round_trip) < 0.02, f"user {i}: RTT {rtt} s, delays {round_trip} s"
    assert stats["steps"] == stats["users"][0]["steps"] == stats["users"][1]["steps"]
    assert stats["active_steps"] == sum(u["active_steps"] for u in stats["users"])
