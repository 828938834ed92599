//! `steadyhand sim`: run a scenario in the deterministic simulator.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use clap::Args;
use steadyhand::record::SessionInfo;
use steadyhand::record::{Compression, write_trace};
use steadyhand::{CompensatorKind, Metrics, simulate};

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
    /// Write the whole trace as CSV to this file.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Print the metrics as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Record the whole trace to an MCAP file (one message per step on /device, /ve,
    /// /forces, /delays; log time = simulation time). `steadyhand inspect` reads it back.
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
    let trace = simulate(&scenario, args.compensator)?;
    if let Some(path) = &args.csv {
        let file =
            File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        trace.write_csv(BufWriter::new(file))?;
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
