//! Measurements of the host the rig runs on.

/// Steal time of all CPUs so far (/proc/stat `cpu` line, 8th value, in USER_HZ = 1/100 s
/// ticks), in ms.
pub fn host_steal_ms() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    let line = text.lines().find(|l| l.starts_with("cpu "))?;
    let ticks: u64 = line.split_whitespace().nth(8)?.parse().ok()?;
    Some(ticks * 10)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_os = "linux")]
    #[test]
    fn host_steal_is_read_and_does_not_go_back() {
        let a = host_steal_ms().expect("/proc/stat steal");
        let b = host_steal_ms().expect("/proc/stat steal");
        assert!(b >= a);
    }
}
