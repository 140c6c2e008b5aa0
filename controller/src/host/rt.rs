//! Real-time set-up (DESIGN.md "RT set-up"): `mlockall`, `/dev/cpu_dma_latency` held at 0 for
//! the whole run (no deep C-states), SCHED_FIFO for the calling thread only, CPU affinity of that
//! thread only (the process and its helper threads stay on the housekeeping cores the unit file
//! gives them), pre-faulted stack.
//!
//! `--rt require` refuses to start without `--cpu` or when any step is not permitted; `try`
//! warns and carries on (e.g. without CAP_SYS_NICE / RLIMIT_RTPRIO on a development VM); `off`
//! does nothing.
#![allow(unsafe_code)]
#![deny(clippy::undocumented_unsafe_blocks)]

use std::fmt;
use std::io::Write as _;
use std::path::Path;

/// The PM QoS file whose open handle keeps every CPU out of deep idle states while it holds 0.
pub const DMA_LATENCY_PATH: &str = "/dev/cpu_dma_latency";

/// How hard to insist on real-time scheduling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RtMode {
    /// Every step must succeed, else exit.
    Require,
    /// Warn on failure and continue.
    Try,
    /// No RT set-up.
    Off,
}

impl std::str::FromStr for RtMode {
    type Err = RtError;
    fn from_str(s: &str) -> Result<Self, RtError> {
        match s {
            "require" => Ok(Self::Require),
            "try" => Ok(Self::Try),
            "off" => Ok(Self::Off),
            _ => Err(RtError::Mode(s.to_string())),
        }
    }
}

/// Why the real-time set-up refused to go on.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    /// `--rt` is not one of the modes.
    #[error("--rt must be require|try|off, not {0:?}")]
    Mode(String),
    /// `--priority` outside 1..=98.
    #[error("--priority must be in 1..=98 (below 99), not {0}")]
    Priority(i32),
    /// `--rt require` without `--cpu`: the RT thread must have its isolated core.
    #[error("--rt require needs --cpu (the isolated core of the RT thread)")]
    CpuRequired,
    /// A step failed under `--rt require`.
    #[error("--rt require: {step} failed: {source}")]
    Required {
        /// The step, e.g. "SCHED_FIFO priority 80".
        step: String,
        /// The OS error.
        source: std::io::Error,
    },
}

/// What was achieved.
#[derive(Clone, Debug, Default)]
pub struct RtReport {
    /// Memory locked.
    pub memory_locked: bool,
    /// SCHED_FIFO priority in effect, if any.
    pub fifo_priority: Option<i32>,
    /// CPU the thread is pinned to.
    pub cpu: Option<usize>,
    /// `/dev/cpu_dma_latency` is held at 0.
    pub dma_latency_held: bool,
    /// Steps that failed under `try`.
    pub warnings: Vec<String>,
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "rt: mlockall={} fifo={} cpu={} cpu_dma_latency={}",
            self.memory_locked,
            self.fifo_priority
                .map_or("no".to_string(), |p| p.to_string()),
            self.cpu.map_or("any".to_string(), |c| c.to_string()),
            if self.dma_latency_held { "0" } else { "no" }
        )?;
        for w in &self.warnings {
            write!(f, "; warning: {w}")?;
        }
        Ok(())
    }
}

fn outcome(
    mode: RtMode,
    report: &mut RtReport,
    what: &str,
    ok: std::io::Result<()>,
) -> Result<bool, RtError> {
    match ok {
        Ok(()) => Ok(true),
        Err(source) if mode == RtMode::Require => Err(RtError::Required {
            step: what.to_string(),
            source,
        }),
        Err(e) => {
            report.warnings.push(format!("{what}: {e}"));
            Ok(false)
        }
    }
}

/// Checks the options before any set-up: `--rt require` needs `--cpu`.
pub fn check_options(mode: RtMode, cpu: Option<usize>) -> Result<(), RtError> {
    if mode == RtMode::Require && cpu.is_none() {
        return Err(RtError::CpuRequired);
    }
    Ok(())
}

/// Opens `path` (normally [`DMA_LATENCY_PATH`]) and writes a 0 µs latency request (an `i32`);
/// the request holds while the returned file stays open, so keep it for the whole run. A
/// missing or unwritable file is a warning under `try` and an error under `require`; `off`
/// does nothing.
pub fn hold_dma_latency(
    mode: RtMode,
    path: &Path,
    report: &mut RtReport,
) -> Result<Option<std::fs::File>, RtError> {
    if mode == RtMode::Off {
        return Ok(None);
    }
    let held = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .and_then(|mut f| f.write_all(&0i32.to_ne_bytes()).map(|()| f));
    let what = format!("hold {} at 0", path.display());
    match held {
        Ok(f) => {
            report.dma_latency_held = true;
            Ok(Some(f))
        }
        Err(e) => {
            outcome(mode, report, &what, Err(e))?;
            Ok(None)
        }
    }
}

/// Locks all current and future pages (process-wide). Call once, early, before the RT thread
/// starts.
pub fn lock_memory(mode: RtMode, report: &mut RtReport) -> Result<(), RtError> {
    if mode == RtMode::Off {
        return Ok(());
    }
    // SAFETY: mlockall has no memory-safety preconditions; it only changes paging behaviour.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    let r = if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    };
    report.memory_locked = outcome(mode, report, "mlockall(MCL_CURRENT|MCL_FUTURE)", r)?;
    Ok(())
}

/// Makes the calling thread the RT thread: pins it to `cpu`, sets SCHED_FIFO at `priority`
/// (1..=98) and pre-faults `stack_bytes` of its stack. Call at the start of the RT thread, after
/// every helper thread has been spawned.
pub fn make_current_thread_rt(
    mode: RtMode,
    priority: i32,
    cpu: Option<usize>,
    report: &mut RtReport,
) -> Result<(), RtError> {
    if mode == RtMode::Off {
        return Ok(());
    }
    if !(1..=98).contains(&priority) {
        return Err(RtError::Priority(priority));
    }
    if let Some(c) = cpu {
        let r = pin(c);
        if outcome(mode, report, &format!("pin to CPU {c}"), r)? {
            report.cpu = Some(c);
        }
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `pthread_self()` is the calling thread; `param` is a valid, initialised struct that
    // outlives the call.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    let r = if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(rc))
    };
    if outcome(mode, report, &format!("SCHED_FIFO priority {priority}"), r)? {
        report.fifo_priority = Some(priority);
    }
    prefault_stack();
    Ok(())
}

fn pin(cpu: usize) -> std::io::Result<()> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("CPU {cpu} out of range"),
        ));
    }
    // SAFETY: cpu_set_t is plain data; zeroed is the empty set. CPU_SET writes inside the set
    // (cpu < CPU_SETSIZE checked above). pthread_setaffinity_np reads `size_of::<cpu_set_t>()`
    // bytes of it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::pthread_setaffinity_np(
            libc::pthread_self(),
            std::mem::size_of::<libc::cpu_set_t>(),
            &set,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(rc))
    }
}

/// Bytes of stack touched up front so the RT loop never page-faults on its stack (with
/// `MCL_FUTURE` the pages then stay resident).
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;

#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; PREFAULT_STACK_BYTES];
    // Volatile writes, one per page, so the optimiser cannot drop the touch.
    for i in (0..PREFAULT_STACK_BYTES).step_by(4096) {
        if let Some(b) = buf.get_mut(i) {
            // SAFETY: `b` is a valid, aligned, exclusive reference into `buf`.
            unsafe { std::ptr::write_volatile(b, 1) };
        }
    }
    std::hint::black_box(&buf);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rt_require_needs_a_cpu() {
        assert!(matches!(
            check_options(RtMode::Require, None),
            Err(RtError::CpuRequired)
        ));
        assert!(check_options(RtMode::Require, Some(1)).is_ok());
        assert!(check_options(RtMode::Try, None).is_ok());
    }

    #[test]
    fn dma_latency_is_held_at_zero_while_the_file_is_open() {
        let path = std::env::temp_dir().join(format!("lbr-dma-latency-{}", std::process::id()));
        std::fs::write(&path, b"").unwrap();
        let mut report = RtReport::default();
        let held = hold_dma_latency(RtMode::Require, &path, &mut report).unwrap();
        assert!(held.is_some() && report.dma_latency_held);
        assert_eq!(std::fs::read(&path).unwrap(), 0i32.to_ne_bytes());
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn missing_dma_latency_file_warns_under_try_and_fails_under_require() {
        let path = Path::new("/nonexistent/cpu_dma_latency");
        let mut report = RtReport::default();
        assert!(hold_dma_latency(RtMode::Try, path, &mut report)
            .unwrap()
            .is_none());
        assert_eq!(report.warnings.len(), 1);
        assert!(!report.dma_latency_held);
        assert!(hold_dma_latency(RtMode::Require, path, &mut report).is_err());
        assert!(hold_dma_latency(RtMode::Off, path, &mut report)
            .unwrap()
            .is_none());
    }
}
