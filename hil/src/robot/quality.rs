//! Connection-quality estimate of the mock robot (docs/fri-protocol.md §4.4; KUKA's algorithm is
//! not public, §9, so this one is ours).
//!
//! Every sent monitoring message is remembered with its send time, by `sequenceCounter`, in a
//! ring over the last `window_ms`. A reply carries `reflectedSequenceCounter`; the first reply to
//! a message sets that message's latency (duplicates and replies to unknown counters count
//! nothing). Once a message is older than the reply deadline (`timely_periods` receive periods),
//! it is *judged*: timely if answered within the deadline, else late or lost. With a receive
//! multiplier `n`, only one message in `n` is expected to be answered, so the expected count of
//! judged messages is divided by `n`.
//!
//! `timely fraction = timely replies / expected replies` over the judged part of the window:
//! ≥ `excellent` → EXCELLENT, ≥ `good` → GOOD, ≥ `fair` → FAIR, else POOR. Until half a window
//! has been judged there is not enough evidence and the quality is POOR (as on a fresh session).
//!
//! Consequence with the defaults (100 ms window, 1 ms period, GOOD ≥ 0.90): a client that falls
//! silent drops below GOOD after ~10 ms; a 5 % loss rate stays GOOD; 30 % is FAIR.

use std::time::{Duration, Instant};

use lbrgrasp_shared::fri::ConnectionQuality;

use super::config::QualityConfig;

#[derive(Debug, Clone, Copy)]
struct Slot {
    seq: u32,
    sent: Instant,
    latency: Option<Duration>,
}

/// Whether `q` allows commanding (GOOD or EXCELLENT, §2.3).
pub fn is_sufficient(q: ConnectionQuality) -> bool {
    matches!(q, ConnectionQuality::Good | ConnectionQuality::Excellent)
}

/// Sliding-window quality estimator.
#[derive(Debug)]
pub struct QualityEstimator {
    cfg: QualityConfig,
    slots: Vec<Option<Slot>>,
    receive_period: Duration,
    multiplier: u32,
}

/// Last evaluation of the estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QualityReport {
    /// The quality.
    pub quality: ConnectionQuality,
    /// Timely replies / expected replies over the judged window (0..=1, may exceed 1 slightly
    /// when the client answers more often than required).
    pub timely_fraction: f64,
    /// Judged messages in the window.
    pub judged: usize,
    /// Largest latency of an answered message in the window, in µs.
    pub max_latency_us: u64,
}

impl QualityEstimator {
    /// A new estimator for send period `send_period` and receive multiplier `multiplier` (≥ 1).
    pub fn new(cfg: QualityConfig, send_period: Duration, multiplier: u32) -> Self {
        let n = (u128::from(cfg.window_ms) * 1_000_000 / send_period.as_nanos().max(1)).max(4);
        let multiplier = multiplier.max(1);
        Self {
            slots: vec![None; n as usize],
            cfg,
            receive_period: send_period * multiplier,
            multiplier,
        }
    }

    fn index(&self, seq: u32) -> usize {
        seq as usize % self.slots.len()
    }

    /// A monitoring message with `seq` was sent at `at`.
    pub fn on_sent(&mut self, seq: u32, at: Instant) {
        let i = self.index(seq);
        if let Some(s) = self.slots.get_mut(i) {
            *s = Some(Slot {
                seq,
                sent: at,
                latency: None,
            });
        }
    }

    /// A valid reply reflecting `reflected` arrived at `at`. Returns its latency if it answered a
    /// message still in the window for the first time.
    pub fn on_reply(&mut self, reflected: u32, at: Instant) -> Option<Duration> {
        let i = self.index(reflected);
        let slot = self.slots.get_mut(i)?.as_mut()?;
        if slot.seq != reflected || slot.latency.is_some() {
            return None;
        }
        let l = at.saturating_duration_since(slot.sent);
        slot.latency = Some(l);
        Some(l)
    }

    /// Evaluate at `now`.
    pub fn evaluate(&self, now: Instant) -> QualityReport {
        let deadline = self.receive_period.mul_f64(self.cfg.timely_periods);
        let mut judged = 0usize;
        let mut timely = 0usize;
        let mut max_latency = Duration::ZERO;
        for s in self.slots.iter().flatten() {
            if let Some(l) = s.latency {
                max_latency = max_latency.max(l);
            }
            let timely_reply = s.latency.is_some_and(|l| l <= deadline);
            // A message is judged once its deadline has passed, or earlier if already answered in time.
            if timely_reply || now.saturating_duration_since(s.sent) > deadline {
                judged += 1;
                timely += usize::from(timely_reply);
            }
        }
        let expected = judged as f64 / f64::from(self.multiplier);
        let fraction = if expected > 0.0 {
            timely as f64 / expected
        } else {
            0.0
        };
        let quality = if judged < self.slots.len() / 2 {
            ConnectionQuality::Poor
        } else if fraction >= self.cfg.excellent {
            ConnectionQuality::Excellent
        } else if fraction >= self.cfg.good {
            ConnectionQuality::Good
        } else if fraction >= self.cfg.fair {
            ConnectionQuality::Fair
        } else {
            ConnectionQuality::Poor
        };
        QualityReport {
            quality,
            timely_fraction: fraction,
            judged,
            max_latency_us: max_latency.as_micros() as u64,
        }
    }

    /// Forget everything (new session).
    pub fn reset(&mut self) {
        self.slots.iter_mut().for_each(|s| *s = None);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Duration = Duration::from_millis(1);

    /// Run `n` periods; `answer(k)` gives the latency of the reply to message k (None = lost).
    fn simulate(n: u32, answer: impl Fn(u32) -> Option<Duration>) -> QualityReport {
        let mut q = QualityEstimator::new(QualityConfig::default(), P, 1);
        let t0 = Instant::now();
        let mut pending: Vec<(Instant, u32)> = Vec::new();
        for k in 0..n {
            let now = t0 + P * k;
            pending.retain(|(t, seq)| {
                if *t <= now {
                    q.on_reply(*seq, *t);
                    false
                } else {
                    true
                }
            });
            q.on_sent(k, now);
            if let Some(l) = answer(k) {
                pending.push((now + l, k));
            }
        }
        q.evaluate(t0 + P * n)
    }

    #[test]
    fn prompt_client_is_excellent() {
        let r = simulate(300, |_| Some(Duration::from_micros(100)));
        assert_eq!(r.quality, ConnectionQuality::Excellent, "{r:?}");
    }

    #[test]
    fn five_percent_loss_is_good_thirty_is_fair_silence_is_poor() {
        let r = simulate(300, |k| (k % 20 != 0).then_some(Duration::from_micros(100)));
        assert_eq!(r.quality, ConnectionQuality::Good, "{r:?}");
        let r = simulate(300, |k| (k % 10 >= 3).then_some(Duration::from_micros(100)));
        assert_eq!(r.quality, ConnectionQuality::Fair, "{r:?}");
        let r = simulate(300, |k| (k < 150).then_some(Duration::from_micros(100)));
        assert_eq!(r.quality, ConnectionQuality::Poor, "{r:?}");
    }

    #[test]
    fn late_replies_count_as_missing() {
        let r = simulate(300, |_| Some(Duration::from_micros(1500)));
        assert_eq!(r.quality, ConnectionQuality::Poor, "{r:?}");
        assert!(r.max_latency_us >= 1500);
    }

    #[test]
    fn silence_of_15_ms_drops_below_good() {
        let r = simulate(300, |k| (k < 285).then_some(Duration::from_micros(100)));
        assert!(!is_sufficient(r.quality), "{r:?}");
        assert!(r.timely_fraction < 0.9);
    }

    #[test]
    fn fresh_session_is_poor() {
        let r = simulate(10, |_| Some(Duration::from_micros(100)));
        assert_eq!(r.quality, ConnectionQuality::Poor);
    }

    #[test]
    fn duplicates_and_unknown_counters_ignored() {
        let mut q = QualityEstimator::new(QualityConfig::default(), P, 1);
        let t0 = Instant::now();
        q.on_sent(5, t0);
        assert!(q.on_reply(5, t0 + Duration::from_micros(10)).is_some());
        assert!(q.on_reply(5, t0 + Duration::from_micros(20)).is_none());
        assert!(q.on_reply(6, t0 + Duration::from_micros(20)).is_none());
        assert!(q.on_reply(105, t0).is_none());
    }

    #[test]
    fn multiplier_expects_fewer_replies() {
        let mut q = QualityEstimator::new(QualityConfig::default(), P, 2);
        let t0 = Instant::now();
        for k in 0..300u32 {
            let now = t0 + P * k;
            q.on_sent(k, now);
            if k % 2 == 1 {
                q.on_reply(k, now + Duration::from_micros(100));
            }
        }
        let r = q.evaluate(t0 + P * 300);
        assert_eq!(r.quality, ConnectionQuality::Excellent, "{r:?}");
    }
}
