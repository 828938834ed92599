//! `--record` and `inspect` as a user runs them: a recorded simulation inspected back to the
//! library's own numbers, and a live node killed with SIGKILL while recording.

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use steadyhand::record::{Recording, schema};
use steadyhand::{CompensatorKind, Metrics, Scenario, simulate};

fn steadyhand(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_steadyhand")).args(args).output().expect("binary runs")
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let dir =
        std::env::temp_dir().join(format!("steadyhand-record-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn ok(out: &Output) -> &Output {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    out
}

#[test]
fn a_recorded_simulation_inspects_back_to_the_librarys_metrics_and_csv() {
    let dir = tempdir("sim");
    let (mcap, direct, exported) =
        (dir.join("run.mcap"), dir.join("sim.csv"), dir.join("inspect.csv"));
    let s = |p: &std::path::Path| p.to_str().unwrap().to_owned();
    ok(&steadyhand(&[
        "sim",
        "fig5-both",
        "--duration",
        "6",
        "--record",
        &s(&mcap),
        "--csv",
        &s(&direct),
    ]));
    let out = steadyhand(&["inspect", &s(&mcap), "--json", "--csv", &s(&exported)]);
    let report: serde_json::Value = serde_json::from_slice(&ok(&out).stdout).unwrap();

    // The CSV exported from the recording is the simulator's CSV, byte for byte.
    assert_eq!(std::fs::read(&exported).unwrap(), std::fs::read(&direct).unwrap());

    // The metrics recomputed from the file are the library's, computed without any file.
    let mut scenario = Scenario::preset("fig5-both").unwrap();
    scenario.duration = 6.0;
    let expected = Metrics::of(&simulate(&scenario, CompensatorKind::Mmsp).unwrap());
    assert_eq!(report["metrics"], serde_json::to_value(expected).unwrap());
    assert_eq!(report["complete"], true);
    assert_eq!(report["dropped_records"], 0);
    assert_eq!(report["session"]["compensator"], "mmsp");
    let channels = report["channels"].as_array().unwrap();
    let count =
        |topic: &str| channels.iter().find(|c| c["topic"] == topic).unwrap()["messages"].clone();
    assert_eq!(count("/device"), 6000);
    assert_eq!(count("/delays"), 6000);
    assert_eq!(report["time_range_s"][1].as_f64().unwrap(), 5.999);

    // One topic alone.
    let topic_csv = dir.join("delays.csv");
    ok(&steadyhand(&["inspect", &s(&mcap), "--csv", &s(&topic_csv), "--topic", "/delays"]));
    let text = std::fs::read_to_string(&topic_csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), "log_time_s,t,tau1,tau2");
    assert_eq!(lines.count(), 6000);
}

#[test]
fn a_recording_cut_short_says_so_and_what_it_cannot_tell() {
    let dir = tempdir("cut");
    let (whole, cut) = (dir.join("whole.mcap"), dir.join("cut.mcap"));
    ok(&steadyhand(&["sim", "fig4", "--duration", "1", "--record", whole.to_str().unwrap()]));
    // The first 3000 bytes: the session's records, none of the recorder's counters.
    std::fs::write(&cut, &std::fs::read(&whole).unwrap()[..3000]).unwrap();
    let out = ok(&steadyhand(&["inspect", cut.to_str().unwrap()])).stdout.clone();
    let text = String::from_utf8(out).unwrap();
    assert!(text.contains("not finished (read up to: "), "{text}");
    assert!(text.contains("dropped      unknown (the recording does not say)"), "{text}");
    assert!(!text.contains("null"), "{text}");
}

#[test]
fn inspect_refuses_what_is_not_a_recording() {
    let dir = tempdir("bad");
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"definitely not an mcap file").unwrap();
    for (args, needle) in [
        (vec!["inspect".to_owned(), junk.to_str().unwrap().to_owned()], "not an MCAP file"),
        (vec!["inspect".to_owned(), "/nonexistent/x.mcap".to_owned()], "/nonexistent/x.mcap"),
    ] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = steadyhand(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let out =
        steadyhand(&["sim", "fig4", "--duration", "1", "--record", "/nonexistent/dir/x.mcap"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot record"));
}

#[test]
fn a_node_killed_with_sigkill_leaves_every_record_up_to_its_last_flush() {
    let dir = tempdir("kill");
    let path = dir.join("serve.mcap");
    // A VE node with no device: it still paces its loop and records every tick on /loop.
    let mut child = Command::new(env!("CARGO_BIN_EXE_steadyhand"))
        .args(["serve", "--bind", "127.0.0.1:0", "--peer", "127.0.0.1:9", "--duration", "120"])
        // (No device ever comes: there is nobody to authenticate.)
        .arg("--insecure")
        .arg("--record")
        .arg(&path)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();

    // Wait until at least two flushes' worth of ticks are on disk (the guard only bounds a
    // broken run; nothing here is timed).
    let deadline = Instant::now() + Duration::from_secs(90);
    let seen = loop {
        let n = Recording::read(&path)
            .ok()
            .and_then(|r| r.tables.get(schema::LOOP).map(|t| t.len()))
            .unwrap_or(0);
        if n >= 1500 {
            break n;
        }
        if Instant::now() > deadline {
            panic!("only {n} ticks recorded within 90 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    child.kill().unwrap(); // SIGKILL on Unix: no destructor, no flush, no summary.
    child.wait().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let rec = Recording::from_bytes(&bytes).unwrap();
    assert!(!rec.complete, "a killed writer cannot have finished the file");
    assert_eq!(rec.session().unwrap()["role"], "ve");
    let ticks = rec.tables[schema::LOOP].column("tick").unwrap();
    assert!(ticks.len() >= seen, "{} ticks read after the kill, {seen} before", ticks.len());
    // A prefix: every tick from the first, none missing, in order.
    assert!(ticks.iter().enumerate().all(|(i, &t)| t == i as f64));
    // The drop count of the last flush is there too.
    assert_eq!(rec.dropped(), Some(0));

    // The mcap crate's own reader agrees on the prefix.
    let mut loop_messages = 0usize;
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .unwrap();
    for message in stream {
        match message {
            Ok(m) if m.channel.topic == schema::LOOP => loop_messages += 1,
            Ok(_) => {}
            Err(_) => break,
        }
    }
    assert_eq!(loop_messages, ticks.len());
}

#[test]
fn the_foxglove_layout_plots_only_fields_the_recordings_have() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/foxglove-layout.json"))
            .unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut paths = 0;
    for panel in layout["configById"].as_object().unwrap().values() {
        for p in panel["paths"].as_array().unwrap() {
            let value = p["value"].as_str().unwrap();
            let (topic, field) = value.split_once('.').unwrap();
            let field = field.trim_end_matches("[0]");
            let t = schema::topic(topic).unwrap_or_else(|| panic!("{value}: no topic {topic}"));
            assert!(t.fields.iter().any(|f| f.name == field), "{value}: {topic} has no {field}");
            paths += 1;
        }
    }
    // The issue asks for x_m / x_e / x_mr and F_h / F_e at least.
    for needed in
        ["/device.x_m[0]", "/ve.x_e[0]", "/ve.x_mr[0]", "/forces.f_h[0]", "/forces.f_e[0]"]
    {
        assert!(text.contains(needed), "{needed} missing");
    }
    assert!(paths >= 5);
}

#[test]
fn a_shared_run_records_each_user_and_the_scene_the_shared_layout_shows() {
    let dir = std::env::temp_dir().join(format!("steadyhand-shared-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("push.mcap");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_steadyhand"))
        .args(["sim", "shared-push", "--duration", "2", "--record"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bytes = std::fs::read(&path).unwrap();
    let mut per_topic: std::collections::BTreeMap<String, Vec<serde_json::Value>> =
        Default::default();
    let mut scene_schema = None;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let m = message.unwrap();
        if m.channel.topic == "/scene" {
            scene_schema = m.channel.schema.as_ref().map(|s| s.name.clone());
        }
        per_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push(serde_json::from_slice(&m.data).unwrap());
    }
    // Each user's trace, every step, under their own topics.
    for user in 0..2 {
        for topic in ["device", "ve", "forces", "delays"] {
            let n = per_topic.get(&format!("/users/{user}/{topic}")).map_or(0, Vec::len);
            assert_eq!(n, 2000, "/users/{user}/{topic}");
        }
    }
    assert!(per_topic["/users/1/forces"].iter().any(|m| m["f_e_recv"][0].as_f64().unwrap() > 0.5));
    // The scene at 50 Hz: the box, the floor and both probes, the box moving along x.
    assert_eq!(scene_schema.as_deref(), Some("foxglove.SceneUpdate"));
    let scene = &per_topic["/scene"];
    assert_eq!(scene.len(), 100);
    let ids: Vec<&str> = scene[0]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    for id in ["box", "floor", "probe:near", "probe:far"] {
        assert!(ids.contains(&id), "{id} in {ids:?}");
    }
    let box_x = |m: &serde_json::Value| {
        let e = m["entities"].as_array().unwrap().iter().find(|e| e["id"] == "box").unwrap();
        e["cubes"][0]["pose"]["position"]["x"].as_f64().unwrap()
    };
    assert!(box_x(scene.last().unwrap()) > box_x(&scene[0]) + 0.1, "the box was pushed");
    // The shared layout shows that scene and plots fields the recording has.
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/docs/foxglove-shared-layout.json"
    ))
    .unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(layout["configById"]["3D!scene"]["topics"]["/scene"]["visible"], true);
    let mut plotted = 0;
    for panel in layout["configById"].as_object().unwrap().values() {
        for p in panel["paths"].as_array().into_iter().flatten() {
            let value = p["value"].as_str().unwrap();
            let (topic, field) = value.split_once('.').unwrap();
            let field = field.trim_end_matches("[0]");
            let first = &per_topic.get(topic).unwrap_or_else(|| panic!("{value}: no {topic}"))[0];
            assert!(first.get(field).is_some(), "{value}: {topic} has no {field}");
            plotted += 1;
        }
    }
    assert!(plotted >= 4);
}
