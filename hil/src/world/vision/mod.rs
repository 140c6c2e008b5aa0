//! The vision stand-in: [`sim`] generates what the seed's OWLv2 + FoundationPose pipeline would
//! publish about the scene, and [`ipc`] serves it on iceoryx2 where that pipeline would.
//! [`zenoh_node`] (feature `zenoh`) serves the same generator from a process of its own over
//! zenoh, as a vision host would, fed the world's state by the rig through [`truth`].

pub mod ipc;
pub mod sim;
pub mod truth;
#[cfg(feature = "zenoh")]
pub mod zenoh_node;

pub use self::ipc::{spawn_ipc, SceneClock, VisionIpc, VisionIpcError, VisionIpcStats};
pub use self::sim::{
    DetectionFailure, PoseObservation, QueryOutcome, VisionConfig, VisionSim, VISION_STREAM,
};
