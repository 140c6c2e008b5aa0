//! Connection-quality estimate of the mock robot (docs/fri-protocol.md §4.4; KUKA's algorithm is
//! not public, §9, so this one is ours).
//!
//! Every sent monitoring message is remembered with its send time, by `sequenceCounter`, in a
//! ring over the last `window_ms`. A reply carries `reflectedSequenceCounter`; the first reply to
//! a message sets that message's latency (duplicates and replies to unknown counters count
//! nothing), measured to when the reply reached the robot's socket (the kernel's receive stamp,
//! [`super::wire`]), not to when the mock got round to reading it: on a shared host the mock's
//! own thread is held off for milliseconds at times, and a real controller's network stack
//! receives on time regardless of its application. How long each reply waited in the socket is
//! kept apart, for [`QualityEstimator::breakdown`], the evidence of a quality drop.
//!
//! Once a message is older than the reply deadline (`timely_periods` receive periods), it is
//! *judged*: timely if answered within the deadline, else late or lost. With a receive
//! multiplier `n`, only one message in `n` is expected to be answered, so the expected count of
//! judged messages is divided by `n`. A client that really falls silent still loses the
//! session exactly as before: its replies never reach the socket.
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
    /// How long the reply waited in the socket before the robot took it (host
    /// scheduling, not the link): diagnostics only.
    rx_delay: Duration,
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
    /// Newest `sequenceCounter` sent (the ring's head).
    newest: Option<u32>,
}

/// What the window held when it was evaluated: the evidence behind a quality drop. Counts are
/// messages over the judged part of the window; times are µs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct WindowBreakdown {
    /// Judged messages.
    pub judged: u32,
    /// Answered within the deadline.
    pub timely: u32,
    /// Answered after the deadline.
    pub late: u32,
    /// Judged and not answered (lost on either way, or still outstanding).
    pub unanswered: u32,
    /// Replies that reached the robot's socket within the deadline but that the receiver
    /// thread fetched only after it (host scheduling of the mock itself, not the client).
    pub late_in_receiver: u32,
    /// Longest run of consecutive (by `sequenceCounter`) judged messages that were not timely.
    pub longest_run: u32,
    /// Of the longest run, the messages answered late (the rest were not answered).
    pub longest_run_late: u32,
    /// Time from the send of the first message of the longest run to the evaluation, in µs.
    pub longest_run_age_us: u64,
    /// `sequenceCounter` of the first message of the longest run.
    pub longest_run_first_seq: u32,
    /// Largest reply latency in the window, in µs.
    pub max_latency_us: u64,
    /// Largest receiver delay (socket → receiver thread) in the window, in µs.
    pub max_rx_delay_us: u64,
    /// Largest gap between the sends of consecutive messages in the window, in µs (a robot
    /// stall; the nominal gap is one send period).
    pub max_send_gap_us: u64,
}

/// What became of the messages `first..first + count` some time after they were judged
/// untimely: answered late at the socket (the client was late), answered in time at the socket
/// but fetched late (the mock's receiver was), or never answered (lost or dropped).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RunFollowUp {
    /// Messages looked at (those still in the window).
    pub messages: u32,
    /// Of which answered by now.
    pub answered: u32,
    /// Answered and within the deadline at the socket.
    pub timely_at_socket: u32,
    /// Smallest and largest latency at the socket of the answered ones, in µs.
    pub min_latency_us: u64,
    /// See `min_latency_us`.
    pub max_latency_us: u64,
    /// Largest socket → receiver delay of the answered ones, in µs.
    pub max_rx_delay_us: u64,
}

impl RunFollowUp {
    /// One line for logs.
    pub fn text(&self) -> String {
        format!(
            "of those {} messages, {} answered by now ({} within the deadline at the socket), \
             latency at the socket {:.3}..{:.3} ms, max receiver delay {:.3} ms",
            self.messages,
            self.answered,
            self.timely_at_socket,
            self.min_latency_us as f64 * 1e-3,
            self.max_latency_us as f64 * 1e-3,
            self.max_rx_delay_us as f64 * 1e-3
        )
    }
}

impl WindowBreakdown {
    /// One line for logs.
    pub fn text(&self) -> String {
        format!(
            "timely {}/{} judged ({:.3}), late {}, unanswered {}, timely at the socket but \
             fetched late {}, longest untimely run {} ({} late) starting {:.1} ms before, \
             max latency {:.3} ms, max receiver delay {:.3} ms, max send gap {:.3} ms",
            self.timely,
            self.judged,
            f64::from(self.timely) / f64::from(self.judged.max(1)),
            self.late,
            self.unanswered,
            self.late_in_receiver,
            self.longest_run,
            self.longest_run_late,
            self.longest_run_age_us as f64 * 1e-3,
            self.max_latency_us as f64 * 1e-3,
            self.max_rx_delay_us as f64 * 1e-3,
            self.max_send_gap_us as f64 * 1e-3,
        )
    }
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
            newest: None,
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
                rx_delay: Duration::ZERO,
            });
        }
        self.newest = Some(seq);
    }

    /// A valid reply reflecting `reflected` arrived at `at`. Returns its latency if it answered a
    /// message still in the window for the first time.
    pub fn on_reply(&mut self, reflected: u32, at: Instant) -> Option<Duration> {
        self.on_reply_fetched(reflected, at, at)
    }

    /// Like [`Self::on_reply`], `at` being when the reply reached the robot's socket (kernel
    /// receive time) and `fetched` when the robot took it from the socket; only `at` is judged, the
    /// difference is kept for [`Self::breakdown`].
    pub fn on_reply_fetched(
        &mut self,
        reflected: u32,
        at: Instant,
        fetched: Instant,
    ) -> Option<Duration> {
        let i = self.index(reflected);
        let slot = self.slots.get_mut(i)?.as_mut()?;
        if slot.seq != reflected || slot.latency.is_some() {
            return None;
        }
        let l = at.saturating_duration_since(slot.sent);
        slot.latency = Some(l);
        slot.rx_delay = fetched.saturating_duration_since(at);
        Some(l)
    }

    fn deadline(&self) -> Duration {
        self.receive_period.mul_f64(self.cfg.timely_periods)
    }

    /// The window's content at `now` in `sequenceCounter` order (oldest first): what was
    /// judged, how, and the runs of untimely messages. Walks the whole window: for diagnostics
    /// (a quality drop), not for every cycle.
    pub fn breakdown(&self, now: Instant) -> WindowBreakdown {
        let deadline = self.deadline();
        let mut b = WindowBreakdown::default();
        let Some(newest) = self.newest else {
            return b;
        };
        let n = self.slots.len() as u32;
        let (mut run, mut run_late, mut run_start) = (0u32, 0u32, None::<Instant>);
        let mut prev_sent: Option<Instant> = None;
        for k in (0..n).rev() {
            let seq = newest.wrapping_sub(k);
            let Some(s) = self.slots.get(self.index(seq)).copied().flatten() else {
                continue;
            };
            if s.seq != seq {
                continue;
            }
            if let Some(p) = prev_sent {
                b.max_send_gap_us = b
                    .max_send_gap_us
                    .max(s.sent.saturating_duration_since(p).as_micros() as u64);
            }
            prev_sent = Some(s.sent);
            if let Some(l) = s.latency {
                b.max_latency_us = b.max_latency_us.max(l.as_micros() as u64);
                b.max_rx_delay_us = b.max_rx_delay_us.max(s.rx_delay.as_micros() as u64);
            }
            if s.latency
                .is_some_and(|l| l <= deadline && l + s.rx_delay > deadline)
            {
                b.late_in_receiver += 1;
            }
            let timely = s.latency.is_some_and(|l| l <= deadline);
            if !(timely || now.saturating_duration_since(s.sent) > deadline) {
                continue;
            }
            b.judged += 1;
            if timely {
                b.timely += 1;
                run = 0;
                run_late = 0;
                run_start = None;
                continue;
            }
            match s.latency {
                Some(_) => {
                    b.late += 1;
                    run_late += 1;
                }
                None => b.unanswered += 1,
            }
            run += 1;
            let start = *run_start.get_or_insert(s.sent);
            if run > b.longest_run {
                b.longest_run = run;
                b.longest_run_late = run_late;
                b.longest_run_age_us = now.saturating_duration_since(start).as_micros() as u64;
                b.longest_run_first_seq = seq.wrapping_sub(run - 1);
            }
        }
        b
    }

    /// Evaluate at `now`.
    pub fn evaluate(&self, now: Instant) -> QualityReport {
        let deadline = self.deadline();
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

    /// What became of the `count` messages from `first` on (see [`RunFollowUp`]).
    pub fn follow_up(&self, first: u32, count: u32) -> RunFollowUp {
        let deadline = self.deadline();
        let mut f = RunFollowUp {
            min_latency_us: u64::MAX,
            ..RunFollowUp::default()
        };
        for k in 0..count {
            let seq = first.wrapping_add(k);
            let Some(s) = self.slots.get(self.index(seq)).copied().flatten() else {
                continue;
            };
            if s.seq != seq {
                continue;
            }
            f.messages += 1;
            if let Some(l) = s.latency {
                let us = l.as_micros() as u64;
                f.answered += 1;
                f.timely_at_socket += u32::from(l <= deadline);
                f.min_latency_us = f.min_latency_us.min(us);
                f.max_latency_us = f.max_latency_us.max(us);
                f.max_rx_delay_us = f.max_rx_delay_us.max(s.rx_delay.as_micros() as u64);
            }
        }
        if f.answered == 0 {
            f.min_latency_us = 0;
        }
        f
    }

    /// Forget everything (new session).
    pub fn reset(&mut self) {
        self.slots.iter_mut().for_each(|s| *s = None);
        self.newest = None;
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

    #[test]
    fn breakdown_tells_late_from_unanswered_and_finds_the_burst() {
        let mut q = QualityEstimator::new(QualityConfig::default(), P, 1);
        let t0 = Instant::now();
        for k in 0..100u32 {
            let now = t0 + P * k;
            q.on_sent(k, now);
            match k {
                // 20 lost in a row, then 5 answered 3 ms late, one lost alone.
                40..=59 => {}
                60..=64 => {
                    q.on_reply(k, now + Duration::from_millis(3));
                }
                80 => {}
                _ => {
                    q.on_reply(k, now + Duration::from_micros(100));
                }
            }
        }
        let b = q.breakdown(t0 + P * 100);
        // 0..=97 judged (98 and 99 are within their deadline and timely).
        assert_eq!(b.judged, 100, "{b:?}");
        assert_eq!((b.late, b.unanswered), (5, 21), "{b:?}");
        assert_eq!(b.timely, 74);
        assert_eq!((b.longest_run, b.longest_run_late), (25, 5));
        assert_eq!(b.longest_run_age_us, 60_000);
        assert_eq!(b.max_latency_us, 3000);
        assert_eq!(b.max_send_gap_us, 1000);
        assert_eq!(b.late_in_receiver, 0);
        let r = q.evaluate(t0 + P * 100);
        assert!((r.timely_fraction - 0.74).abs() < 1e-9, "{r:?}");
        assert!(
            b.text().contains("longest untimely run 25 (5 late)"),
            "{}",
            b.text()
        );
    }

    #[test]
    fn a_reply_is_judged_when_it_reached_the_socket_not_when_it_was_fetched() {
        let mut q = QualityEstimator::new(QualityConfig::default(), P, 1);
        let t0 = Instant::now();
        for k in 0..100u32 {
            let now = t0 + P * k;
            q.on_sent(k, now);
            let wire = now + Duration::from_micros(200);
            // The receiver thread was descheduled for 30 ms over messages 50..80.
            let fetched = if (50..80).contains(&k) {
                t0 + P * 80
            } else {
                wire
            };
            q.on_reply_fetched(k, wire, fetched);
        }
        let now = t0 + P * 100;
        let r = q.evaluate(now);
        assert_eq!(r.quality, ConnectionQuality::Excellent, "{r:?}");
        let b = q.breakdown(now);
        assert_eq!(b.timely, 100);
        assert!(b.late_in_receiver >= 29, "{b:?}");
        assert!(b.max_rx_delay_us >= 29_000, "{b:?}");
    }
}
