//! `vision_msgs/msg` (vision_msgs 4.x, the release shipped for Jazzy): what ROS 2 pose
//! pipelines publish for detected objects.

use crate::ros2::cdr::{CdrReader, CdrWriter, DecodeError};
use crate::ros2::type_hash::{Field, TypeDescription, ValueType};

use super::geometry_msgs::{
    Pose, PoseWithCovariance, Vector3, POSE, POSE_WITH_COVARIANCE, VECTOR3,
};
use super::std_msgs::{Header, HEADER};
use super::{read_seq, write_seq, Message};

/// `vision_msgs/msg/ObjectHypothesis`: a class and its score.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObjectHypothesis {
    /// `string class_id` (here: the object phrase, e.g. "orange drill")
    pub class_id: String,
    /// `float64 score`, by convention in `[0, 1]`
    pub score: f64,
}

/// Type description of [`ObjectHypothesis`].
pub static OBJECT_HYPOTHESIS: TypeDescription = TypeDescription {
    type_name: "vision_msgs/msg/ObjectHypothesis",
    fields: &[
        Field::single("class_id", ValueType::String),
        Field::single("score", ValueType::Float64),
    ],
};

impl Message for ObjectHypothesis {
    const DESCRIPTION: &'static TypeDescription = &OBJECT_HYPOTHESIS;
    const MIN_CDR_SIZE: usize = 4 + 8;

    fn write(&self, w: &mut CdrWriter) {
        w.string(&self.class_id);
        w.f64(self.score);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            class_id: r.string()?,
            score: r.f64()?,
        })
    }
}

/// `vision_msgs/msg/ObjectHypothesisWithPose`: a hypothesis with the object's 6D pose.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObjectHypothesisWithPose {
    /// `ObjectHypothesis hypothesis`
    pub hypothesis: ObjectHypothesis,
    /// `geometry_msgs/PoseWithCovariance pose`
    pub pose: PoseWithCovariance,
}

/// Type description of [`ObjectHypothesisWithPose`].
pub static OBJECT_HYPOTHESIS_WITH_POSE: TypeDescription = TypeDescription {
    type_name: "vision_msgs/msg/ObjectHypothesisWithPose",
    fields: &[
        Field::single("hypothesis", ValueType::Nested(&OBJECT_HYPOTHESIS)),
        Field::single("pose", ValueType::Nested(&POSE_WITH_COVARIANCE)),
    ],
};

impl Message for ObjectHypothesisWithPose {
    const DESCRIPTION: &'static TypeDescription = &OBJECT_HYPOTHESIS_WITH_POSE;
    const MIN_CDR_SIZE: usize = ObjectHypothesis::MIN_CDR_SIZE + PoseWithCovariance::MIN_CDR_SIZE;

    fn write(&self, w: &mut CdrWriter) {
        self.hypothesis.write(w);
        self.pose.write(w);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            hypothesis: ObjectHypothesis::read(r)?,
            pose: PoseWithCovariance::read(r)?,
        })
    }
}

/// `vision_msgs/msg/BoundingBox3D`: a box by centre pose and full size in metres.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BoundingBox3D {
    /// `geometry_msgs/Pose center`
    pub center: Pose,
    /// `geometry_msgs/Vector3 size`
    pub size: Vector3,
}

/// Type description of [`BoundingBox3D`].
pub static BOUNDING_BOX_3D: TypeDescription = TypeDescription {
    type_name: "vision_msgs/msg/BoundingBox3D",
    fields: &[
        Field::single("center", ValueType::Nested(&POSE)),
        Field::single("size", ValueType::Nested(&VECTOR3)),
    ],
};

impl Message for BoundingBox3D {
    const DESCRIPTION: &'static TypeDescription = &BOUNDING_BOX_3D;
    const MIN_CDR_SIZE: usize = Pose::MIN_CDR_SIZE + Vector3::MIN_CDR_SIZE;

    fn write(&self, w: &mut CdrWriter) {
        self.center.write(w);
        self.size.write(w);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            center: Pose::read(r)?,
            size: Vector3::read(r)?,
        })
    }
}

/// `vision_msgs/msg/Detection3D`: one detected object with its class hypotheses.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Detection3D {
    /// `std_msgs/Header header`
    pub header: Header,
    /// `ObjectHypothesisWithPose[] results`
    pub results: Vec<ObjectHypothesisWithPose>,
    /// `BoundingBox3D bbox`
    pub bbox: BoundingBox3D,
    /// `string id` (tracking id, may be empty)
    pub id: String,
}

/// Type description of [`Detection3D`].
pub static DETECTION_3D: TypeDescription = TypeDescription {
    type_name: "vision_msgs/msg/Detection3D",
    fields: &[
        Field::single("header", ValueType::Nested(&HEADER)),
        Field::sequence("results", ValueType::Nested(&OBJECT_HYPOTHESIS_WITH_POSE)),
        Field::single("bbox", ValueType::Nested(&BOUNDING_BOX_3D)),
        Field::single("id", ValueType::String),
    ],
};

impl Message for Detection3D {
    const DESCRIPTION: &'static TypeDescription = &DETECTION_3D;
    const MIN_CDR_SIZE: usize = Header::MIN_CDR_SIZE + 4 + BoundingBox3D::MIN_CDR_SIZE + 4;

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        write_seq(w, &self.results);
        self.bbox.write(w);
        w.string(&self.id);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            header: Header::read(r)?,
            results: read_seq(r)?,
            bbox: BoundingBox3D::read(r)?,
            id: r.string()?,
        })
    }
}

/// `vision_msgs/msg/Detection3DArray`: all detections of one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Detection3DArray {
    /// `std_msgs/Header header`
    pub header: Header,
    /// `Detection3D[] detections`
    pub detections: Vec<Detection3D>,
}

/// Type description of [`Detection3DArray`].
pub static DETECTION_3D_ARRAY: TypeDescription = TypeDescription {
    type_name: "vision_msgs/msg/Detection3DArray",
    fields: &[
        Field::single("header", ValueType::Nested(&HEADER)),
        Field::sequence("detections", ValueType::Nested(&DETECTION_3D)),
    ],
};

impl Message for Detection3DArray {
    const DESCRIPTION: &'static TypeDescription = &DETECTION_3D_ARRAY;
    const MIN_CDR_SIZE: usize = Header::MIN_CDR_SIZE + 4;

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        write_seq(w, &self.detections);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            header: Header::read(r)?,
            detections: read_seq(r)?,
        })
    }
}
