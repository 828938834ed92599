//! `steadyhand compare`: one scenario, every compensator, one table.

use clap::Args;
use steadyhand::CompensatorKind;
use steadyhand::compare::compare;

use super::sim::parse_compensator;

#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Preset name (see `steadyhand presets`) or path to a scenario TOML file.
    scenario: String,
    /// Compensators to compare, comma-separated (default: all, none,smith,wave,tdpa,mmsp).
    #[arg(long, value_delimiter = ',', value_parser = parse_compensator)]
    compensators: Vec<CompensatorKind>,
    /// Simulated time in seconds (default: the scenario's own).
    #[arg(long, value_name = "S", value_parser = super::args::sim_duration)]
    duration: Option<f64>,
    /// The classic Smith predictor's estimate of τ1 + τ2 in seconds (default: the scenario's,
    /// or τ1(0) + τ2(0)).
    #[arg(long, value_name = "S", value_parser = super::args::round_trip)]
    delay_estimate: Option<f64>,
    /// Print the comparison as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: CompareArgs) -> Result<(), Box<dyn std::error::Error>> {
    let mut scenario = super::load_scenario(&args.scenario)?;
    if let Some(d) = args.duration {
        scenario.duration = d;
    }
    if let Some(e) = args.delay_estimate {
        scenario.baselines.smith.delay_estimate = Some(e);
    }
    let kinds = if args.compensators.is_empty() {
        CompensatorKind::ALL.to_vec()
    } else {
        args.compensators
    };
    let comparison = compare(&scenario, &kinds)?;
    if args.json {
        println!("{}", serde_json::to_string(&comparison)?);
    } else {
        println!("{}", comparison.report());
    }
    Ok(())
}
