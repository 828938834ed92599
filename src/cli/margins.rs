//! `steadyhand margins`: where in the (m̂/m, b̂/b) plane the linearized loop is stable (paper
//! figure 7), with the paper's force input or an impedance hand; or, with `--over hand`, where
//! in the (K̂_h/K_h, B̂_h/B_h) plane of operator-aware MMSP's hand estimate.

use clap::Args;
use steadyhand::CompensatorKind;
use steadyhand::analysis::{DelayApproximation, HandImpedance, LinearLoop, MapAxes, StabilityMap};

use super::args;
use super::sim::parse_compensator;

#[derive(Debug, Args)]
pub struct MarginsArgs {
    /// Preset name or scenario TOML file: device, coupling, probe, first wall (taken as always
    /// in contact), delays at t = 0 and, for an impedance operator, the hand.
    scenario: String,
    /// Scheme to analyse: none | smith | mmsp.
    #[arg(long, default_value = "mmsp", value_parser = parse_compensator)]
    compensator: CompensatorKind,
    /// Round-trip delay τ1 + τ2 in seconds (default: the scenario's at t = 0).
    #[arg(long, value_name = "S", value_parser = args::round_trip)]
    delay: Option<f64>,
    /// The classic Smith predictor's delay estimate (s), for `--compensator smith`.
    #[arg(long, value_name = "S", value_parser = args::round_trip)]
    delay_estimate: Option<f64>,
    /// Order of the delay approximation (the paper: 4).
    #[arg(long, default_value_t = 4, value_parser = args::order)]
    order: usize,
    /// Use the paper's formula ((1 − sτ/2n)/(1 + sτ/2n))ⁿ instead of the (n, n) Padé approximant.
    #[arg(long)]
    cascade: bool,
    /// m̂/m range as LOW:HIGH:COUNT, log-spaced.
    #[arg(long, default_value = "0.25:4:25", value_parser = parse_range)]
    mass_ratios: Ratios,
    /// b̂/b range as LOW:HIGH:COUNT, log-spaced.
    #[arg(long, default_value = "0.25:4:49", value_parser = parse_range)]
    friction_ratios: Ratios,
    /// What to vary: `model` (m̂/m, b̂/b; MMSP keeps the scenario's hand estimate, if any) or
    /// `hand` (MMSP's hand estimate K̂_h/K_h, B̂_h/B_h against the hand; needs an impedance
    /// hand, from the scenario or `--hand-stiffness`).
    #[arg(long, default_value = "model", value_parser = parse_axes)]
    over: MapAxes,
    /// K̂_h/K_h range as LOW:HIGH:COUNT, log-spaced, for `--over hand`.
    #[arg(long, default_value = "0.25:4:25", value_parser = parse_range)]
    stiffness_ratios: Ratios,
    /// B̂_h/B_h range as LOW:HIGH:COUNT, log-spaced, for `--over hand`.
    #[arg(long, default_value = "0.25:4:49", value_parser = parse_range)]
    damping_ratios: Ratios,
    /// Operator hand stiffness K_h (N/m): analyse with an impedance hand instead of a pure
    /// force input (overrides the scenario's operator).
    #[arg(long, value_name = "N/M", value_parser = args::hand_stiffness)]
    hand_stiffness: Option<f64>,
    /// Operator hand damping B_h (N·s/m), with `--hand-stiffness` (default 0).
    #[arg(long, value_name = "NS/M", value_parser = args::hand_damping)]
    hand_damping: Option<f64>,
    /// Analyse the paper's pure force input even if the scenario's operator is a hand.
    #[arg(long, conflicts_with_all = ["hand_stiffness", "hand_damping"])]
    force_input: bool,
    /// Print the map as one JSON object.
    #[arg(long)]
    json: bool,
}

/// Log-spaced ratios parsed from LOW:HIGH:COUNT.
#[derive(Debug, Clone)]
struct Ratios(Vec<f64>);

fn parse_range(s: &str) -> Result<Ratios, String> {
    args::model_ratios(s).map(Ratios)
}

fn parse_axes(s: &str) -> Result<MapAxes, String> {
    s.parse().map_err(|e: steadyhand::ParamError| e.to_string())
}

pub fn run(args: MarginsArgs) -> Result<(), Box<dyn std::error::Error>> {
    let mut scenario = super::load_scenario(&args.scenario)?;
    if let Some(e) = args.delay_estimate {
        scenario.baselines.smith.delay_estimate = Some(e);
    }
    let mut lp = LinearLoop::from_scenario(&scenario)?;
    if let Some(t) = args.delay {
        lp.round_trip = t;
    }
    if args.force_input {
        lp.hand = None;
    } else if args.hand_stiffness.is_some() || args.hand_damping.is_some() {
        lp.hand = Some(HandImpedance {
            stiffness: args.hand_stiffness.unwrap_or(0.0),
            damping: args.hand_damping.unwrap_or(0.0),
        });
    }
    let approx = if args.cascade {
        DelayApproximation::Cascade { order: args.order }
    } else {
        DelayApproximation::Pade { order: args.order }
    };
    let (rows, columns) = match args.over {
        MapAxes::Model => (&args.mass_ratios.0, &args.friction_ratios.0),
        MapAxes::Hand => (&args.stiffness_ratios.0, &args.damping_ratios.0),
    };
    let map = StabilityMap::over(&lp, args.compensator, approx, args.over, rows, columns)?;
    if args.json {
        println!("{}", serde_json::to_string(&map)?);
        return Ok(());
    }
    print_map(&scenario.name, &map);
    Ok(())
}

fn print_map(name: &str, map: &StabilityMap) {
    let lp = &map.base;
    let mut input = match lp.hand {
        None => "force input F_h (paper)".to_owned(),
        Some(h) => format!("impedance hand K_h = {} N/m, B_h = {} N s/m", h.stiffness, h.damping),
    };
    if let (MapAxes::Model, Some(h)) = (map.axes, lp.hand_estimate) {
        input.push_str(&format!(
            " · hand estimate K̂_h = {} N/m, B̂_h = {} N s/m",
            h.stiffness, h.damping
        ));
    }
    let approx = match map.approximation {
        DelayApproximation::Pade { order } => format!("Padé ({order},{order})"),
        DelayApproximation::Cascade { order } => format!("cascade of {order} first-order sections"),
    };
    println!(
        "scenario {name} · {} · T = τ1 + τ2 = {} s · {approx} · {input}",
        map.compensator, lp.round_trip
    );
    println!(
        "m = {} kg, b = {} N s/m · '#' stable, '.' unstable · the delay approximation is \
         faithful below about {:.3} rad/s",
        lp.device.mass,
        lp.device.friction,
        map.approximation.order() as f64 / lp.round_trip.max(f64::MIN_POSITIVE)
    );
    let (row_label, column_label) = map.axes.labels();
    println!(
        "{row_label:>8}  {column_label} → {:.3} … {:.3}",
        map.columns[0],
        map.columns[map.columns.len() - 1]
    );
    for i in (0..map.rows.len()).rev() {
        let row: String =
            (0..map.columns.len()).map(|j| if map.stable_at(i, j) { '#' } else { '.' }).collect();
        println!("{:>8.3}  {row}", map.rows[i]);
    }
    println!("stable share of the grid: {:.1} %", 100.0 * map.stable_fraction());
}
