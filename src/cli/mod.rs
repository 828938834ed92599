//! Subcommands of the `steadyhand` program.

mod args;
mod compare;
mod demo;
mod device;
mod identify;
mod inspect;
mod keygen;
mod live;
mod margins;
mod presets;
mod serve;
mod sim;
mod trace;
mod workspace;

use std::sync::atomic::{AtomicBool, Ordering};

use clap::{Parser, Subcommand};

/// steadyhand: stable force feedback over delayed networks (master-model-based Smith
/// predictor).
#[derive(Debug, Parser)]
#[command(name = "steadyhand", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
    /// On an error, print the full detail after the one-line message (e.g. the TOML parser's
    /// report with the offending line marked).
    #[arg(long, global = true)]
    pub verbose: bool,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate a scenario (preset name or TOML file) and print its metrics.
    Sim(sim::SimArgs),
    /// Simulate a scenario under several compensators and print one table of stability,
    /// transparency and energy metrics.
    Compare(compare::CompareArgs),
    /// Measure the device model (M̂, B̂) by driving the device with a known force (or from an
    /// MCAP recording) and print the `[model]` table with 95 % intervals.
    Identify(identify::IdentifyArgs),
    /// Stability map of the linearized loop over model errors (m̂/m, b̂/b), paper figure 7.
    Margins(margins::MarginsArgs),
    /// Run a scenario on the 2-link arm from every pose of a grid over its workspace and map
    /// the verdicts (stable / limit cycle / divergent).
    Workspace(workspace::WorkspaceArgs),
    /// List the built-in scenarios, or print one as TOML.
    Presets(presets::PresetsArgs),
    /// Run the VE node: the compensator's VE half and the scenario's virtual environment.
    Serve(serve::ServeArgs),
    /// Run a simulated haptic device node against a VE node.
    Device(device::DeviceArgs),
    /// A live networked session on this machine: `serve` as a child process and a simulated
    /// device against it, with emulated delay.
    Demo(demo::DemoArgs),
    /// Write a static key pair for authenticated sessions (`--key` / `--peer-key`).
    Keygen(keygen::KeygenArgs),
    /// Read an MCAP recording: channels, message counts, time range and the metrics
    /// recomputed from the recorded trace; `--csv` exports it.
    Inspect(inspect::InspectArgs),
}

/// Set by Ctrl-C / SIGTERM: live loops stop, say Bye and print their report.
static STOP: AtomicBool = AtomicBool::new(false);

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<(), Box<dyn std::error::Error>> {
    if matches!(cli.command, Command::Serve(_) | Command::Device(_) | Command::Demo(_)) {
        // A second signal kills the process the usual way.
        ctrlc::set_handler(|| {
            if STOP.swap(true, Ordering::Relaxed) {
                std::process::exit(130);
            }
        })?;
    }
    if let Command::Serve(args) = &cli.command
        && args.exit_on_stdin_eof
    {
        // Whoever started this node holds the other end of stdin: its end is our end.
        std::thread::spawn(|| {
            let _ = std::io::copy(&mut std::io::stdin().lock(), &mut std::io::sink());
            STOP.store(true, Ordering::Relaxed);
        });
    }
    match cli.command {
        Command::Sim(args) => sim::run(args),
        Command::Compare(args) => compare::run(args),
        Command::Margins(args) => margins::run(args),
        Command::Identify(args) => identify::run(args),
        Command::Workspace(args) => workspace::run(args),
        Command::Presets(args) => presets::run(args),
        Command::Serve(args) => serve::run(args, &STOP),
        Command::Device(args) => device::run(args, &STOP),
        Command::Demo(args) => demo::run(args, &STOP),
        Command::Inspect(args) => inspect::run(args),
        Command::Keygen(args) => keygen::run(args),
    }
}

/// A scenario from a preset name, or from a TOML file when the argument names one.
pub fn load_scenario(spec: &str) -> Result<steadyhand::Scenario, Box<dyn std::error::Error>> {
    let path = std::path::Path::new(spec);
    if spec.ends_with(".toml") || path.is_file() {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("cannot read scenario file {spec}: {e}"))?;
        steadyhand::Scenario::from_toml_str(&text)
            .map_err(|error| ScenarioFileError { file: spec.to_owned(), error }.into())
    } else {
        Ok(steadyhand::Scenario::preset(spec)?)
    }
}

/// A scenario file that does not parse or validate: one line, the file's name first
/// (`mine.toml: line 12, key `device.mass`: invalid type: …`).
#[derive(Debug)]
pub struct ScenarioFileError {
    file: String,
    error: steadyhand::ParamError,
}

impl std::fmt::Display for ScenarioFileError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.file, self.error)
    }
}

impl std::error::Error for ScenarioFileError {}

/// The detail `--verbose` prints after the one-line message of `error`, if it has any: for a
/// TOML error in a scenario file, the parser's full report.
pub fn verbose_detail<'e>(error: &'e (dyn std::error::Error + 'static)) -> Option<&'e str> {
    match &error.downcast_ref::<ScenarioFileError>()?.error {
        steadyhand::ParamError::Toml(toml) => Some(toml.detail()),
        _ => None,
    }
}
