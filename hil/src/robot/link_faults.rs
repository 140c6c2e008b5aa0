//! Seeded fault injection on the FRI link of the mock robot.
//!
//! Applied to datagrams the robot sends (monitoring) and, for loss, to datagrams it receives
//! (commands). Every decision comes from one ChaCha8 stream seeded by [`FaultConfig::seed`], so a
//! run is reproducible for a given seed and datagram sequence. Faults: loss %,
//! delay + jitter, duplication, reordering, corrupted bytes, late start. Times here are host
//! monotonic ([`std::time::Instant`]); they never enter the simulated robot clock.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::robot::config_error::InvalidConfig;

/// Fault settings; all zero = a perfect link.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Seed of the fault random stream.
    pub seed: u64,
    /// Probability that a sent monitoring datagram is dropped, in % (0..=100).
    pub loss_pct: f64,
    /// Probability that a received command datagram is dropped, in % (0..=100).
    pub incoming_loss_pct: f64,
    /// Fixed delay added to every sent datagram, in ms.
    pub delay_ms: f64,
    /// Uniform random extra delay 0..jitter added to every sent datagram, in ms. The link stays
    /// first-in first-out: a datagram is never delivered before the one sent ahead of it
    /// (reordering is `reorder_pct`'s fault, not jitter's).
    pub jitter_ms: f64,
    /// Probability that a sent datagram is sent twice, in %.
    pub duplicate_pct: f64,
    /// Probability that a sent datagram is held back and sent after the next one, in %.
    pub reorder_pct: f64,
    /// Probability that one random byte of a sent datagram is flipped, in %.
    pub corrupt_pct: f64,
    /// The robot starts sending only this long after start, in ms.
    pub late_start_ms: f64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            loss_pct: 0.0,
            incoming_loss_pct: 0.0,
            delay_ms: 0.0,
            jitter_ms: 0.0,
            duplicate_pct: 0.0,
            reorder_pct: 0.0,
            corrupt_pct: 0.0,
            late_start_ms: 0.0,
        }
    }
}

impl FaultConfig {
    /// Check ranges: percentages in 0..=100, times ≥ 0 and finite.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        for (name, v) in [
            ("loss_pct", self.loss_pct),
            ("incoming_loss_pct", self.incoming_loss_pct),
            ("duplicate_pct", self.duplicate_pct),
            ("reorder_pct", self.reorder_pct),
            ("corrupt_pct", self.corrupt_pct),
        ] {
            if !(0.0..=100.0).contains(&v) {
                return Err(InvalidConfig(format!(
                    "faults.{name} = {v} is not in 0..=100 %"
                )));
            }
        }
        for (name, v) in [
            ("delay_ms", self.delay_ms),
            ("jitter_ms", self.jitter_ms),
            ("late_start_ms", self.late_start_ms),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(InvalidConfig(format!(
                    "faults.{name} = {v} must be finite and ≥ 0 ms"
                )));
            }
        }
        Ok(())
    }

    /// Whether any fault is configured.
    pub fn is_active(&self) -> bool {
        *self
            != Self {
                seed: self.seed,
                ..Self::default()
            }
    }
}

/// Counters of what the injector did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultCounters {
    /// Sent datagrams dropped.
    pub dropped: u64,
    /// Received datagrams dropped.
    pub dropped_incoming: u64,
    /// Extra copies sent.
    pub duplicated: u64,
    /// Datagrams held back behind the next one.
    pub reordered: u64,
    /// Datagrams with a flipped byte.
    pub corrupted: u64,
}

impl FaultCounters {
    /// The counters in words.
    pub fn text(&self) -> String {
        format!(
            "{} sent datagrams dropped, {} received dropped, {} duplicated, {} reordered, {} \
             corrupted",
            self.dropped, self.dropped_incoming, self.duplicated, self.reordered, self.corrupted
        )
    }
}

/// Applies [`FaultConfig`] to a stream of datagrams; owns the queue of delayed datagrams.
#[derive(Debug)]
pub struct FaultInjector {
    cfg: FaultConfig,
    rng: ChaCha8Rng,
    /// Datagrams waiting to be sent, with their due time, sorted by insertion.
    queue: VecDeque<(Instant, Vec<u8>)>,
    /// A datagram held back for reordering; released after the next one.
    held: Option<Vec<u8>>,
    /// Due time of the datagram queued last: the next one is not due before it.
    last_due: Option<Instant>,
    /// What was done so far.
    pub counters: FaultCounters,
}

impl FaultInjector {
    /// A new injector.
    pub fn new(cfg: FaultConfig) -> Self {
        Self {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            queue: VecDeque::new(),
            held: None,
            last_due: None,
            counters: FaultCounters::default(),
        }
    }

    /// The settings in force.
    pub fn config(&self) -> &FaultConfig {
        &self.cfg
    }

    /// Replace the settings (the random stream continues).
    pub fn set_config(&mut self, cfg: FaultConfig) {
        self.cfg = cfg;
    }

    /// Time after start before which nothing is sent.
    pub fn late_start(&self) -> Duration {
        Duration::from_secs_f64(self.cfg.late_start_ms * 1e-3)
    }

    fn chance(&mut self, pct: f64) -> bool {
        pct > 0.0 && self.rng.random::<f64>() * 100.0 < pct
    }

    /// Whether a received datagram is to be dropped.
    pub fn drop_incoming(&mut self) -> bool {
        let d = self.chance(self.cfg.incoming_loss_pct);
        if d {
            self.counters.dropped_incoming += 1;
        }
        d
    }

    /// Hand a datagram to the link at `now`; it is queued (possibly changed, twice, or not at all).
    pub fn submit(&mut self, now: Instant, mut bytes: Vec<u8>) {
        if self.chance(self.cfg.loss_pct) {
            self.counters.dropped += 1;
            return;
        }
        if !bytes.is_empty() && self.chance(self.cfg.corrupt_pct) {
            let i = self.rng.random_range(0..bytes.len());
            let flip: u8 = self.rng.random_range(1..=255);
            if let Some(b) = bytes.get_mut(i) {
                *b ^= flip;
            }
            self.counters.corrupted += 1;
        }
        let jitter = if self.cfg.jitter_ms > 0.0 {
            self.rng.random::<f64>() * self.cfg.jitter_ms
        } else {
            0.0
        };
        // One path, one queue: jitter delays a datagram, and the ones behind it wait for it
        // (a switched link is FIFO). Without this, datagrams submitted back to back (the
        // robot catching up after a host stall) overtook each other, and the client dropped
        // the older one as reordered: a loss the link settings did not ask for.
        let drawn = now + Duration::from_secs_f64((self.cfg.delay_ms + jitter) * 1e-3);
        let due = self.last_due.map_or(drawn, |last| drawn.max(last));
        self.last_due = Some(due);
        let duplicate = self.chance(self.cfg.duplicate_pct);
        if self.held.is_none() && self.chance(self.cfg.reorder_pct) {
            self.counters.reordered += 1;
            self.held = Some(bytes);
            return;
        }
        if duplicate {
            self.counters.duplicated += 1;
            self.queue.push_back((due, bytes.clone()));
        }
        self.queue.push_back((due, bytes));
        if let Some(h) = self.held.take() {
            self.queue.push_back((due, h));
        }
    }

    /// Datagrams due at `now`, in queue order (delivered at most once).
    pub fn due(&mut self, now: Instant, out: &mut Vec<Vec<u8>>) {
        let mut timed = Vec::new();
        self.due_timed(now, &mut timed);
        out.extend(timed.into_iter().map(|(_, b)| b));
    }

    /// Datagrams due at `now` with their due times, in queue order (delivered at most once).
    pub fn due_timed(&mut self, now: Instant, out: &mut Vec<(Instant, Vec<u8>)>) {
        // Jitter can make a later datagram due earlier: deliver everything due, in order.
        let mut i = 0;
        while i < self.queue.len() {
            if self.queue.get(i).is_some_and(|(t, _)| *t <= now) {
                if let Some(d) = self.queue.remove(i) {
                    out.push(d);
                }
            } else {
                i += 1;
            }
        }
    }

    /// Earliest due time of a queued datagram.
    pub fn next_due(&self) -> Option<Instant> {
        self.queue.iter().map(|(t, _)| *t).min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cfg: FaultConfig, n: usize) -> (Vec<Vec<u8>>, FaultCounters) {
        let mut f = FaultInjector::new(cfg);
        let t0 = Instant::now();
        let mut out = Vec::new();
        for i in 0..n {
            f.submit(t0, vec![(i % 256) as u8, (i / 256) as u8]);
        }
        f.due(t0 + Duration::from_secs(1), &mut out);
        (out, f.counters)
    }

    #[test]
    fn perfect_link_passes_everything_in_order() {
        let (out, c) = run(FaultConfig::default(), 1000);
        assert_eq!(out.len(), 1000);
        assert!(out
            .windows(2)
            .all(|w| (w[0][1], w[0][0]) < (w[1][1], w[1][0])));
        assert_eq!(c, FaultCounters::default());
    }

    #[test]
    fn loss_rate_close_to_setting_and_seeded() {
        let cfg = FaultConfig {
            loss_pct: 20.0,
            seed: 7,
            ..FaultConfig::default()
        };
        let (a, ca) = run(cfg, 10_000);
        let (b, _) = run(cfg, 10_000);
        assert_eq!(a, b, "same seed, same result");
        let rate = ca.dropped as f64 / 10_000.0;
        assert!((rate - 0.2).abs() < 0.02, "loss rate {rate}");
    }

    #[test]
    fn duplicate_reorder_corrupt_happen() {
        let cfg = FaultConfig {
            duplicate_pct: 10.0,
            reorder_pct: 10.0,
            corrupt_pct: 10.0,
            ..FaultConfig::default()
        };
        let (out, c) = run(cfg, 2000);
        assert!(
            c.duplicated > 100 && c.reordered > 100 && c.corrupted > 100,
            "{c:?}"
        );
        // Held-back datagrams are released after the next, so nothing is lost except possibly the last.
        assert!(out.len() as u64 + 1 >= 2000 + c.duplicated);
        let out_of_order = out
            .windows(2)
            .filter(|w| (w[0][1], w[0][0]) > (w[1][1], w[1][0]))
            .count();
        assert!(out_of_order > 50);
    }

    #[test]
    fn delay_holds_datagrams_back() {
        let mut f = FaultInjector::new(FaultConfig {
            delay_ms: 5.0,
            ..FaultConfig::default()
        });
        let t0 = Instant::now();
        f.submit(t0, vec![1]);
        let mut out = Vec::new();
        f.due(t0 + Duration::from_millis(4), &mut out);
        assert!(out.is_empty());
        f.due(t0 + Duration::from_millis(5), &mut out);
        assert_eq!(out, vec![vec![1]]);
    }

    #[test]
    fn jitter_never_reorders_even_back_to_back() {
        let mut f = FaultInjector::new(FaultConfig {
            jitter_ms: 0.5,
            seed: 3,
            ..FaultConfig::default()
        });
        let t0 = Instant::now();
        let mut out = Vec::new();
        // 200 datagrams 10 µs apart (a burst after a stall): each has its own random delay.
        for i in 0..200u32 {
            f.submit(t0 + Duration::from_micros(10) * i, i.to_le_bytes().to_vec());
        }
        let mut due: Vec<Instant> = f.queue.iter().map(|(t, _)| *t).collect();
        assert!(
            due.windows(2).all(|w| w[0] <= w[1]),
            "due times not monotone"
        );
        // The delays are still drawn: the last is later than the plain send time.
        due.sort();
        assert!(due
            .last()
            .is_some_and(|t| *t > t0 + Duration::from_micros(10) * 199));
        f.due(t0 + Duration::from_secs(1), &mut out);
        let seq: Vec<u32> = out
            .iter()
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        assert_eq!(seq, (0..200).collect::<Vec<_>>());
    }

    #[test]
    fn validate_rejects_bad_values() {
        assert!(FaultConfig {
            loss_pct: 101.0,
            ..FaultConfig::default()
        }
        .validate()
        .is_err());
        assert!(FaultConfig {
            delay_ms: -1.0,
            ..FaultConfig::default()
        }
        .validate()
        .is_err());
        assert!(FaultConfig::default().validate().is_ok());
        assert!(!FaultConfig::default().is_active());
    }
}
