//! The baselines and the analysis from the command line: every compensator by name in `sim`,
//! `compare` and `margins`, and the `--delay-estimate` override.

use std::process::{Command, Output};

use steadyhand::CompensatorKind;

fn steadyhand(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_steadyhand")).args(args).output().expect("binary runs")
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

#[test]
fn sim_runs_every_compensator_by_name() {
    for kind in CompensatorKind::ALL {
        let out = json(&steadyhand(&[
            "sim",
            "fig4",
            "--compensator",
            kind.name(),
            "--duration",
            "3",
            "--json",
        ]));
        assert_eq!(out["steps"], 3000, "{kind}");
        for key in
            ["free_motion_force_rms", "felt_stiffness", "felt_stiffness_ratio", "energy_injected"]
        {
            assert!(out[key].as_f64().is_some_and(f64::is_finite), "{kind}: {key} = {}", out[key]);
        }
    }
    let bad = steadyhand(&["sim", "fig4", "--compensator", "smith-ish"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("none, smith, wave, tdpa, mmsp"));
}

#[test]
fn delay_estimate_override_reaches_the_smith_predictor() {
    let exact = json(&steadyhand(&["sim", "fig4", "--compensator", "smith", "--json"]));
    let wrong = json(&steadyhand(&[
        "sim",
        "fig4",
        "--compensator",
        "smith",
        "--delay-estimate",
        "0.25",
        "--json",
    ]));
    assert_eq!(exact["bounded"], true);
    assert_eq!(wrong["bounded"], false, "a 0.25 s estimate of a 1.5 s round trip destabilizes");
    // MMSP ignores it: it needs no estimate.
    let a = json(&steadyhand(&["sim", "fig4", "--json"]));
    let b = json(&steadyhand(&["sim", "fig4", "--delay-estimate", "0.25", "--json"]));
    assert_eq!(a, b);
}

#[test]
fn compare_prints_one_row_per_compensator() {
    let out = json(&steadyhand(&["compare", "fig4", "--duration", "8", "--json"]));
    let rows = out["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["compensator"].as_str().unwrap()).collect();
    assert_eq!(names, ["none", "smith", "wave", "tdpa", "mmsp"]);
    let metric = |name: &str, key: &str| {
        rows.iter().find(|r| r["compensator"] == name).unwrap()["metrics"][key].as_f64().unwrap()
    };
    assert!(metric("mmsp", "free_motion_force_rms") < metric("wave", "free_motion_force_rms"));
    assert!(metric("none", "force_ratio") > 10.0);

    let table = steadyhand(&["compare", "fig4", "--duration", "4", "--compensators", "wave,mmsp"]);
    assert!(table.status.success());
    let text = String::from_utf8(table.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("scenario fig4"), "{text}");
    assert!(lines[1].contains("free F") && lines[1].contains("x_m-x_e"), "{text}");
    assert!(lines[3].starts_with("wave") && lines[4].starts_with("mmsp"), "{text}");
    assert_eq!(lines.len(), 5, "{text}");
}

#[test]
fn margins_maps_the_model_error_plane() {
    let out = json(&steadyhand(&[
        "margins",
        "fig4",
        "--mass-ratios",
        "0.5:2:3",
        "--friction-ratios",
        "0.5:3:4",
        "--json",
    ]));
    let abscissa: Vec<f64> =
        out["abscissa"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(abscissa.len(), 12);
    assert_eq!(out["rows"].as_array().unwrap().len(), 3);
    assert_eq!(out["axes"], "model");
    // Row m̂/m = 1 (index 1), b̂/b = 0.5 … 3: stable at the lower ratios, unstable at b̂ = 3b.
    assert!(abscissa[4] < 0.0 && abscissa[7] > 0.0, "{abscissa:?}");

    let text = steadyhand(&[
        "margins",
        "fig4",
        "--mass-ratios",
        "0.5:2:3",
        "--friction-ratios",
        "0.5:3:4",
    ]);
    assert!(text.status.success());
    let text = String::from_utf8(text.stdout).unwrap();
    assert!(text.contains("Padé (4,4)") && text.contains("force input"), "{text}");
    assert!(text.lines().any(|l| l.trim_start().starts_with("1.000") && l.contains('#')), "{text}");

    let hand = json(&steadyhand(&[
        "margins",
        "fig4",
        "--hand-stiffness",
        "200",
        "--hand-damping",
        "2",
        "--delay",
        "0.2",
        "--order",
        "8",
        "--mass-ratios",
        "1:1:1",
        "--friction-ratios",
        "1:1:1",
        "--json",
    ]));
    assert!(hand["abscissa"][0].as_f64().unwrap() > 0.0, "a stiff hand at 0.2 s: {hand}");
    assert_eq!(hand["base"]["hand"]["stiffness"], 200.0);

    let refused = steadyhand(&["margins", "fig4", "--compensator", "wave"]);
    assert!(!refused.status.success());
    let bad_range = steadyhand(&["margins", "fig4", "--mass-ratios", "0:1:3"]);
    assert!(!bad_range.status.success());
}

#[test]
fn margins_maps_the_hand_estimate_of_operator_aware_mmsp() {
    let out = json(&steadyhand(&[
        "margins",
        "hand-contact",
        "--over",
        "hand",
        "--order",
        "8",
        "--stiffness-ratios",
        "0.01:1:3",
        "--damping-ratios",
        "1:1:1",
        "--json",
    ]));
    assert_eq!(out["axes"], "hand");
    let abscissa: Vec<f64> =
        out["abscissa"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    // K̂_h/K_h = 0.01, 0.1, 1 (B̂_h matched): next to no estimate is plain MMSP, unstable with
    // this hand; the matched estimate is stable.
    assert_eq!(abscissa.len(), 3);
    assert!(abscissa[0] > 0.0 && abscissa[2] < 0.0, "{abscissa:?}");
    let text =
        steadyhand(&["margins", "hand-contact", "--over", "hand", "--stiffness-ratios", "0.5:2:3"]);
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(text.status.success() && stdout.contains("K̂_h/K_h"), "{stdout}");
    // A scenario without a hand has no estimate to map: one line, no panic.
    let refused = steadyhand(&["margins", "fig4", "--over", "hand"]);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && stderr.contains("impedance hand"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}

#[test]
fn compare_judges_each_row_against_the_undelayed_loop_and_adds_the_aware_row() {
    let out = json(&steadyhand(&["compare", "hand-contact", "--json"]));
    let rows = out["rows"].as_array().unwrap();
    let verdict = |name: &str| {
        let row = rows.iter().find(|r| r["name"] == name).unwrap();
        row["judgement"]["verdict"].as_str().unwrap().to_owned()
    };
    assert_eq!(verdict("none"), "divergent");
    assert_eq!(verdict("mmsp"), "limit-cycle");
    assert_eq!(verdict("mmsp-aware"), "stable");
    assert_eq!(rows.last().unwrap()["compensator"], "mmsp");
    let table = steadyhand(&["compare", "hand-contact", "--compensators", "mmsp"]);
    let text = String::from_utf8(table.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[1].starts_with("compensator") && lines[1].contains("verdict"), "{text}");
    assert!(lines[3].starts_with("mmsp ") && lines[3].contains("limit-cycle"), "{text}");
    assert!(lines[4].starts_with("mmsp-aware") && lines[4].contains("stable"), "{text}");
}
