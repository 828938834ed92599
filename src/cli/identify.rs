//! `steadyhand identify`: measure the device model (M̂, B̂) and print the `[model]` table
//! (docs/ARCHITECTURE.md, "Identification"). Without a file it drives the scenario's simulated
//! device with a force excitation (optionally read through a noisy sensor); with an MCAP
//! recording it fits what the recorded device did under the force it felt.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use steadyhand::identify::{Excitation, ExcitationKind, Identification, fit};
use steadyhand::record::Recording;
use steadyhand::runtime::{DeviceSpec, identify_simulated};

use super::args;

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Shape {
    /// A sum of log-spaced sines (Schroeder phases).
    Multisine,
    /// A linear frequency sweep.
    Chirp,
}

#[derive(Debug, Args)]
#[command(allow_negative_numbers = true)]
pub struct IdentifyArgs {
    /// An MCAP recording (`sim --record`, `device --record`) to fit instead of driving a device.
    recording: Option<PathBuf>,
    /// Scenario whose device is driven (preset or TOML file); nobody holds it.
    #[arg(long, default_value = "fig4")]
    scenario: String,
    /// Excitation shape.
    #[arg(long, value_enum, default_value_t = Shape::Multisine)]
    excitation: Shape,
    /// Largest excitation force per axis (N), held to the device's --max-force.
    #[arg(long, default_value_t = Excitation::default().amplitude)]
    amplitude: f64,
    /// Lowest excitation frequency (Hz).
    #[arg(long, default_value_t = Excitation::default().f_min)]
    f_min: f64,
    /// Highest excitation frequency (Hz).
    #[arg(long, default_value_t = Excitation::default().f_max)]
    f_max: f64,
    /// How long the device is driven (s).
    #[arg(long, default_value_t = Excitation::default().duration)]
    duration: f64,
    /// The device's force limit (N).
    #[arg(long, default_value_t = 20.0, value_parser = args::max_force)]
    max_force: f64,
    /// Standard deviation of the simulated position sensor's noise (m).
    #[arg(long, default_value_t = 0.0)]
    position_noise: f64,
    /// Standard deviation of the simulated velocity sensor's noise (m/s).
    #[arg(long, default_value_t = 0.0)]
    velocity_noise: f64,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the result as one JSON object instead of TOML.
    #[arg(long)]
    json: bool,
}

/// The fit of a recording: the device's velocity under the force it felt, F_h − α F_e(t − τ2).
fn from_recording(path: &std::path::Path) -> Result<Identification, Box<dyn std::error::Error>> {
    let trace = Recording::read(path)?.trace()?;
    let u: Vec<f64> = trace.f_h.iter().zip(&trace.f_e_recv).map(|(h, e)| h - e).collect();
    Ok(fit(trace.dt, trace.dof, &trace.v_m, &u)?)
}

pub fn run(args: IdentifyArgs) -> Result<(), Box<dyn std::error::Error>> {
    let id = match &args.recording {
        Some(path) => from_recording(path)?,
        None => {
            for (field, value) in [
                ("--position-noise", args.position_noise),
                ("--velocity-noise", args.velocity_noise),
            ] {
                if !(value.is_finite() && value >= 0.0) {
                    return Err(format!("{field} must be finite and ≥ 0, got {value}").into());
                }
            }
            let scenario = super::load_scenario(&args.scenario)?;
            let kind = match args.excitation {
                Shape::Multisine => ExcitationKind::Multisine,
                Shape::Chirp => ExcitationKind::Chirp,
            };
            let excitation = Excitation {
                kind,
                amplitude: args.amplitude,
                f_min: args.f_min,
                f_max: args.f_max,
                duration: args.duration,
            };
            let spec = DeviceSpec::new(args.max_force);
            let noise = (args.position_noise, args.velocity_noise);
            identify_simulated(&scenario, &excitation, spec, noise, args.seed)?
        }
    };
    if args.json {
        println!("{}", serde_json::to_string(&id)?);
    } else {
        print!("{}", id.model_toml());
    }
    Ok(())
}
