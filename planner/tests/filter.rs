//! Pose filter on synthetic tracks with known truth (seed KF + gating, unwrap, dropouts, latency).

use lbrgrasp_planner::filter::{
    euler_zyx, from_euler_zyx, wrap_angle, FilterConfig, FilterError, MonoNs, PoseFilter,
    UpdateOutcome,
};
use nalgebra::{UnitQuaternion, Vector3};

/// Deterministic Gaussian noise (xorshift64* + Box–Muller) so the test is reproducible.
struct Noise(u64);
impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

const DT_NS: u64 = 33_333_333; // 30 Hz vision
const T0: u64 = 1_000_000_000;

/// Truth: constant velocity in position, constant yaw rate, small fixed roll/pitch.
fn truth(t_s: f64, v: Vector3<f64>, yaw0: f64, yaw_rate: f64) -> (Vector3<f64>, Vector3<f64>) {
    let p = Vector3::new(0.5, -0.2, 0.1) + v * t_s;
    let o = Vector3::new(wrap_angle(yaw0 + yaw_rate * t_s), 0.05, -0.03);
    (p, o)
}

struct Run {
    rms_raw_pos: f64,
    rms_filt_pos: f64,
    rms_raw_yaw: f64,
    rms_filt_yaw: f64,
    mean_lag_along_v: f64,
}

fn run_track(v: Vector3<f64>, yaw0: f64, yaw_rate: f64, sp: f64, so: f64, seed: u64) -> Run {
    let cfg = FilterConfig {
        meas_std_position: sp,
        meas_std_orientation: so,
        ..FilterConfig::default()
    };
    let mut f = PoseFilter::new(cfg).unwrap();
    let mut n = Noise(seed);
    let mut false_rejects = 0;
    let (mut e_raw, mut e_f, mut y_raw, mut y_f, mut lag, mut count) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0usize);
    for k in 0..300 {
        let t = T0 + k * DT_NS;
        let ts = (t - T0) as f64 * 1e-9;
        let (p, o) = truth(ts, v, yaw0, yaw_rate);
        let pm = p + Vector3::new(n.gauss(), n.gauss(), n.gauss()) * sp;
        let om = o + Vector3::new(n.gauss(), n.gauss(), n.gauss()) * so;
        let out = f.update(MonoNs(t), &pm, &from_euler_zyx(&om)).unwrap();
        // A χ²(6) gate at 99.9 % rejects about one good sample in a thousand.
        if matches!(out, UpdateOutcome::Rejected { .. }) {
            false_rejects += 1;
        }
        let est = f.estimate_at(MonoNs(t)).unwrap();
        if k >= 30 {
            // After a 1 s warm-up.
            e_raw += (pm - p).norm_squared();
            e_f += (est.position - p).norm_squared();
            y_raw += wrap_angle(om.x - o.x).powi(2);
            y_f += wrap_angle(est.euler.x - o.x).powi(2);
            if v.norm() > 0.0 {
                lag += (p - est.position).dot(&v.normalize());
            }
            count += 1;
        }
    }
    assert!(false_rejects <= 3, "{false_rejects} good samples gated out");
    let c = count as f64;
    Run {
        rms_raw_pos: (e_raw / c).sqrt(),
        rms_filt_pos: (e_f / c).sqrt(),
        rms_raw_yaw: (y_raw / c).sqrt(),
        rms_filt_yaw: (y_f / c).sqrt(),
        mean_lag_along_v: lag / c,
    }
}

#[test]
fn rms_below_raw_noise_and_bounded_lag_on_constant_velocity() {
    let v = Vector3::new(0.10, 0.05, 0.0);
    let r = run_track(v, 0.3, 0.2, 0.005, 0.03, 7);
    println!(
        "position RMS raw {:.2} mm filtered {:.2} mm; yaw RMS raw {:.2} mrad filtered {:.2} mrad; mean lag {:.2} mm",
        r.rms_raw_pos * 1e3,
        r.rms_filt_pos * 1e3,
        r.rms_raw_yaw * 1e3,
        r.rms_filt_yaw * 1e3,
        r.mean_lag_along_v * 1e3
    );
    assert!(r.rms_filt_pos < 0.7 * r.rms_raw_pos);
    assert!(r.rms_filt_yaw < 0.7 * r.rms_raw_yaw);
    // The triple integrator follows a ramp without steady-state lag: the mean error along the
    // motion is far below what one vision frame of motion (3.7 mm) would be.
    assert!(r.mean_lag_along_v.abs() < 1.5e-3, "{}", r.mean_lag_along_v);
}

#[test]
fn yaw_crossing_pi_is_unwrapped() {
    // Yaw starts at 3.0 rad and turns at 0.5 rad/s: crosses +π after 0.28 s, many times wraps.
    let r = run_track(Vector3::zeros(), 3.0, 0.5, 0.005, 0.03, 11);
    println!(
        "yaw RMS raw {:.2} mrad filtered {:.2} mrad",
        r.rms_raw_yaw * 1e3,
        r.rms_filt_yaw * 1e3
    );
    assert!(r.rms_filt_yaw < 0.7 * r.rms_raw_yaw);
    assert!(r.rms_filt_pos < r.rms_raw_pos);
}

fn tracked_filter(n: usize) -> (PoseFilter, u64) {
    let mut f = PoseFilter::new(FilterConfig::default()).unwrap();
    let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4);
    let p = Vector3::new(0.6, 0.0, 0.05);
    for k in 0..n as u64 {
        f.update(MonoNs(T0 + k * DT_NS), &p, &q).unwrap();
    }
    (f, T0 + n as u64 * DT_NS)
}

#[test]
fn outliers_are_rejected_and_leave_the_estimate() {
    let (mut f, t) = tracked_filter(30);
    let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4);
    let out = f
        .update(MonoNs(t), &Vector3::new(0.9, 0.0, 0.05), &q)
        .unwrap();
    assert!(
        matches!(out, UpdateOutcome::Rejected { nis } if nis > 100.0),
        "{out:?}"
    );
    let est = f.estimate_at(MonoNs(t)).unwrap();
    assert!((est.position - Vector3::new(0.6, 0.0, 0.05)).norm() < 1e-3);
    // A flipped orientation (symmetric object seen the wrong way round) is gated too.
    let flipped = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4 + 2.5);
    let out = f
        .update(MonoNs(t + DT_NS), &Vector3::new(0.6, 0.0, 0.05), &flipped)
        .unwrap();
    assert!(matches!(out, UpdateOutcome::Rejected { .. }), "{out:?}");
    // The next good sample is accepted again.
    let out = f
        .update(MonoNs(t + 2 * DT_NS), &Vector3::new(0.6, 0.0, 0.05), &q)
        .unwrap();
    assert!(matches!(out, UpdateOutcome::Accepted { .. }), "{out:?}");
}

#[test]
fn repeated_rejections_reinitialise_at_the_new_place() {
    let (mut f, t) = tracked_filter(30);
    let q = UnitQuaternion::identity();
    let moved = Vector3::new(0.3, 0.3, 0.05);
    let max = f.config().max_consecutive_rejects as u64;
    for k in 0..max {
        let out = f.update(MonoNs(t + k * DT_NS), &moved, &q).unwrap();
        assert!(
            matches!(out, UpdateOutcome::Rejected { .. }),
            "{k}: {out:?}"
        );
    }
    let out = f.update(MonoNs(t + max * DT_NS), &moved, &q).unwrap();
    assert_eq!(out, UpdateOutcome::Initialised);
    let est = f.estimate_at(MonoNs(t + max * DT_NS)).unwrap();
    assert!((est.position - moved).norm() < 1e-12);
}

#[test]
fn dropouts_predict_then_lose_then_reacquire() {
    let mut f = PoseFilter::new(FilterConfig::default()).unwrap();
    let v = Vector3::new(0.1, 0.0, 0.0);
    let q = UnitQuaternion::identity();
    let p0 = Vector3::new(0.5, 0.0, 0.05);
    for k in 0..60u64 {
        let t = T0 + k * DT_NS;
        let p = p0 + v * ((t - T0) as f64 * 1e-9);
        f.update(MonoNs(t), &p, &q).unwrap();
    }
    let t_last = T0 + 59 * DT_NS;
    // 0.3 s dropout (< lost_after_s): the estimate coasts along the motion.
    let t_gap = t_last + 300_000_000;
    assert!(f.is_tracking(MonoNs(t_gap)));
    let truth_gap = p0 + v * ((t_gap - T0) as f64 * 1e-9);
    let est = f.estimate_at(MonoNs(t_gap)).unwrap();
    assert!(
        (est.position - truth_gap).norm() < 2e-3,
        "{:?}",
        est.position
    );
    assert!((est.age_s - 0.3).abs() < 1e-9);
    let out = f.update(MonoNs(t_gap), &truth_gap, &q).unwrap();
    assert!(matches!(out, UpdateOutcome::Accepted { .. }));
    // 1 s without data: lost.
    let t_lost = t_gap + 1_000_000_000;
    assert!(!f.is_tracking(MonoNs(t_lost)));
    assert!(f.estimate_at(MonoNs(t_lost)).is_none());
    // Re-acquired somewhere else: re-initialised there, no stale velocity.
    let p_new = Vector3::new(0.2, 0.4, 0.05);
    assert_eq!(
        f.update(MonoNs(t_lost), &p_new, &q).unwrap(),
        UpdateOutcome::Initialised
    );
    let est = f.estimate_at(MonoNs(t_lost + DT_NS)).unwrap();
    assert!((est.position - p_new).norm() < 1e-12);
    assert_eq!(est.velocity, Vector3::zeros());
}

#[test]
fn prediction_to_now_compensates_latency() {
    let mut f = PoseFilter::new(FilterConfig::default()).unwrap();
    let v = Vector3::new(0.15, -0.05, 0.0);
    let q = UnitQuaternion::identity();
    let p0 = Vector3::new(0.5, 0.0, 0.05);
    let mut n = Noise(3);
    let mut t = T0;
    let mut last_meas = p0;
    for k in 0..90u64 {
        t = T0 + k * DT_NS;
        let p = p0 + v * ((t - T0) as f64 * 1e-9);
        last_meas = p + Vector3::new(n.gauss(), n.gauss(), n.gauss()) * 0.002;
        f.update(MonoNs(t), &last_meas, &q).unwrap();
    }
    // The planner looks 80 ms after capture (vision latency).
    let now = t + 80_000_000;
    let truth_now = p0 + v * ((now - T0) as f64 * 1e-9);
    let est = f.estimate_at(MonoNs(now)).unwrap();
    let err_pred = (est.position - truth_now).norm();
    let err_stale = (last_meas - truth_now).norm();
    println!(
        "80 ms latency: predicted error {:.2} mm, stale measurement error {:.2} mm",
        err_pred * 1e3,
        err_stale * 1e3
    );
    assert!(err_pred < 0.5 * err_stale);
    assert!(err_pred < 5e-3);
}

#[test]
fn invalid_input_is_an_error_not_a_panic() {
    let (mut f, t) = tracked_filter(5);
    let q = UnitQuaternion::identity();
    assert!(matches!(
        f.update(MonoNs(t - 2 * DT_NS), &Vector3::new(0.6, 0.0, 0.05), &q),
        Err(FilterError::OutOfOrder { .. })
    ));
    assert_eq!(
        f.update(MonoNs(t), &Vector3::new(f64::NAN, 0.0, 0.0), &q),
        Err(FilterError::NonFinite)
    );
    let bad = FilterConfig {
        meas_std_position: 0.0,
        ..FilterConfig::default()
    };
    assert!(matches!(
        PoseFilter::new(bad),
        Err(FilterError::BadConfig(_))
    ));
    assert!(f.estimate_at(MonoNs(0)).is_some());
    assert!(PoseFilter::new(FilterConfig::default())
        .unwrap()
        .estimate_at(MonoNs(t))
        .is_none());
}

#[test]
fn euler_helpers_round_trip() {
    let o = Vector3::new(2.9, -0.4, 0.7);
    let back = euler_zyx(&from_euler_zyx(&o));
    assert!((back - o).norm() < 1e-12);
    assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    assert!((wrap_angle(-std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
}

/// A hand moving at 0.2 m/s along x reverses at once (a bounce) and keeps going back; vision at
/// 10 Hz with 6 mm noise. Returns the largest position error over the 0.8 s after the reversal,
/// the velocity error 0.8 s after it, and the manoeuvres the filter reported.
fn reversal(cfg: FilterConfig) -> (f64, f64, u32) {
    const DT: u64 = 100_000_000;
    let mut f = PoseFilter::new(cfg).unwrap();
    let q = UnitQuaternion::identity();
    let mut n = Noise(17);
    let v = 0.2;
    let t_rev = 2.0;
    let truth = |ts: f64| {
        let x = if ts < t_rev {
            0.4 + v * ts
        } else {
            0.4 + v * t_rev - v * (ts - t_rev)
        };
        Vector3::new(x, 0.1, 0.05)
    };
    let (mut worst, mut vel_err, mut manoeuvres) = (0.0f64, f64::NAN, 0);
    for k in 0..=28u64 {
        let ts = k as f64 * 0.1;
        let t = T0 + k * DT;
        let z = truth(ts) + Vector3::new(n.gauss(), n.gauss(), n.gauss()) * 0.006;
        let out = f.update(MonoNs(t), &z, &q).unwrap();
        if matches!(out, UpdateOutcome::Manoeuvre { .. }) {
            manoeuvres += 1;
        }
        if ts > t_rev && ts <= t_rev + 0.8 + 1e-9 {
            let est = f.estimate_at(MonoNs(t)).unwrap();
            worst = worst.max((est.position - truth(ts)).norm());
            vel_err = (est.velocity - Vector3::new(-v, 0.0, 0.0)).norm();
        }
    }
    (worst, vel_err, manoeuvres)
}

#[test]
fn a_reversing_hand_is_followed_as_a_manoeuvre_not_coasted_past() {
    // The quiet model alone (the agile one would take the reversal itself, next test).
    let quiet = FilterConfig {
        agile_jerk_psd_position: 0.0,
        ..FilterConfig::default()
    };
    assert!(quiet.manoeuvre_after_rejects > 0);
    let (worst_on, vel_on, count_on) = reversal(quiet);
    let (worst_off, vel_off, count_off) = reversal(FilterConfig {
        manoeuvre_after_rejects: 0,
        ..quiet
    });
    println!(
        "reversal at 0.2 m/s: largest error {:.1} mm with the manoeuvre test ({count_on} \
         manoeuvres), {:.1} mm without; velocity error 0.8 s after {:.3} vs {:.3} m/s",
        worst_on * 1e3,
        worst_off * 1e3,
        vel_on,
        vel_off
    );
    assert_eq!(count_off, 0);
    assert!(count_on >= 1);
    assert!(worst_on < 0.7 * worst_off, "{worst_on} vs {worst_off}");
    assert!(vel_on < 0.08, "{vel_on}");
}

#[test]
fn a_steady_track_never_takes_the_manoeuvre_branch() {
    // The 30 Hz constant-velocity track of the tuning test: no rejections in a row, so the
    // manoeuvre test never runs and the estimate is the one of the plain filter.
    let q = UnitQuaternion::identity();
    let mut n = Noise(5);
    let mut on = PoseFilter::new(FilterConfig::default()).unwrap();
    let mut off = PoseFilter::new(FilterConfig {
        manoeuvre_after_rejects: 0,
        ..FilterConfig::default()
    })
    .unwrap();
    let v = Vector3::new(0.1, 0.05, 0.0);
    for k in 0..300u64 {
        let t = T0 + k * DT_NS;
        let p = Vector3::new(0.5, -0.2, 0.1) + v * ((t - T0) as f64 * 1e-9);
        let z = p + Vector3::new(n.gauss(), n.gauss(), n.gauss()) * 0.006;
        let a = on.update(MonoNs(t), &z, &q).unwrap();
        let b = off.update(MonoNs(t), &z, &q).unwrap();
        assert!(!matches!(a, UpdateOutcome::Manoeuvre { .. }), "{k}: {a:?}");
        assert_eq!(a, b, "{k}");
    }
    let t = MonoNs(T0 + 300 * DT_NS);
    assert_eq!(on.estimate_at(t), off.estimate_at(t));
}

#[test]
fn outliers_in_a_row_are_not_a_manoeuvre() {
    // Two and three samples 0.3 m away (another object, a wrong match): no hand gets there in
    // 0.1 s, so they stay rejected and the estimate stays where the object is.
    let (mut f, t) = tracked_filter(30);
    let q = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4);
    let wrong = Vector3::new(0.9, 0.0, 0.05);
    for k in 0..3u64 {
        let out = f.update(MonoNs(t + k * DT_NS), &wrong, &q).unwrap();
        assert!(
            matches!(out, UpdateOutcome::Rejected { .. }),
            "{k}: {out:?}"
        );
    }
    let est = f.estimate_at(MonoNs(t + 3 * DT_NS)).unwrap();
    assert!((est.position - Vector3::new(0.6, 0.0, 0.05)).norm() < 1e-3);
    // A flipped orientation twice in a row: the manoeuvre model raises the position density
    // only, so it stays rejected too.
    let (mut f, t) = tracked_filter(30);
    let flipped = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4 + 2.5);
    for k in 0..3u64 {
        let out = f
            .update(
                MonoNs(t + k * DT_NS),
                &Vector3::new(0.6, 0.0, 0.05),
                &flipped,
            )
            .unwrap();
        assert!(
            matches!(out, UpdateOutcome::Rejected { .. }),
            "{k}: {out:?}"
        );
    }
}

#[test]
fn a_manoeuvre_run_longer_than_the_filter_keeps_is_a_config_error() {
    let cfg = FilterConfig {
        manoeuvre_after_rejects: 9,
        ..FilterConfig::default()
    };
    assert_eq!(
        PoseFilter::new(cfg).unwrap_err(),
        FilterError::ManoeuvreRunTooLong(9)
    );
    let cfg = FilterConfig {
        manoeuvre_velocity_std: f64::NAN,
        ..FilterConfig::default()
    };
    assert_eq!(
        PoseFilter::new(cfg).unwrap_err(),
        FilterError::BadConfig("manoeuvre_velocity_std")
    );
}

#[test]
fn the_agile_model_takes_a_reversal_the_quiet_one_coasts_past() {
    let two = FilterConfig::default();
    assert!(two.agile_jerk_psd_position > two.jerk_psd_position);
    let quiet = FilterConfig {
        agile_jerk_psd_position: 0.0,
        ..two
    };
    let (worst_two, vel_two, _) = reversal(two);
    let (worst_quiet, _, _) = reversal(quiet);
    println!(
        "reversal at 0.2 m/s: largest error {:.1} mm with both models, {:.1} mm with the quiet \
         one (and its manoeuvre test); velocity error 0.8 s after {:.3} m/s",
        worst_two * 1e3,
        worst_quiet * 1e3,
        vel_two
    );
    assert!(
        worst_two < 0.5 * worst_quiet,
        "{worst_two} vs {worst_quiet}"
    );
    assert!(worst_two < 0.02, "{worst_two}");
    assert!(vel_two < 0.08, "{vel_two}");
}

/// A hand at 10 Hz vision (6 mm noise): the velocity turns to a new random one (up to 0.2 m/s
/// per axis) over about 0.2 s every 0.5 s. Returns the RMS horizontal position error of the
/// estimate over the last 20 s and the mean agile weight over them.
fn jerking_hand(cfg: FilterConfig, seed: u64) -> (f64, f64) {
    const DT: u64 = 100_000_000;
    let mut f = PoseFilter::new(cfg).unwrap();
    let q = UnitQuaternion::identity();
    let mut n = Noise(seed);
    let (mut p, mut v, mut v_next) = (
        Vector3::new(0.5, 0.0, 0.05),
        Vector3::zeros(),
        Vector3::zeros(),
    );
    let (mut sq, mut weight, mut count) = (0.0, 0.0, 0);
    for k in 0..300u64 {
        if k % 5 == 0 {
            v_next = Vector3::new(n.uniform() - 0.5, n.uniform() - 0.5, 0.0) * 0.4;
        }
        for _ in 0..10 {
            v += (v_next - v) * 0.05;
            p += v * 0.01;
        }
        let t = MonoNs(T0 + k * DT);
        let z = p + Vector3::new(n.gauss(), n.gauss(), 0.0) * 0.006;
        f.update(t, &z, &q).unwrap();
        if k >= 100 {
            let e = f.estimate_at(t).unwrap().position - p;
            sq += e.xy().norm_squared();
            weight += f.agile_weight();
            count += 1;
        }
    }
    ((sq / count as f64).sqrt(), weight / count as f64)
}

/// A turntable at 10 Hz vision (6 mm noise): 0.15 m/s on a 0.2 m radius. Returns the RMS
/// velocity error of the estimate over the last 20 s and the mean agile weight.
fn turntable(cfg: FilterConfig, seed: u64) -> (f64, f64) {
    let mut f = PoseFilter::new(cfg).unwrap();
    let q = UnitQuaternion::identity();
    let mut n = Noise(seed);
    let (r, w) = (0.2, 0.75);
    let (mut sq, mut weight, mut count) = (0.0, 0.0, 0);
    for k in 0..300u64 {
        let ts = k as f64 * 0.1;
        let p = Vector3::new(0.6 + r * (w * ts).cos(), r * (w * ts).sin(), 0.05);
        let v = Vector3::new(-r * w * (w * ts).sin(), r * w * (w * ts).cos(), 0.0);
        let t = MonoNs(T0 + k * 100_000_000);
        let z = p + Vector3::new(n.gauss(), n.gauss(), 0.0) * 0.006;
        f.update(t, &z, &q).unwrap();
        if k >= 100 {
            sq += (f.estimate_at(t).unwrap().velocity - v).xy().norm_squared();
            weight += f.agile_weight();
            count += 1;
        }
    }
    ((sq / count as f64).sqrt(), weight / count as f64)
}

#[test]
fn a_jerking_hand_weighs_the_agile_model_and_a_turntable_the_quiet_one() {
    let two = FilterConfig::default();
    let quiet = FilterConfig {
        agile_jerk_psd_position: 0.0,
        ..two
    };
    let (mut hand_two, mut hand_quiet, mut hand_w) = (0.0, 0.0, 0.0);
    let (mut turn_two, mut turn_quiet, mut turn_w) = (0.0, 0.0, 0.0);
    for seed in 1..=5 {
        let (e2, w2) = jerking_hand(two, seed);
        let (e1, w1) = jerking_hand(quiet, seed);
        assert_eq!(w1, 0.0);
        hand_two += e2 / 5.0;
        hand_quiet += e1 / 5.0;
        hand_w += w2 / 5.0;
        let (v2, tw) = turntable(two, seed);
        let (v1, _) = turntable(quiet, seed);
        turn_two += v2 / 5.0;
        turn_quiet += v1 / 5.0;
        turn_w += tw / 5.0;
    }
    println!(
        "jerking hand: RMS position error {:.1} mm with both models, {:.1} mm quiet only, \
         agile weight {hand_w:.2}; turntable: RMS velocity error {:.1} mm/s with both, {:.1} \
         mm/s quiet only, agile weight {turn_w:.2}",
        hand_two * 1e3,
        hand_quiet * 1e3,
        turn_two * 1e3,
        turn_quiet * 1e3
    );
    assert!(hand_two < 0.75 * hand_quiet, "{hand_two} vs {hand_quiet}");
    assert!(hand_w > 0.6, "{hand_w}");
    assert!(turn_w < 0.3, "{turn_w}");
    assert!(turn_two < 1.1 * turn_quiet, "{turn_two} vs {turn_quiet}");
}
