//! The iceoryx2 services the bridge opens, and in which direction. This list is all of them:
//! nothing that moves the arm directly — trajectory segments (`controller/segment`), gripper
//! commands, controller configuration — is ever opened, so it can neither leave nor enter the
//! host through the bridge.

use lbrgrasp_shared::msg::{
    ServiceSpec, SERVICE_CONTROLLER_STATE, SERVICE_OBJECT_POSE, SERVICE_PLANNER_COMMAND,
    SERVICE_PLANNER_STATUS, SERVICE_VISION_QUERY,
};

/// Which way a service's samples cross the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// iceoryx2 → zenoh: the bridge subscribes on this host.
    Out,
    /// zenoh → iceoryx2: the bridge publishes on this host.
    In,
}

/// Every service the bridge opens, with its direction.
pub const BRIDGED: [(ServiceSpec, Direction); 5] = [
    (SERVICE_CONTROLLER_STATE, Direction::Out),
    (SERVICE_PLANNER_STATUS, Direction::Out),
    (SERVICE_VISION_QUERY, Direction::Out),
    (SERVICE_PLANNER_COMMAND, Direction::In),
    (SERVICE_OBJECT_POSE, Direction::In),
];

/// True if the bridge opens `spec` (by name).
#[must_use]
pub fn is_bridged(spec: &ServiceSpec) -> bool {
    BRIDGED.iter().any(|(s, _)| s.name == spec.name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lbrgrasp_shared::msg::{SERVICE_GRIPPER_COMMAND, SERVICE_SEGMENT};

    #[test]
    fn nothing_that_moves_the_arm_is_bridged() {
        assert!(!is_bridged(&SERVICE_SEGMENT));
        assert!(!is_bridged(&SERVICE_GRIPPER_COMMAND));
        for (spec, _) in BRIDGED {
            assert!(
                !spec.name.starts_with("controller/") || spec.name == "controller/state",
                "{}",
                spec.name
            );
            assert!(!spec.name.starts_with("gripper/"), "{}", spec.name);
        }
        // What comes in goes to the planner only; the controller reads none of it.
        let inbound: Vec<_> = BRIDGED
            .iter()
            .filter(|(_, d)| *d == Direction::In)
            .map(|(s, _)| s.name)
            .collect();
        assert_eq!(inbound, ["planner/command", "vision/object_pose"]);
    }
}
