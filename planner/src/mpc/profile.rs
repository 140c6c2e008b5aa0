//! Time-optimal jerk-limited rest-to-rest profiles (the classic seven-phase "double S"), used as
//! the yardstick for the duration of an MP-TrajOpt motion under the same limits.
//!
//! For one joint moving a distance `D` from rest to rest under `|q̇| ≤ V`, `|q̈| ≤ A`,
//! `|u| ≤ J`, the minimum time follows from the three cases of the acceleration phase
//! (duration `Ta`, jerk phases `Tj`): cruise reached; `A` reached but not `V`; neither. For
//! several joints, synchronised means all start and stop together: the duration is the
//! slowest joint's (every other joint can be slowed down to it).

/// Phases `(Tj, Ta, Tv)` in s of the time-optimal rest-to-rest profile: jerk phase, whole
/// acceleration phase (deceleration is its mirror image) and cruise.
fn phases(d: f64, v_max: f64, a_max: f64, j_max: f64) -> (f64, f64, f64) {
    // Acceleration phase that reaches v_max.
    let (tj, ta) = if v_max * j_max >= a_max * a_max {
        (a_max / j_max, a_max / j_max + v_max / a_max)
    } else {
        let tj = (v_max / j_max).sqrt();
        (tj, 2.0 * tj)
    };
    // Each of the two (symmetric) ramps covers v_max · Ta / 2.
    if v_max * ta <= d {
        return (tj, ta, d / v_max - ta);
    }
    // v_max not reached: with a_max reached, d = a_max (Ta − Tj) Ta.
    let tj = a_max / j_max;
    let ta = 0.5 * (tj + (tj * tj + 4.0 * d / a_max).sqrt());
    if ta >= 2.0 * tj {
        return (tj, ta, 0.0);
    }
    // Neither limit reached: d = 2 J Tj³, Ta = 2 Tj.
    let tj = (d / (2.0 * j_max)).cbrt();
    (tj, 2.0 * tj, 0.0)
}

/// Minimum duration in s of a rest-to-rest move over `distance` (rad) under velocity `v_max`
/// (rad/s), acceleration `a_max` (rad/s²) and jerk `j_max` (rad/s³) bounds; `j_max = ∞` gives
/// the trapezoidal (acceleration-limited) profile. Non-positive or non-finite limits give ∞.
pub fn min_time_rest_to_rest(distance: f64, v_max: f64, a_max: f64, j_max: f64) -> f64 {
    let d = distance.abs();
    if d == 0.0 {
        return 0.0;
    }
    let positive = |x: f64| x > 0.0; // false for NaN
    if !(positive(v_max) && positive(a_max) && positive(j_max) && d.is_finite()) {
        return f64::INFINITY;
    }
    let (_, ta, tv) = phases(d, v_max, a_max, j_max);
    2.0 * ta + tv
}

/// Synchronised minimum duration in s over all joints (slowest joint), limits per joint.
pub fn synchronised_duration(
    from: &[f64],
    to: &[f64],
    v_max: &[f64],
    a_max: &[f64],
    j_max: f64,
) -> f64 {
    from.iter()
        .zip(to)
        .zip(v_max.iter().zip(a_max))
        .map(|((a, b), (v, acc))| min_time_rest_to_rest(b - a, *v, *acc, j_max))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Integrates the bang-bang jerk of the phases with a fine step: (final position, final
    /// velocity, max |v|, max |a|).
    fn simulate(d: f64, v: f64, a: f64, j: f64) -> (f64, f64, f64, f64) {
        let (tj, ta, tv) = phases(d, v, a, j);
        let t_end = 2.0 * ta + tv;
        let jerk = |t: f64| {
            // Acceleration phase: +J, 0, −J; cruise; deceleration: −J, 0, +J.
            let ramp = |t: f64| {
                if t < tj {
                    j
                } else if t < ta - tj {
                    0.0
                } else if t < ta {
                    -j
                } else {
                    0.0
                }
            };
            if t < ta {
                ramp(t)
            } else if t < ta + tv {
                0.0
            } else {
                -ramp(t - ta - tv)
            }
        };
        let n = 2_000_000;
        let dt = t_end / n as f64;
        let (mut p, mut vel, mut acc, mut vmax, mut amax) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in 0..n {
            let u = jerk((i as f64 + 0.5) * dt);
            p += vel * dt + acc * dt * dt / 2.0 + u * dt * dt * dt / 6.0;
            vel += acc * dt + u * dt * dt / 2.0;
            acc += u * dt;
            vmax = vmax.max(vel.abs());
            amax = amax.max(acc.abs());
        }
        (p, vel, vmax, amax)
    }

    #[test]
    fn each_case_is_a_feasible_rest_to_rest_profile() {
        // cruise; A reached but not V; neither reached; V·J < A² branch.
        for &(d, v, a, j) in &[
            (2.0, 1.5, 5.0, 50.0),
            (0.3, 1.5, 5.0, 50.0),
            (0.005, 1.5, 5.0, 50.0),
            (1.0, 1.0, 5.0, 2.0),
        ] {
            let (p, vel, vmax, amax) = simulate(d, v, a, j);
            assert!((p - d).abs() < 1e-4 * d.max(1.0), "d={d}: p={p}");
            assert!(
                vel.abs() < 1e-3 && vmax <= v * (1.0 + 1e-3) && amax <= a * (1.0 + 1e-3),
                "{vel} {vmax} {amax}"
            );
        }
    }

    #[test]
    fn limits_of_the_closed_form() {
        // Trapezoid: d = 2 m, v = 1, a = 1 → t = d/v + v/a = 3 s.
        assert!((min_time_rest_to_rest(2.0, 1.0, 1.0, f64::INFINITY) - 3.0).abs() < 1e-12);
        // Triangle: d = 0.5, a = 2 → t = 2 sqrt(d/a) = 1 s.
        assert!((min_time_rest_to_rest(0.5, 10.0, 2.0, f64::INFINITY) - 1.0).abs() < 1e-12);
        assert_eq!(min_time_rest_to_rest(0.0, 1.0, 1.0, 1.0), 0.0);
        assert!(min_time_rest_to_rest(1.0, 0.0, 1.0, 1.0).is_infinite());
        // Continuity across the case boundaries (monotone in d).
        let mut last = 0.0;
        for i in 1..2000 {
            let t = min_time_rest_to_rest(i as f64 * 1e-3, 1.5, 5.0, 50.0);
            assert!(t > last);
            last = t;
        }
    }
}
