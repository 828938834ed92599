//! A shared VE in real processes: one `steadyhand serve` for three users, two devices over
//! UDP on 127.0.0.1 and one over iceoryx2, a user who leaves and comes back while the others
//! keep pushing, and a fourth device that asks for a taken seat. Every wait is bounded.

mod common;

use std::path::Path;
use std::time::Duration;

use common::{finish, free_port, read_csv, report, scratch, spawn, strings, tube_error};

use steadyhand::delay::DelayProfile;
use steadyhand::scenario::Delays;
use steadyhand::world_config::WorldConfig;
use steadyhand::{CompensatorKind, Scenario, UserConfig, simulate};

/// fig4's device, operator and wall for three users with short constant delays of their own.
fn three_users() -> Scenario {
    let mut s = Scenario::preset("fig4").unwrap();
    s.name = "three-on-fig4".into();
    let delays = |d1: f64, d2: f64| Delays {
        tau1: DelayProfile::Constant { delay: d1 },
        tau2: DelayProfile::Constant { delay: d2 },
    };
    s.users = [(0.02, 0.02), (0.04, 0.03), (0.01, 0.01)]
        .into_iter()
        .map(|(d1, d2)| UserConfig { delays: Some(delays(d1, d2)), ..UserConfig::default() })
        .collect();
    s.world = Some(WorldConfig::Probes);
    s
}

#[test]
fn three_users_over_udp_and_iceoryx2_one_leaves_and_rejoins_the_others_undisturbed() {
    let dir = scratch("three");
    let scenario_file = dir.join("three.toml");
    let scenario = three_users();
    std::fs::write(&scenario_file, scenario.to_toml_string().unwrap()).unwrap();
    let file = scenario_file.display().to_string();
    let ve = format!("127.0.0.1:{}", free_port());
    let service = format!("steadyhand-test-{}-shared", std::process::id());
    let csv0 = dir.join("user0.csv");
    let serve = spawn(&strings(&[
        "serve",
        "--scenario",
        &file,
        "--bind",
        &ve,
        "--with-shm",
        "--service",
        &service,
        "--duration",
        "30",
        "--until-bye",
        "--json",
    ]));
    let device = |user: &str, transport: &str, seconds: &str, trace: Option<&Path>| {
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
        if let Some(path) = trace {
            args.extend(["--trace".to_owned(), path.display().to_string()]);
        }
        spawn(&args)
    };
    let user0 = device("0", "udp", "8", Some(&csv0));
    let user2 = device("2", "shm", "8", None);
    let user1_first = device("1", "udp", "2.5", None);
    std::thread::sleep(Duration::from_millis(1000));
    // A fourth device asking for user 0, which is taken: refused, and it says so.
    let intruder = device("0", "udp", "2", None);
    let (ok, _, err) = finish(intruder, Duration::from_secs(20));
    assert!(!ok, "the intruder must fail");
    assert!(err.contains("user 0 is taken by another device"), "{err}");
    let (ok, out, err) = finish(user1_first, Duration::from_secs(20));
    let first = report(ok, &out, &err);
    // User 1 comes back as a new session while the others keep pushing.
    std::thread::sleep(Duration::from_millis(700));
    let user1_again = device("1", "udp", "3", None);

    let reports: Vec<serde_json::Value> = [user0, user2, user1_again]
        .into_iter()
        .map(|child| {
            let (ok, out, err) = finish(child, Duration::from_secs(40));
            report(ok, &out, &err)
        })
        .collect();
    let (ok, out, err) = finish(serve, Duration::from_secs(20));
    let ve_report = report(ok, &out, &err);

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
}
