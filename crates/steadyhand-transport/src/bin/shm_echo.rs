//! `shm_echo`: echoes every frame it receives over a [`ShmLink`] back to the sender.
//!
//! A diagnostic and test helper (the iceoryx2 integration tests spawn it as the peer
//! process; benchmarks can use it as the bare-transport echo).
//!
//! ```text
//! shm_echo <service-prefix> [device|environment] [idle-exit-ms]
//! ```
//!
//! Defaults: role `environment`, exit after 10 000 ms without a frame. It prints `ready` on
//! stdout once its ports exist, and exits on the frame `quit`.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use steadyhand_transport::{Link, MAX_FRAME_LEN, ShmLink, Side};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(prefix) = args.first() else {
        eprintln!("usage: shm_echo <service-prefix> [device|environment] [idle-exit-ms]");
        return ExitCode::from(2);
    };
    let role = match args.get(1).map(String::as_str) {
        None | Some("environment") => Side::Environment,
        Some("device") => Side::Device,
        Some(other) => {
            eprintln!("shm_echo: unknown role {other:?} (device | environment)");
            return ExitCode::from(2);
        }
    };
    let idle_exit = match args.get(2).map(|s| s.parse::<u64>()) {
        None => Duration::from_secs(10),
        Some(Ok(ms)) => Duration::from_millis(ms),
        Some(Err(e)) => {
            eprintln!("shm_echo: bad idle-exit-ms: {e}");
            return ExitCode::from(2);
        }
    };
    let mut link = match ShmLink::open(role, prefix) {
        Ok(link) => link,
        Err(e) => {
            eprintln!("shm_echo: {e}");
            return ExitCode::FAILURE;
        }
    };
    println!("ready");
    // A closed stdout (parent gone) is no reason to stop echoing.
    let _ = std::io::stdout().flush();

    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut last_frame = Instant::now();
    while last_frame.elapsed() < idle_exit {
        match link.recv_timeout(&mut buf, Duration::from_millis(50)) {
            Ok(Some(n)) => {
                last_frame = Instant::now();
                if &buf[..n] == b"quit" {
                    return ExitCode::SUCCESS;
                }
                if let Err(e) = link.send(&buf[..n]) {
                    eprintln!("shm_echo: send: {e}");
                }
            }
            Ok(None) => {}
            Err(e) => {
                eprintln!("shm_echo: receive: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}
