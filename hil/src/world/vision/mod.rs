//! The vision stand-in: [`sim`] generates what the seed's OWLv2 + FoundationPose pipeline would
//! publish about the scene, and [`ipc`] serves it on iceoryx2 where that pipeline would.

pub mod ipc;
pub mod sim;

pub use self::ipc::{spawn_ipc, SceneClock, VisionIpc, VisionIpcError, VisionIpcStats};
pub use self::sim::{
    DetectionFailure, PoseObservation, QueryOutcome, VisionConfig, VisionSim, VISION_STREAM,
};
