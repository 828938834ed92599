//! `steadyhand sim`: run a scenario in the deterministic simulator.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use clap::Args;
use steadyhand::record::SessionInfo;
use steadyhand::record::{BodyPath, Compression, write_shared_trace, write_trace};
use steadyhand::{CompensatorKind, Metrics, Scenario, simulate};

#[derive(Debug, Args)]
pub struct SimArgs {
    /// Preset name (see `steadyhand presets`) or path to a scenario TOML file.
    scenario: String,
    /// Compensator: none | smith | wave | tdpa | mmsp.
    #[arg(long, default_value = "mmsp", value_parser = parse_compensator)]
    compensator: CompensatorKind,
    /// Simulated time in seconds (default: the scenario's own).
    #[arg(long, value_name = "S", value_parser = super::args::sim_duration)]
    duration: Option<f64>,
    /// The classic Smith predictor's estimate of τ1 + τ2 in seconds (default: the scenario's,
    /// or τ1(0) + τ2(0)).
    #[arg(long, value_name = "S", value_parser = super::args::round_trip)]
    delay_estimate: Option<f64>,
    /// Write the whole trace as CSV to this file (a shared scenario: one file per user,
    /// `FILE.{user}.csv`).
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Print the metrics as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Record the whole trace to an MCAP file (one message per step on /device, /ve,
    /// /forces, /delays; log time = simulation time). `steadyhand inspect` reads it back. A
    /// shared scenario: each user's under /users/{i}/…, and a rigid world's scene on /scene
    /// (Foxglove SceneUpdate).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
}

pub fn parse_compensator(s: &str) -> Result<CompensatorKind, String> {
    s.parse().map_err(|e: steadyhand::ParamError| e.to_string())
}

pub fn run(args: SimArgs) -> Result<(), Box<dyn std::error::Error>> {
    let mut scenario = super::load_scenario(&args.scenario)?;
    if let Some(d) = args.duration {
        scenario.duration = d;
    }
    if let Some(e) = args.delay_estimate {
        scenario.baselines.smith.delay_estimate = Some(e);
    }
    scenario.validate()?;
    // Valid, but outside the paper's assumptions (a non-causal delay): said, then simulated.
    for warning in scenario.warnings() {
        eprintln!("warning: {warning}");
    }
    if scenario.is_shared() {
        return run_shared(&args, &scenario);
    }
    let trace = simulate(&scenario, args.compensator)?;
    if let Some(path) = &args.csv {
        let file =
            File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        trace
            .write_csv(BufWriter::new(file))
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    if let Some(path) = &args.record {
        let session = SessionInfo::simulation(&scenario, args.compensator)?;
        write_trace(path, &trace, &session, Compression::default())
            .map_err(|e| format!("cannot record to {}: {e}", path.display()))?;
    }
    let metrics = Metrics::of(&trace);
    if args.json {
        println!("{}", serde_json::to_string(&metrics)?);
    } else {
        println!(
            "scenario {} · compensator {} · {} s",
            scenario.name, args.compensator, scenario.duration
        );
        for (name, value, unit) in metrics.table() {
            println!("  {name:<24} {value:>14} {unit}");
        }
    }
    Ok(())
}

/// A shared scenario: every user in one world; one metrics table per user and the world's
/// line (target, energy books).
fn run_shared(args: &SimArgs, scenario: &Scenario) -> Result<(), Box<dyn std::error::Error>> {
    let run = steadyhand::physics::simulate(scenario, &[args.compensator])?;
    if let Some(path) = &args.record {
        let session = SessionInfo::simulation(scenario, args.compensator)?;
        let bodies: Vec<_> = run
            .bodies
            .iter()
            .map(|b| BodyPath { positions: &b.positions, rotations: &b.rotations })
            .collect();
        write_shared_trace(path, scenario, &run.users, &bodies, &session, Compression::default())
            .map_err(|e| format!("cannot record to {}: {e}", path.display()))?;
    }
    if let Some(path) = &args.csv {
        for (name, trace) in run.names.iter().zip(&run.users) {
            let path = super::trace::user_path(path, name);
            let file = File::create(&path)
                .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
            trace
                .write_csv(BufWriter::new(file))
                .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        }
    }
    let metrics: Vec<Metrics> = run.users.iter().map(Metrics::of).collect();
    if args.json {
        let users: Vec<_> = run
            .names
            .iter()
            .zip(&metrics)
            .map(|(name, m)| serde_json::json!({ "name": name, "metrics": m }))
            .collect();
        let energy = run.energy.as_ref().map(|e| {
            serde_json::json!({
                "entered": e.entered, "stored": e.stored,
                "dissipated": e.dissipated, "generated_max": e.generated_max,
                "burst_max": e.burst_max,
            })
        });
        let target = run.target_distance.map(|t| {
            serde_json::json!({
                "final_distance": t.final_distance, "min_distance": t.min_distance,
                "tolerance": t.tolerance, "reached": t.reached(),
            })
        });
        let out =
            serde_json::json!({ "users": users, "world": { "energy": energy, "target": target } });
        println!("{out}");
        return Ok(());
    }
    println!(
        "scenario {} · compensator {} · {} s · {} users · {} world",
        scenario.name,
        args.compensator,
        scenario.duration,
        run.users.len(),
        scenario.world.as_ref().map_or("probes", |w| w.kind())
    );
    for (name, m) in run.names.iter().zip(&metrics) {
        println!("  {name}");
        for (metric, value, unit) in m.table() {
            println!("    {metric:<24} {value:>14} {unit}");
        }
    }
    if let Some(t) = run.target_distance {
        println!(
            "  target: {:.3} m from it at the end (closest {:.3} m, tolerance {} m): {}",
            t.final_distance,
            t.min_distance,
            t.tolerance,
            if t.reached() { "reached" } else { "not reached" }
        );
    }
    if let Some(e) = &run.energy {
        println!(
            "  energy: {:.4} J entered, {:.4} J stored, {:.4} J dissipated; generated beyond \
             what entered {:.2e} J, largest burst {:.2e} J",
            e.entered.iter().sum::<f64>(),
            e.stored,
            e.dissipated,
            e.generated_max,
            e.burst_max
        );
    }
    Ok(())
}
