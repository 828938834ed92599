//! `steadyhand workspace`: a scenario on the 2-link arm started from every pose of a grid over
//! the arm's workspace, each run judged against its zero-delay reference (stable / limit cycle
//! / divergent), with the arm's apparent mass at each reach.

use clap::Args;
use steadyhand::CompensatorKind;
use steadyhand::verdict::Verdict;
use steadyhand::workspace::{PoseOutcome, WorkspaceMap, workspace_map};

use super::args;
use super::sim::parse_compensator;

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct WorkspaceArgs {
    /// Preset name or scenario TOML file with an `[arm]` (e.g. `arm2`).
    #[arg(default_value = "arm2")]
    scenario: String,
    /// Compensator of every run.
    #[arg(long, default_value = "mmsp", value_parser = parse_compensator)]
    compensator: CompensatorKind,
    /// The handle's distance from the base, LOW:HIGH:COUNT (m), linearly spaced.
    #[arg(long, default_value = "0.12:0.39:10", value_parser = parse_reaches)]
    reaches: Values,
    /// The handle's angle about the base, LOW:HIGH:COUNT (degrees), linearly spaced.
    #[arg(long, default_value = "-90:90:9", value_parser = parse_angles, allow_hyphen_values = true)]
    angles: Values,
    /// Print the map as one JSON object.
    #[arg(long)]
    json: bool,
}

/// A grid axis parsed from LOW:HIGH:COUNT.
#[derive(Debug, Clone)]
struct Values(Vec<f64>);

fn parse_reaches(s: &str) -> Result<Values, String> {
    args::reaches(s).map(Values)
}

fn parse_angles(s: &str) -> Result<Values, String> {
    args::angles(s).map(Values)
}

/// One character per cell: `#` stable, `~` limit cycle, `!` divergent, `-` no contact, ` ` out
/// of reach.
fn symbol(outcome: &PoseOutcome) -> char {
    match outcome {
        PoseOutcome::OutOfReach => ' ',
        PoseOutcome::NoContact => '-',
        PoseOutcome::Judged { judgement } => match judgement.verdict {
            Verdict::Stable => '#',
            Verdict::LimitCycle => '~',
            Verdict::Divergent => '!',
        },
    }
}

fn print_map(map: &WorkspaceMap) {
    println!(
        "scenario {} · {} · constant model M̂ = {} kg, B̂ = {} N s/m",
        map.scenario, map.compensator, map.model.0, map.model.1
    );
    println!("'#' stable, '~' limit cycle, '!' divergent, '-' no contact, ' ' out of reach");
    let first = map.angles.first().map_or(0.0, |a| a.to_degrees());
    let last = map.angles.last().map_or(0.0, |a| a.to_degrees());
    println!("reach [m]  angle {first:.0}° … {last:.0}°   apparent mass [kg]");
    for (r, reach) in map.reaches.iter().enumerate().rev() {
        let row: String = (0..map.angles.len()).map(|a| symbol(&map.cell(r, a).outcome)).collect();
        let mass = (0..map.angles.len())
            .find_map(|a| map.cell(r, a).apparent_mass)
            .map_or(String::new(), |(lo, hi)| format!("{lo:.3} … {hi:.3}"));
        println!("   {reach:.3}  {row}   {mass}");
    }
    let judged: Vec<_> = map
        .cells
        .iter()
        .filter_map(|c| match c.outcome {
            PoseOutcome::Judged { judgement } => Some(judgement.verdict),
            _ => None,
        })
        .collect();
    let stable = judged.iter().filter(|v| **v == Verdict::Stable).count();
    println!("stable at {stable} of {} poses in contact", judged.len());
}

pub fn run(args: WorkspaceArgs) -> Result<(), Box<dyn std::error::Error>> {
    let scenario = super::load_scenario(&args.scenario)?;
    let map = workspace_map(&scenario, args.compensator, &args.reaches.0, &args.angles.0)?;
    if args.json {
        println!("{}", serde_json::to_string(&map)?);
    } else {
        print_map(&map);
    }
    Ok(())
}
