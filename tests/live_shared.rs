//! A shared VE in real processes: one `steadyhand serve` for three users, two devices over
//! UDP on 127.0.0.1 and one over iceoryx2, a user who leaves and comes back while the others
//! keep pushing, and a fourth device that asks for a taken seat; the shared VE's recording
//! and traces read back per user; `demo --users 2` on the rigid world, recorded. Every wait is
//! bounded.

mod common;

use std::path::Path;
use std::time::Duration;

use common::{
    finish, free_port, key_options, read_csv, report, reports, scratch, spawn, strings,
    three_users, tube_error,
};

use steadyhand::record::Recording;
use steadyhand::record::shared::USERS_METADATA;

use steadyhand::world::config::WorldConfig;
use steadyhand::{CompensatorKind, Scenario, simulate};

/// How long a device may take to start and be given its seat: a hang bound.
const JOIN_LIMIT: Duration = Duration::from_secs(30);

/// [`common::three_users`] written to `dir/three.toml`: the scenario and the file's path.
fn three_users_in(dir: &Path) -> (Scenario, String) {
    let file = dir.join("three.toml");
    let scenario = three_users();
    std::fs::write(&file, scenario.to_toml_string().unwrap()).unwrap();
    (scenario, file.display().to_string())
}

/// `steadyhand serve` of scenario `file` on UDP `ve` for at most 30 s, until every user who
/// came said Bye, with a JSON report and `extra` options.
/// `keys` are the VE's key options ([`common::key_options`]).
fn serve(file: &str, ve: &str, keys: &[String], extra: &[&str]) -> std::process::Child {
    let mut args = strings(&["serve", "--scenario", file, "--bind", ve, "--duration", "30"]);
    args.extend(strings(&["--until-bye", "--json"]));
    args.extend(keys.iter().cloned());
    args.extend(strings(extra));
    spawn(&args)
}

#[test]
fn three_users_over_udp_and_iceoryx2_one_leaves_and_rejoins_the_others_undisturbed() {
    let dir = scratch("three");
    let (scenario, file) = three_users_in(&dir);
    let ve = format!("127.0.0.1:{}", free_port());
    let service = format!("steadyhand-test-{}-shared", std::process::id());
    let csv0 = dir.join("user0.csv");
    let ve_trace = dir.join("ve.csv");
    let ve_record = dir.join("ve.mcap");
    // Every UDP device has a key the VE lets in (the intruder too: it is refused its seat).
    let (ve_keys, device_keys) = key_options(&dir, 4);
    let serve = serve(
        &file,
        &ve,
        &ve_keys,
        &[
            "--with-shm",
            "--service",
            &service,
            "--trace",
            &ve_trace.display().to_string(),
            "--record",
            &ve_record.display().to_string(),
        ],
    );
    let device = |user: &str, transport: &str, seconds: &str, trace: Option<&Path>, key: usize| {
        let mut args = strings(&[
            "device",
            "--scenario",
            &file,
            "--user",
            user,
            "--transport",
            transport,
            "--duration",
            seconds,
            "--json",
        ]);
        match transport {
            "udp" => args.extend(strings(&[
                "--bind",
                &format!("127.0.0.1:{}", free_port()),
                "--peer",
                &ve,
            ])),
            _ => args.extend(strings(&["--service", &service])),
        }
        if transport == "udp" {
            args.extend(device_keys[key].iter().cloned());
        }
        if let Some(path) = trace {
            args.extend(["--trace".to_owned(), path.display().to_string()]);
        }
        spawn(&args)
    };
    let user0 = device("0", "udp", "8", Some(&csv0), 0);
    let user2 = device("2", "shm", "8", None, 2);
    let user1_first = device("1", "udp", "2.5", None, 1);
    // No sleeps: each step waits for the one before it to end, so a loaded machine only
    // stretches the gaps (the same rules, tick by tick: tests/host_sessions.rs).
    let (ok, out, err) = finish(user1_first, Duration::from_secs(20));
    let first = report(ok, &out, &err);
    // A fourth device asking for user 0, who came before user 1 did and is still there:
    // refused, and it says so.
    let intruder = device("0", "udp", "2", None, 3);
    let (ok, _, err) = finish(intruder, Duration::from_secs(20));
    assert!(!ok, "the intruder must fail");
    assert!(err.contains("user 0 is taken by another device"), "{err}");
    // User 1 comes back as a new session while the others keep pushing.
    let user1_again = device("1", "udp", "3", None, 1);

    let reports = reports([user0, user2, user1_again], Duration::from_secs(40));
    let ve_report = ve_report_of(serve);

    for r in reports.iter().chain([&first]) {
        assert_eq!(r["bounded"], true, "{r}");
        assert!(r["peak_f_e_recv"].as_f64().unwrap() > 0.5, "every user touched the wall: {r}");
    }
    let users = ve_report["users"].as_array().unwrap();
    assert_eq!(users.len(), 3);
    assert_eq!(users[0]["peer_joins"], 1, "{ve_report}");
    assert_eq!(users[2]["peer_joins"], 1, "the iceoryx2 user: {ve_report}");
    assert!(users[2]["active_steps"].as_u64().unwrap() > 5000, "{ve_report}");
    assert_eq!(users[1]["peer_joins"], 2, "user 1 came twice: {ve_report}");
    assert!(users[1]["parked"].as_u64().unwrap() >= 1, "and was parked in between: {ve_report}");
    assert_eq!(ve_report["bounded"], true, "{ve_report}");

    // User 0 felt what they would have felt alone: the others' coming and going did not
    // reach their force (the simulator's tube, as for one user in tests/live_session.rs).
    let f = &read_csv(&csv0)["f_e_recv"];
    let mut alone = scenario.user_scenarios().unwrap().remove(0);
    alone.duration = f.len() as f64 * alone.dt;
    let sim = simulate(&alone, CompensatorKind::Mmsp).unwrap();
    let err = tube_error(f, &sim.f_e_recv, 50);
    assert!(err < 0.5, "user 0's force leaves their own simulation's tube by {err} N");

    // The VE's trace is one CSV per user and its recording one set of topics per user: each
    // holds that user's active ticks, and the peak F_e the node reported.
    let rec = Recording::read(&ve_record).unwrap();
    assert!(rec.complete, "{:?}", rec.stopped_at);
    assert_eq!(rec.dropped(), Some(0));
    assert_eq!(rec.metadata[USERS_METADATA]["users"], "3");
    for (i, user) in users.iter().enumerate() {
        let csv = read_csv(&dir.join(format!("ve.user{i}.csv")));
        let active = user["active_steps"].as_u64().unwrap() as usize;
        assert_eq!(csv["f_e"].len(), active, "user {i}'s trace rows");
        let ve = &rec.tables[&format!("/users/{i}/ve")];
        assert_eq!(ve.len(), active, "user {i}'s /ve messages");
        let forces = &rec.tables[&format!("/users/{i}/forces")];
        let peak = forces.column("f_e_0").unwrap().iter().fold(0.0f64, |m, f| m.max(f.abs()));
        assert_eq!(peak, user["peak_f_e"].as_f64().unwrap(), "user {i}'s peak F_e");
        assert_eq!(csv["f_e"], forces.column("f_e_0").unwrap(), "user {i}: CSV = recording");
        assert!(rec.tables[&format!("/users/{i}/link")].len() > 10, "user {i}'s counters");
    }
    // User 1 came twice: the ticks of both sessions, with the gap between them (at least
    // the intruder's whole run and user 1's second start).
    let t1 = rec.tables["/users/1/ve"].column("t").unwrap();
    let gap = t1.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max);
    assert!(gap > 0.02, "user 1's two sessions: largest gap {gap} s");
    assert!(!rec.tables.contains_key("/scene"), "a probe world has no scene");
    assert!(rec.tables["/loop"].len() >= users[0]["steps"].as_u64().unwrap() as usize);
}

#[test]
fn a_recorded_shared_demo_holds_each_users_signals_and_the_scene_of_the_pushed_box() {
    let dir = scratch("demo-record");
    let record = dir.join("push.mcap");
    let out = std::process::Command::new(common::bin())
        .args(["demo", "--users", "2", "--scenario", "shared-push", "--duration", "3"])
        .args(["--json", "--record"])
        .arg(&record)
        .output()
        .unwrap();
    let (ok, out, err) = (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    let demo = report(ok, &out, &err);
    assert_eq!(demo["bounded"], true, "{demo}");
    let ve = Recording::read(dir.join("push.ve.mcap")).unwrap();
    assert!(ve.complete && ve.dropped() == Some(0), "{:?}", ve.stopped_at);
    for (i, name) in ["near", "far"].into_iter().enumerate() {
        // The device's own recording, named after its user.
        let device = Recording::read(dir.join(format!("push.{name}.mcap"))).unwrap();
        let steps = demo["users"][i]["steps"].as_u64().unwrap() as usize;
        assert_eq!(device.tables["/device"].len(), steps, "{name}'s device recording");
        let f_e = peak_norm(&ve.tables[&format!("/users/{i}/forces")], "f_e");
        assert_eq!(f_e, demo["users"][i]["peak_f_e"].as_f64().unwrap(), "user {i}'s peak F_e");
    }
    // The scene: every 20 ticks, the box and both probes; the last one shows the box where
    // the VE's report left it.
    let scenes = &ve.tables["/scene"];
    let ticks = ve.tables["/loop"].len();
    assert!(scenes.len() >= ticks / 20 && scenes.len() <= ticks / 20 + 1, "{}", scenes.len());
    let end = demo["bodies"]["bodies"]
        .as_array()
        .unwrap()
        .iter()
        .find(|b| b["name"] == "box")
        .unwrap()["position"][0]
        .as_f64()
        .unwrap();
    let box_x = scenes.column(&box_x_column()).unwrap();
    let (start, last) = (box_x[0], box_x[box_x.len() - 1]);
    assert!(end - start > 0.1, "the box was pushed: {start} → {end}");
    assert!((last - end).abs() < 0.005, "the last scene has the box at {last}, the VE {end}");
}

/// The report of a VE that ends once its users have (waited for at most 20 s).
fn ve_report_of(serve: std::process::Child) -> serde_json::Value {
    reports([serve], Duration::from_secs(20)).remove(0)
}

/// The peak Euclidean norm of 3-vector field `name` of `table`.
fn peak_norm(table: &steadyhand::record::Table, name: &str) -> f64 {
    let c: Vec<&[f64]> = (0..3).map(|j| table.column(&format!("{name}_{j}")).unwrap()).collect();
    (0..table.len())
        .map(|k| (0..3).map(|j| c[j][k] * c[j][k]).sum::<f64>().sqrt())
        .fold(0.0, f64::max)
}

/// The column of the box's x position in a flattened `/scene` table: entities are the bodies
/// in the scenario's order, then the probes.
fn box_x_column() -> String {
    let Some(WorldConfig::Rigid(world)) = Scenario::preset("shared-push").unwrap().world else {
        panic!("shared-push has a rigid world")
    };
    let i = world.bodies.iter().position(|b| b.name == "box").unwrap();
    format!("entities_{i}.cubes_0.pose.position.x")
}

#[test]
fn devices_that_name_no_user_take_the_free_seats_in_turn_and_run_as_those_users() {
    let dir = scratch("free-seats");
    let (_, file) = three_users_in(&dir);
    let ve = format!("127.0.0.1:{}", free_port());
    let (ve_keys, device_keys) = key_options(&dir, 4);
    let serve = serve(&file, &ve, &ve_keys, &[]);
    let device = |seconds: &str, key: usize| {
        let mut args = strings(&[
            "device",
            "--scenario",
            &file,
            "--duration",
            seconds,
            "--json",
            "--bind",
            &format!("127.0.0.1:{}", free_port()),
            "--peer",
            &ve,
        ]);
        args.extend(device_keys[key].iter().cloned());
        spawn(&args)
    };
    // Each device asks once the one before it has its seat (it says so), so the seats go in
    // turn however slow the machine.
    let mut seated = Vec::new();
    for i in 0..3 {
        let mut d = device("3", i);
        let said = common::stderr_line(&mut d, "the VE gave this device user", JOIN_LIMIT);
        assert!(said.ends_with(&format!("user {i} of 3")), "device {i}: {said}");
        seated.push(d);
    }
    let fourth = device("2", 3);
    let (ok, _, err) = finish(fourth, Duration::from_secs(20));
    assert!(!ok, "a fourth device finds no seat");
    assert!(err.contains("server full: 3 users"), "{err}");
    let reports = reports(seated, Duration::from_secs(30));
    let ve_report = ve_report_of(serve);

    // Seats in turn; each device ran as its user: the round trip it measured is that user's
    // τ1ᵢ (emulated by the device) plus τ2ᵢ (by the VE): 40, 70 and 20 ms.
    let round_trips = [40.0, 70.0, 20.0];
    for (i, (r, round_trip_ms)) in reports.iter().zip(round_trips).enumerate() {
        assert_eq!(r["user"], i, "{r}");
        assert_eq!(r["bounded"], true, "{r}");
        // Nearer this user's emulated delays than any other's (which user's delays it ran,
        // not how fast the machine is). Not necessarily above them: a device loop running
        // behind on a loaded machine takes in what waits at a tick with that tick's scheduled
        // time, so its round trips read short by its lag (5 ms at most, here).
        let p50 = r["rtt"]["p50_ms"].as_f64().unwrap();
        assert!(p50 >= round_trip_ms - 5.0, "user {i}: RTT p50 {p50} ms");
        let nearest = round_trips
            .iter()
            .min_by(|a, b| (p50 - **a).abs().total_cmp(&(p50 - **b).abs()))
            .unwrap();
        assert_eq!(*nearest, round_trip_ms, "user {i}: RTT p50 {p50} ms");
        // Asking for the seat and running in it were one session at the VE.
        assert_eq!(ve_report["users"][i]["peer_joins"], 1, "{ve_report}");
    }

    // Over iceoryx2 (and Zenoh) each user has their own service (key): the device must say
    // which.
    let out = std::process::Command::new(common::bin())
        .args(["device", "--scenario", &file, "--transport", "shm", "--duration", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    let expected = "over iceoryx2 and Zenoh each user of `three-on-fig4` has their own service";
    assert!(err.contains(expected), "{err}");
}

#[test]
fn a_shared_ve_lets_in_the_devices_of_its_authorised_keys_file_and_refuses_a_stranger() {
    let dir = scratch("authorized");
    let (_, file) = three_users_in(&dir);
    let ve = format!("127.0.0.1:{}", free_port());
    // Two device keys in the file (with comments); the VE's own options are its key only.
    let (ve_keys, device_keys) = key_options(&dir, 3);
    let public = |i: usize| std::fs::read_to_string(format!("{}.pub", device_keys[i][1])).unwrap();
    let authorized = dir.join("devices");
    let text =
        format!("# the lab's gloves\n{} alice\n{} bob\n", public(0).trim(), public(1).trim());
    std::fs::write(&authorized, text).unwrap();
    let serve =
        serve(&file, &ve, &ve_keys[..2], &["--authorized-keys", &authorized.display().to_string()]);
    let device = |user: &str, key: usize| {
        let mut args = strings(&["device", "--scenario", &file, "--user", user, "--duration", "2"]);
        args.extend(strings(&["--json", "--bind", &format!("127.0.0.1:{}", free_port())]));
        args.extend(strings(&["--peer", &ve, "--wait-for-peer", "30"]));
        args.extend(device_keys[key].iter().cloned());
        spawn(&args)
    };
    let (alice, bob) = (device("0", 0), device("1", 1));
    // The third key is not in the file: refused at once, and it says why.
    let (ok, _, err) = finish(device("2", 2), Duration::from_secs(20));
    assert!(!ok, "the stranger must fail");
    assert!(err.contains("handshake failed: peer key not authorised"), "{err}");
    let reports = reports([alice, bob], Duration::from_secs(30));
    let (ok, out, err) = finish(serve, Duration::from_secs(20));
    assert!(err.contains("refused a device's handshake: peer key not authorised"), "{err}");
    let ve_report = report(ok, &out, &err);
    for (i, r) in reports.iter().enumerate() {
        assert_eq!(r["bounded"], true, "{r}");
        assert_eq!(r["packets"]["security"], "authenticated", "{r}");
        assert_eq!(ve_report["users"][i]["peer_joins"], 1, "{ve_report}");
    }
    assert_eq!(ve_report["users"][2]["peer_joins"], 0, "the stranger's seat stayed free");
    let packets = &ve_report["packets"];
    assert_eq!(packets["security"], "authenticated", "{ve_report}");
    assert!(packets["handshakes"].as_u64().unwrap() >= 2, "{ve_report}");
    assert!(packets["peers_refused"].as_u64().unwrap() >= 1, "{ve_report}");
    // Each user's own packets say nothing of the endpoint's security: that is the VE's.
    assert!(ve_report["users"][0]["packets"].get("security").is_none(), "{ve_report}");
}

/// `shared-push` (two users pushing one box on the physics engine) over Zenoh: one
/// `steadyhand serve` subscribed to `steadyhand/{scene}/*/state`, two devices in peer mode
/// on loopback, each under its own user name, sealed end to end.
#[cfg(feature = "zenoh")]
#[test]
fn shared_push_with_two_devices_over_zenoh_seats_each_by_its_key_and_stays_bounded() {
    let dir = scratch("zenoh-shared");
    let endpoint = common::zenoh_endpoint();
    let zenoh =
        |side: &str| strings(&["--transport", "zenoh", "--zenoh-scene", "push", side, &endpoint]);
    let (ve_keys, device_keys) = key_options(&dir, 2);
    let mut args = strings(&["serve", "--scenario", "shared-push", "--duration", "30"]);
    args.extend(strings(&["--until-bye", "--json"]));
    args.extend(zenoh("--zenoh-listen"));
    args.extend(ve_keys);
    let serve = spawn(&args);
    let devices = (0..2).map(|user| {
        let mut args = strings(&["device", "--scenario", "shared-push", "--duration", "4"]);
        args.extend(strings(&["--json", "--user", &user.to_string()]));
        args.extend(zenoh("--zenoh-connect"));
        args.extend(device_keys[user].iter().cloned());
        spawn(&args)
    });
    let reports = reports(devices.collect::<Vec<_>>(), Duration::from_secs(40));
    let ve = ve_report_of(serve);
    for (user, r) in reports.iter().enumerate() {
        assert_eq!(r["bounded"], true, "{r}");
        assert_eq!(r["transport"], "zenoh", "{r}");
        assert_eq!(r["packets"]["authenticated"], true, "{r}");
        assert_eq!(r["user"], user, "{r}");
        assert!(r["steps"].as_u64().unwrap() >= 3500, "{r}");
    }
    assert_eq!(ve["transport"], "zenoh", "{ve}");
    assert_eq!(ve["bounded"], true, "{ve}");
    let users = ve["users"].as_array().unwrap();
    for (i, user) in users.iter().enumerate() {
        assert_eq!(user["peer_joins"], 1, "user {i}, seated once by their own key: {ve}");
        assert!(user["active_steps"].as_u64().unwrap() > 3000, "user {i}: {ve}");
        assert!(user["peak_f_e"].as_f64().unwrap() > 0.1, "user {i} pushed the box: {ve}");
    }
    assert_eq!(ve["packets"]["handshakes"], 2, "one handshake per device: {ve}");
    assert_eq!(ve["packets"]["dropped_foreign"], 0, "{ve}");
}
