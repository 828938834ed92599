//! The `steadyhand` program as a user runs it.

use std::process::{Command, Output};

use steadyhand::{CompensatorKind, Metrics, Scenario, simulate};

fn steadyhand(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_steadyhand")).args(args).output().expect("binary runs")
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

#[test]
fn sim_json_reports_the_library_metrics() {
    let out = json(&steadyhand(&["sim", "fig4", "--duration", "10", "--json"]));
    let mut s = Scenario::preset("fig4").unwrap();
    s.duration = 10.0;
    let m = Metrics::of(&simulate(&s, CompensatorKind::Mmsp).unwrap());
    assert_eq!(out["bounded"], serde_json::Value::Bool(true));
    assert_eq!(out["steps"], 10_000);
    assert_eq!(out["peak_f_e"].as_f64().unwrap(), m.peak_f_e);
    assert_eq!(out["energy_injected"].as_f64().unwrap(), m.energy_injected);

    let none = json(&steadyhand(&["sim", "fig4", "--compensator", "none", "--json"]));
    assert_eq!(none["bounded"], serde_json::Value::Bool(false));
    assert!(none["force_ratio"].as_f64().unwrap() > 10.0);
}

#[test]
fn sim_prints_a_table_by_default() {
    let out = steadyhand(&["sim", "fig6", "--duration", "5"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for name in
        ["bounded", "peak_f_e", "peak_penetration", "contact_discrepancy_rms", "energy_injected"]
    {
        assert!(text.lines().any(|l| l.trim_start().starts_with(name)), "{name} missing:\n{text}");
    }
}

#[test]
fn presets_list_and_toml_round_trip_through_sim() {
    let out = steadyhand(&["presets"]);
    let list = String::from_utf8(out.stdout).unwrap();
    let names: Vec<&str> = list.lines().map(|l| l.split_whitespace().next().unwrap()).collect();
    assert_eq!(names, steadyhand::presets::NAMES);

    let toml = steadyhand(&["presets", "--toml", "fig5-both"]);
    assert!(toml.status.success());
    let dir = tempdir();
    let path = dir.join("mine.toml");
    std::fs::write(&path, &toml.stdout).unwrap();
    let from_file =
        json(&steadyhand(&["sim", path.to_str().unwrap(), "--duration", "8", "--json"]));
    let from_preset = json(&steadyhand(&["sim", "fig5-both", "--duration", "8", "--json"]));
    assert_eq!(from_file, from_preset);
}

#[test]
fn csv_export_has_the_documented_columns() {
    let dir = tempdir();
    let path = dir.join("fig4.csv");
    let out = steadyhand(&["sim", "fig4", "--duration", "1", "--csv", path.to_str().unwrap()]);
    assert!(out.status.success());
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,f_h,x_m,v_m,x_h,v_h,x_mr,v_mr,x_e,v_e,f_e,f_e_recv,tau1,tau2"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 1000);
    let last: Vec<f64> = rows[999].split(',').map(|v| v.parse().unwrap()).collect();
    assert!((last[0] - 0.999).abs() < 1e-12);
    assert_eq!((last[12], last[13]), (1.0, 0.5));
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    for (args, needle) in [
        (&["sim", "fig99"][..], "unknown preset `fig99`"),
        (&["sim", "fig4", "--compensator", "magic"][..], "unknown compensator"),
        (&["sim", "fig4", "--duration=-1"][..], "'--duration <S>': must be in (0, 3600] s"),
        (&["sim", "fig4", "--duration", "NaN"][..], "'--duration <S>': must be in (0, 3600] s"),
        (&["sim", "/nonexistent/x.toml"][..], "cannot read scenario file"),
        (&["presets", "--toml", "nope"][..], "unknown preset"),
    ] {
        let out = steadyhand(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(err.contains(needle), "{args:?}: stderr was {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn a_bad_scenario_file_is_one_line_naming_the_file_the_line_and_the_key() {
    let dir = tempdir();
    let fig4 = Scenario::preset("fig4").unwrap().to_toml_string().unwrap();
    let line_of = |text: &str, needle: &str| text.lines().position(|l| l == needle).unwrap() + 1;
    for (name, from, to, message) in [
        ("type.toml", "mass = 0.2", "mass = \"a\"", "invalid type: string \"a\", expected f64"),
        (
            "syntax.toml",
            "mass = 0.2",
            "mass = ",
            "string values must be quoted, expected literal string",
        ),
    ] {
        let text = fig4.replacen(from, to, 1);
        let line = line_of(&text, to);
        let path = dir.join(name);
        std::fs::write(&path, &text).unwrap();
        let file = path.to_str().unwrap();

        let out = steadyhand(&["sim", file]);
        assert!(!out.status.success());
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err, format!("error: {file}: line {line}, key `device.mass`: {message}\n"));

        // --verbose (anywhere on the line) adds the parser's report, which shows the line.
        let out = steadyhand(&["--verbose", "sim", file]);
        let verbose = String::from_utf8(out.stderr).unwrap();
        assert!(verbose.starts_with(&err), "{verbose}");
        assert!(verbose.lines().count() > 2, "{verbose}");
        assert!(verbose.contains(&format!("{line} | {to}")), "{verbose}");
        let out = steadyhand(&["sim", file, "--verbose"]);
        assert_eq!(String::from_utf8(out.stderr).unwrap(), verbose);
    }
    // A value out of its plausible range: one line with the file's name, the field and the range.
    let path = dir.join("absurd.toml");
    std::fs::write(&path, fig4.replacen("amplitude = 1.0", "amplitude = 1e308", 1)).unwrap();
    let file = path.to_str().unwrap();
    let out = steadyhand(&["sim", file]);
    assert_eq!(
        String::from_utf8(out.stderr).unwrap(),
        format!(
            "error: {file}: operator.signal.amplitude = 1e308 N is outside the plausible range \
             [-1e4, 1e4] N\n"
        )
    );
}

#[test]
fn margins_of_a_scenario_without_a_wall_say_there_is_no_contact() {
    let mut s = Scenario::preset("fig4").unwrap();
    s.environment.walls.clear();
    let path = tempdir().join("free-space.toml");
    std::fs::write(&path, s.to_toml_string().unwrap()).unwrap();
    let out = steadyhand(&["margins", path.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("environment.walls: none: there is no contact to analyse"),
        "stderr was {err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn sim_warns_on_stderr_about_a_non_causal_delay_and_still_simulates_it() {
    let quiet = steadyhand(&["sim", "fig5-tau1", "--duration", "2", "--json"]);
    assert_eq!(String::from_utf8_lossy(&quiet.stderr), "", "a causal preset warns of nothing");
    let mut s = Scenario::preset("fig5-tau1").unwrap();
    // τ2 = 0.5 + 0.5·sin(2πt/2): τ̇ reaches π/2.
    s.delays.tau2 =
        steadyhand::DelayProfile::Sinusoid { mean: 0.5, amplitude: 0.5, period: 2.0, phase: 0.0 };
    let path = tempdir().join("non-causal.toml");
    std::fs::write(&path, s.to_toml_string().unwrap()).unwrap();
    let out = steadyhand(&["sim", path.to_str().unwrap(), "--duration", "2", "--json"]);
    let report = json(&out);
    assert_eq!(report["steps"], 2000);
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("warning: delays.tau2 is not causal: its rate reaches 1.571 (τ̇ ≥ 1)"),
        "{err}"
    );
}

fn tempdir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "steadyhand-cli-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn identify_measures_the_device_and_prints_its_model_table() {
    // Driving fig4's simulated device (m = 0.2 kg, b = 3 N·s/m): the printed [model] table
    // is the device's, and it is a scenario's table (it replaces fig6's wrong model and the
    // result parses).
    let out = steadyhand(&["identify", "--scenario", "fig6"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.contains("[model]\nmass = 0.200000\nfriction = 3.00000\n"), "{table}");
    let fig6 = Scenario::preset("fig6").unwrap().to_toml_string().unwrap();
    let start = fig6.find("[model]\n").unwrap();
    let end = fig6[start + 1..].find("\n[").map_or(fig6.len(), |i| start + 2 + i);
    let mended =
        Scenario::from_toml_str(&format!("{}{}\n{table}", &fig6[..start], &fig6[end..])).unwrap();
    assert_eq!((mended.model.mass, mended.model.friction), (0.2, 3.0));

    // From a recording of fig6: what the device did under the force it felt is the device's
    // (0.2, 3), not the model fig6 gave its copies (0.3, 5).
    let dir = std::env::temp_dir().join(format!("steadyhand-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mcap = dir.join("fig6.mcap");
    let rec = steadyhand(&["sim", "fig6", "--duration", "10", "--record", mcap.to_str().unwrap()]);
    assert!(rec.status.success(), "{}", String::from_utf8_lossy(&rec.stderr));
    let id = json(&steadyhand(&["identify", mcap.to_str().unwrap(), "--json"]));
    let (mass, friction) = (id["mass"].as_f64().unwrap(), id["friction"].as_f64().unwrap());
    assert!((mass - 0.2).abs() < 0.002 && (friction - 3.0).abs() < 0.03, "{id}");
    assert!(id["mass_interval"].as_f64().unwrap() < 0.002, "{id}");

    // Noise widens the interval; bad input is one line.
    let noisy = json(&steadyhand(&["identify", "--velocity-noise", "0.002", "--json"]));
    assert!(noisy["mass_interval"].as_f64().unwrap() > 1e-4, "{noisy}");
    for (args, message) in [
        (&["identify", "--amplitude", "-1"][..], "excitation.amplitude"),
        (&["identify", "--f-max", "0.1"][..], "excitation.f_max"),
        (&["identify", "--velocity-noise", "nan"][..], "--velocity-noise"),
        (&["identify", "--scenario", "nope"][..], "nope"),
        (&["identify", "/no/such.mcap"][..], "/no/such.mcap"),
    ] {
        let out = steadyhand(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(err.contains(message) && err.trim().lines().count() == 1, "{args:?}: {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn workspace_maps_arm2s_verdicts_over_poses() {
    let out = steadyhand(&["workspace", "--reaches", "0.28:0.36:2", "--angles", "-10:0:2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    // Rows from the outer reach down: a limit cycle straight ahead at 36 cm, stable at home.
    let rows: Vec<&str> = text.lines().filter(|l| l.trim_start().starts_with("0.")).collect();
    assert_eq!(rows.len(), 2, "{text}");
    assert!(rows[0].trim_start().starts_with("0.360  ~~"), "{text}");
    assert!(rows[1].trim_start().starts_with("0.280  ##"), "{text}");
    let map = json(&steadyhand(&[
        "workspace",
        "--reaches",
        "0.28:0.28:1",
        "--angles",
        "0:0:1",
        "--json",
    ]));
    assert_eq!(map["cells"][0]["outcome"], "judged", "{map}");
    assert_eq!(map["cells"][0]["judgement"]["verdict"], "stable", "{map}");
    for (args, message) in [
        (&["workspace", "fig4"][..], "no [arm]"),
        (&["workspace", "--reaches", "0:1:3"][..], "--reaches"),
        (&["workspace", "--angles", "-90:90:1000"][..], "COUNT"),
    ] {
        let out = steadyhand(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(message), "{args:?}: {err}");
    }
}
