//! A real-time loop thread: `SCHED_FIFO` at a priority, memory locked (`mlockall`), optionally
//! pinned to one CPU — what `--realtime[=PRIORITY]` and `--cpu N` ask of `serve`, `device` and
//! `demo`. A system that refuses is an error naming what it refused and why, never a silent
//! fallback to a normal thread (docs/BENCHMARKS.md has what it buys).

use std::fmt;

/// How the calling thread should run. The default is a normal thread (no change).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Realtime {
    /// `SCHED_FIFO` priority, 1..=99; none: the normal scheduler.
    pub priority: Option<u8>,
    /// The one CPU the thread may run on; none: any.
    pub cpu: Option<usize>,
}

/// The priority `--realtime` takes without a value: above the kernel's threaded interrupt
/// handlers' default of 50 is not what a haptic loop should claim, so just at it.
pub const DEFAULT_PRIORITY: u8 = 50;

/// What the system refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RealtimeError {
    /// A priority outside 1..=99.
    #[error("real-time priority {0} is outside 1..=99")]
    Priority(u8),
    /// `pthread_setschedparam(SCHED_FIFO)` failed.
    #[error(
        "cannot run the loop in real time: SCHED_FIFO priority {priority} refused ({reason}); \
         run as root, grant CAP_SYS_NICE or raise RLIMIT_RTPRIO (ulimit -r)"
    )]
    Scheduler {
        /// The priority asked for.
        priority: u8,
        /// The system's reason.
        reason: String,
    },
    /// `mlockall` failed.
    #[error(
        "cannot lock the loop's memory: mlockall refused ({0}); run as root, grant \
         CAP_IPC_LOCK or raise RLIMIT_MEMLOCK (ulimit -l)"
    )]
    LockMemory(String),
    /// `sched_setaffinity` failed or the CPU does not exist.
    #[error("cannot pin the loop to CPU {cpu}: {reason}")]
    Cpu {
        /// The CPU asked for.
        cpu: usize,
        /// Why not.
        reason: String,
    },
    /// Not a Linux system.
    #[error("real-time scheduling and CPU pinning are implemented for Linux only")]
    Unsupported,
}

impl Realtime {
    /// The pacer's spin window for a loop of `period` run this way: at a real-time priority
    /// [`crate::pacer::SPIN_WINDOW`] but at most [`crate::pacer::REALTIME_SPIN_SHARE`] of the
    /// period (the thread must yield between ticks), else [`crate::pacer::SPIN_WINDOW`].
    pub fn spin_window(&self, period: std::time::Duration) -> std::time::Duration {
        use crate::pacer::{REALTIME_SPIN_SHARE, SPIN_WINDOW};
        match self.priority {
            Some(_) => SPIN_WINDOW.min(period.mul_f64(REALTIME_SPIN_SHARE)),
            None => SPIN_WINDOW,
        }
    }

    /// Whether this asks for anything at all.
    pub fn is_requested(&self) -> bool {
        self.priority.is_some() || self.cpu.is_some()
    }

    /// Applies the settings to the calling thread (and locks the process's memory with a
    /// priority); returns what now runs, for the report.
    pub fn apply(&self) -> Result<RealtimeMode, RealtimeError> {
        if let Some(p) = self.priority
            && !(1..=99).contains(&p)
        {
            return Err(RealtimeError::Priority(p));
        }
        if !self.is_requested() {
            return Ok(RealtimeMode(*self));
        }
        imp::apply(self)?;
        Ok(RealtimeMode(*self))
    }
}

/// The mode a loop ran in, as reports name it: `normal`, `SCHED_FIFO 50, memory locked`,
/// `normal, CPU 1`, …
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RealtimeMode(pub Realtime);

impl fmt::Display for RealtimeMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0.priority {
            Some(p) => write!(f, "SCHED_FIFO {p}, memory locked")?,
            None => f.write_str("normal")?,
        }
        if let Some(cpu) = self.0.cpu {
            write!(f, ", CPU {cpu}")?;
        }
        Ok(())
    }
}

#[cfg(target_os = "linux")]
mod imp {
    use super::{Realtime, RealtimeError};

    fn last_error() -> String {
        std::io::Error::last_os_error().to_string()
    }

    pub(super) fn apply(r: &Realtime) -> Result<(), RealtimeError> {
        if let Some(cpu) = r.cpu {
            let online = std::thread::available_parallelism().map_or(1, usize::from);
            // SAFETY: sysconf has no preconditions.
            let configured = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
            if cpu >= libc::CPU_SETSIZE as usize || (configured > 0 && cpu >= configured as usize) {
                return Err(RealtimeError::Cpu {
                    cpu,
                    reason: format!("no such CPU (this machine has {online} online)"),
                });
            }
            // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET stays within it (cpu <
            // CPU_SETSIZE, checked above); pid 0 is the calling thread.
            let rc = unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            };
            if rc != 0 {
                return Err(RealtimeError::Cpu { cpu, reason: last_error() });
            }
        }
        if let Some(priority) = r.priority {
            let param = libc::sched_param { sched_priority: i32::from(priority) };
            // SAFETY: pthread_self is the calling thread; param is a valid sched_param.
            let rc = unsafe {
                libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param)
            };
            if rc != 0 {
                let reason = std::io::Error::from_raw_os_error(rc).to_string();
                return Err(RealtimeError::Scheduler { priority, reason });
            }
            // SAFETY: mlockall has no memory-safety preconditions.
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
                let reason = last_error();
                // Leave the thread as it was: no half-real-time loop.
                let normal = libc::sched_param { sched_priority: 0 };
                // SAFETY: as above.
                unsafe {
                    libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &normal)
                };
                return Err(RealtimeError::LockMemory(reason));
            }
        }
        Ok(())
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use super::{Realtime, RealtimeError};

    pub(super) fn apply(_: &Realtime) -> Result<(), RealtimeError> {
        Err(RealtimeError::Unsupported)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_normal_thread_is_left_alone_and_named() {
        let mode = Realtime::default().apply().unwrap();
        assert_eq!(mode.to_string(), "normal");
        let shown = RealtimeMode(Realtime { priority: Some(50), cpu: Some(1) }).to_string();
        assert_eq!(shown, "SCHED_FIFO 50, memory locked, CPU 1");
    }

    #[test]
    fn a_real_time_loop_spins_at_most_half_its_period() {
        use std::time::Duration;
        let rt = Realtime { priority: Some(50), cpu: None };
        assert_eq!(rt.spin_window(Duration::from_micros(1000)), Duration::from_micros(200));
        assert_eq!(rt.spin_window(Duration::from_micros(100)), Duration::from_micros(50));
        let normal = Realtime::default();
        assert_eq!(normal.spin_window(Duration::from_micros(100)), Duration::from_micros(200));
    }

    #[test]
    fn impossible_requests_are_errors_naming_them() {
        let err = Realtime { priority: Some(0), cpu: None }.apply().unwrap_err();
        assert_eq!(err, RealtimeError::Priority(0));
        let err = Realtime { priority: None, cpu: Some(100_000) }.apply().unwrap_err().to_string();
        assert!(err.contains("CPU 100000") && err.contains("no such CPU"), "{err}");
    }

    #[test]
    fn pinning_moves_the_thread_where_it_was_asked() {
        // CPU 0 always exists; the thread is then on it (pinning needs no privilege).
        std::thread::spawn(|| {
            let mode = Realtime { priority: None, cpu: Some(0) }.apply().unwrap();
            assert_eq!(mode.to_string(), "normal, CPU 0");
            // SAFETY: sched_getcpu has no preconditions.
            assert_eq!(unsafe { libc::sched_getcpu() }, 0);
        })
        .join()
        .unwrap();
    }
}
