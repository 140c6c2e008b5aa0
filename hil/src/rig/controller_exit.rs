//! The controller's exit summary (`lbr-controller summary:` on its stderr) as figures.

use serde::Serialize;

/// Figures of the controller's exit summary (`lbr-controller summary:` on its stderr).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ControllerExit {
    /// Datagrams that failed to decode.
    pub decode_errors: u64,
    /// Datagrams dropped for a foreign source.
    pub foreign_dropped: u64,
    /// Datagrams that decoded but carried NaN/Inf (0 if the controller does not report it).
    pub non_finite_dropped: u64,
    /// Datagrams dropped as older than one already answered (0 if not reported).
    pub out_of_order_dropped: u64,
    /// Segments rejected.
    pub rejections: u64,
    /// Reason code of the last rejection (0 = none; 100 = not accepting, e.g. fault hold).
    pub last_rejection: u64,
    /// Supervisor word at exit (flags, latched fault code in bits 16..24); the rig's own stop
    /// sets some, so it is informative only, not a fault count.
    pub supervisor_flags: u64,
    /// Whether the arm was at rest when the controller ended.
    pub stopped_at_rest: bool,
    /// Longest receive → send time of one cycle of its RT thread, in µs (0 if not reported). A
    /// value of tens of ms is the host holding the SCHED_FIFO thread off in mid-cycle.
    pub cycle_max_us: u64,
    /// Largest |τ_ext| per joint while commanding without a fault, N·m (the contact check's
    /// margin; absent from controllers before fault 108).
    pub max_external_torque_nm: Option<[f64; 7]>,
}

impl ControllerExit {
    /// Datagrams the controller dropped for any reason (decode, foreign source, NaN, order).
    pub fn datagrams_dropped(&self) -> u64 {
        self.decode_errors
            + self.foreign_dropped
            + self.non_finite_dropped
            + self.out_of_order_dropped
    }
}

/// Parses the controller's exit summary out of its stderr text; `None` if there is none (the
/// controller did not end cleanly).
pub fn parse_controller_exit(text: &str) -> Option<ControllerExit> {
    let at = text.rfind("lbr-controller summary:")?;
    let tail = text.get(at..)?;
    let field = |key: &str| -> Option<&str> {
        let pat = format!("{key}=");
        let start = tail.find(&pat)? + pat.len();
        tail.get(start..)?.split_whitespace().next()
    };
    let num = |key: &str| field(key).and_then(|v| v.parse::<u64>().ok());
    Some(ControllerExit {
        decode_errors: num("decode_errors")?,
        foreign_dropped: num("foreign_dropped")?,
        non_finite_dropped: num("non_finite_dropped").unwrap_or(0),
        out_of_order_dropped: num("out_of_order_dropped").unwrap_or(0),
        rejections: num("rejections")?,
        last_rejection: num("last_rejection").unwrap_or(0),
        supervisor_flags: field("supervisor_flags")
            .and_then(|v| u64::from_str_radix(v.trim_start_matches("0x"), 16).ok())
            .unwrap_or(0),
        stopped_at_rest: field("stopped_at_rest") == Some("true"),
        cycle_max_us: tail
            .find("latency recv->send:")
            .and_then(|i| tail.get(i..))
            .and_then(|l| l.split_whitespace().find_map(|w| w.strip_prefix("max=")))
            .and_then(|v| v.trim_end_matches("us").parse::<f64>().ok())
            .map_or(0, |us| us.round() as u64),
        max_external_torque_nm: field("max_external_torque_nm").and_then(parse_joints),
    })
}

/// `[a,b,c,d,e,f,g]` → seven numbers.
fn parse_joints(v: &str) -> Option<[f64; 7]> {
    let inner = v.strip_prefix('[')?.strip_suffix(']')?;
    let mut out = [0.0; 7];
    let mut n = 0;
    for part in inner.split(',') {
        *out.get_mut(n)? = part.trim().parse().ok()?;
        n += 1;
    }
    (n == 7).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn controller_exit_summary_is_parsed() {
        let text = "lbr-controller: up\nlbr-controller summary: rt ok\n  received=1000 sent=998 \
                    foreign_dropped=3 decode_errors=17 out_of_order_dropped=4 timeouts=2 segments_in=40 states_out=200 \
                    cycles=1000 active_segment=40 rejections=5 last_rejection=11 \
                    supervisor_flags=0x0 stopped_at_rest=true \
                    max_external_torque_nm=[1.5,12.0,0.3,4.2,0.0,1.1,0.1]\nlatency recv->send: n=62579 \
                    p50=25us p90=29us p99=51us p99.9=77us max=100176.5us\n";
        let c = parse_controller_exit(text).expect("summary");
        assert_eq!(
            c,
            ControllerExit {
                decode_errors: 17,
                foreign_dropped: 3,
                non_finite_dropped: 0,
                out_of_order_dropped: 4,
                rejections: 5,
                last_rejection: 11,
                supervisor_flags: 0,
                stopped_at_rest: true,
                cycle_max_us: 100_177,
                max_external_torque_nm: Some([1.5, 12.0, 0.3, 4.2, 0.0, 1.1, 0.1]),
            }
        );
        assert_eq!(parse_joints("[1,2,3,4,5,6]"), None);
        assert_eq!(parse_joints("[1,2,3,4,5,6,7,8]"), None);
        assert_eq!(parse_joints("[1,2,x,4,5,6,7]"), None);
        assert_eq!(
            parse_controller_exit("lbr-controller: IPC thread panicked"),
            None
        );
    }
}
