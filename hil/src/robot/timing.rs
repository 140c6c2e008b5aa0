//! Period keeping for the mock robot: absolute-deadline sleeping and a jitter record.
//!
//! `sleep_until` sleeps with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to shortly
//! before the deadline and spins the rest, so errors do not accumulate from cycle to cycle (each
//! deadline is `start + k · period`, never "now + period"). `std::time::Instant` is
//! CLOCK_MONOTONIC on Linux, so both clocks agree.

#![deny(clippy::undocumented_unsafe_blocks)]

use std::time::{Duration, Instant};

/// How long before the deadline the sleep ends and the spin begins.
const SPIN: Duration = Duration::from_micros(60);

/// Sleep until `deadline` (host monotonic time). Returns at or just after it.
pub fn sleep_until(deadline: Instant) {
    let now = Instant::now();
    if deadline <= now {
        return;
    }
    if deadline - now > SPIN {
        abs_sleep(deadline - SPIN, now);
    }
    while Instant::now() < deadline {
        std::hint::spin_loop();
    }
}

#[cfg(target_os = "linux")]
fn abs_sleep(until: Instant, now: Instant) {
    // Map the Instant onto a CLOCK_MONOTONIC timespec through the current reading of both.
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    if unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) } != 0 {
        std::thread::sleep(until.saturating_duration_since(now));
        return;
    }
    let ahead = until.saturating_duration_since(Instant::now());
    let total_ns = ts.tv_nsec as u128 + ahead.subsec_nanos() as u128;
    let target = libc::timespec {
        tv_sec: ts.tv_sec
            + ahead.as_secs() as libc::time_t
            + (total_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (total_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `target` is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &target,
                std::ptr::null_mut(),
            )
        };
        // EINTR: a signal woke us early; the absolute deadline stays valid, sleep again.
        if rc != libc::EINTR {
            break;
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn abs_sleep(until: Instant, now: Instant) {
    std::thread::sleep(until.saturating_duration_since(now));
}

/// Make the calling thread SCHED_FIFO at `priority` (1..=98). Needs CAP_SYS_NICE or an
/// RLIMIT_RTPRIO allowance; the error says why it was refused.
#[cfg(target_os = "linux")]
pub fn set_fifo(priority: i32) -> Result<(), FifoError> {
    if !(1..=98).contains(&priority) {
        return Err(FifoError::Priority(priority));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(FifoError::Refused(rc))
    }
}

/// Real-time scheduling is only implemented for Linux.
#[cfg(not(target_os = "linux"))]
pub fn set_fifo(_priority: i32) -> Result<(), FifoError> {
    Err(FifoError::Unsupported)
}

/// Why the thread did not get SCHED_FIFO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FifoError {
    /// The priority is outside 1..=98.
    #[error("priority {0} not in 1..=98")]
    Priority(i32),
    /// The kernel refused (errno; needs CAP_SYS_NICE or an RLIMIT_RTPRIO allowance).
    #[error("{}", std::io::Error::from_raw_os_error(*.0))]
    Refused(i32),
    /// Not Linux.
    #[error("SCHED_FIFO is only supported on Linux")]
    Unsupported,
}

/// Upper edges of the jitter histogram buckets, in µs (late = actual send − deadline).
pub const JITTER_EDGES_US: [u64; 9] = [5, 10, 20, 50, 100, 200, 500, 1000, 5000];

/// Record of send times: periods between consecutive sends and lateness against the deadline.
#[derive(Debug, Clone, Default)]
pub struct PeriodStats {
    /// Intervals between consecutive sends, in ns (bounded to `cap` entries).
    periods_ns: Vec<u64>,
    cap: usize,
    last: Option<Instant>,
    /// Count per lateness bucket (`JITTER_EDGES_US`, then one overflow bucket).
    pub late_histogram: [u64; JITTER_EDGES_US.len() + 1],
    /// Largest lateness, in ns.
    pub max_late_ns: u64,
    /// Number of sends.
    pub sends: u64,
}

/// Summary of [`PeriodStats`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodSummary {
    /// Number of intervals.
    pub intervals: usize,
    /// Median interval, in ms.
    pub median_ms: f64,
    /// 1st percentile of the interval, in ms.
    pub p1_ms: f64,
    /// 99th percentile, in ms.
    pub p99_ms: f64,
    /// 99.9th percentile, in ms.
    pub p999_ms: f64,
    /// Smallest, in ms.
    pub min_ms: f64,
    /// Largest, in ms.
    pub max_ms: f64,
}

impl PeriodStats {
    /// Keep at most `cap` intervals (the first `cap`).
    pub fn new(cap: usize) -> Self {
        Self {
            cap,
            ..Self::default()
        }
    }

    /// A datagram was sent at `at` for the cycle due at `deadline`.
    pub fn record(&mut self, deadline: Instant, at: Instant) {
        if let Some(l) = self.last {
            if self.periods_ns.len() < self.cap {
                self.periods_ns.push(at.duration_since(l).as_nanos() as u64);
            }
        }
        self.last = Some(at);
        self.sends += 1;
        let late = at.saturating_duration_since(deadline).as_nanos() as u64;
        self.max_late_ns = self.max_late_ns.max(late);
        let b = JITTER_EDGES_US
            .iter()
            .position(|&e| late < e * 1000)
            .unwrap_or(JITTER_EDGES_US.len());
        if let Some(c) = self.late_histogram.get_mut(b) {
            *c += 1;
        }
    }

    /// Percentiles of the intervals (None before two sends).
    pub fn summary(&self) -> Option<PeriodSummary> {
        if self.periods_ns.is_empty() {
            return None;
        }
        let mut v = self.periods_ns.clone();
        v.sort_unstable();
        let pct = |p: f64| {
            let i = ((v.len() - 1) as f64 * p).round() as usize;
            v.get(i).copied().unwrap_or(0) as f64 * 1e-6
        };
        Some(PeriodSummary {
            intervals: v.len(),
            median_ms: pct(0.5),
            p1_ms: pct(0.01),
            p99_ms: pct(0.99),
            p999_ms: pct(0.999),
            min_ms: pct(0.0),
            max_ms: pct(1.0),
        })
    }

    /// Human-readable report: period percentiles and the lateness histogram.
    pub fn report(&self) -> String {
        let mut s = String::new();
        match self.summary() {
            Some(p) => s.push_str(&format!(
                "period over {} intervals: median {:.4} ms, p1 {:.4}, p99 {:.4}, p99.9 {:.4}, min {:.4}, max {:.4} ms\n",
                p.intervals, p.median_ms, p.p1_ms, p.p99_ms, p.p999_ms, p.min_ms, p.max_ms
            )),
            None => s.push_str("period: fewer than two sends\n"),
        }
        s.push_str(&format!(
            "send lateness vs absolute deadline (max {:.1} µs):\n",
            self.max_late_ns as f64 * 1e-3
        ));
        let total = self.sends.max(1) as f64;
        let mut lo = 0;
        for (i, c) in self.late_histogram.iter().enumerate() {
            let label = match JITTER_EDGES_US.get(i) {
                Some(&hi) => format!("{lo:>5}..{hi:<5} µs"),
                None => format!("{lo:>5}..      µs"),
            };
            lo = JITTER_EDGES_US.get(i).copied().unwrap_or(lo);
            let bar = "#".repeat(((*c as f64 / total) * 50.0).ceil() as usize);
            s.push_str(&format!("  {label} {c:>8} {bar}\n"));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[ignore = "judges wall-clock lateness: make e2e-realtime"]
    fn sleep_until_is_not_early_and_not_very_late() {
        let start = Instant::now();
        let mut worst = Duration::ZERO;
        for k in 1..=200u32 {
            let d = start + Duration::from_micros(500) * k;
            sleep_until(d);
            let now = Instant::now();
            assert!(now >= d);
            worst = worst.max(now - d);
        }
        // Generous: a loaded 2-core VM may preempt us; only catch gross errors.
        assert!(
            worst < Duration::from_millis(50),
            "worst lateness {worst:?}"
        );
    }

    #[test]
    fn stats_percentiles() {
        let mut s = PeriodStats::new(100);
        let t0 = Instant::now();
        for k in 0..11u32 {
            let d = t0 + Duration::from_millis(1) * k;
            s.record(d, d + Duration::from_micros(u64::from(k)));
        }
        let p = s.summary().expect("summary");
        assert_eq!(p.intervals, 10);
        assert!((p.median_ms - 1.001).abs() < 1e-9);
        assert_eq!(s.late_histogram.iter().sum::<u64>(), 11);
        assert!(s.report().contains("median"));
    }
}
