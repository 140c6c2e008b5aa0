//! `sensor_msgs/msg`.

use crate::ros2::cdr::{CdrReader, CdrWriter, DecodeError};
use crate::ros2::type_hash::{Field, TypeDescription, ValueType};

use super::std_msgs::{Header, HEADER};
use super::Message;

/// `sensor_msgs/msg/JointState`: per joint name, position, velocity and effort (any of the
/// three arrays may be empty).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointState {
    /// `std_msgs/Header header`
    pub header: Header,
    /// `string[] name`
    pub name: Vec<String>,
    /// `float64[] position` (rad or m)
    pub position: Vec<f64>,
    /// `float64[] velocity` (rad/s or m/s)
    pub velocity: Vec<f64>,
    /// `float64[] effort` (N m or N)
    pub effort: Vec<f64>,
}

/// Type description of [`JointState`].
pub static JOINT_STATE: TypeDescription = TypeDescription {
    type_name: "sensor_msgs/msg/JointState",
    fields: &[
        Field::single("header", ValueType::Nested(&HEADER)),
        Field::sequence("name", ValueType::String),
        Field::sequence("position", ValueType::Float64),
        Field::sequence("velocity", ValueType::Float64),
        Field::sequence("effort", ValueType::Float64),
    ],
};

impl Message for JointState {
    const DESCRIPTION: &'static TypeDescription = &JOINT_STATE;
    const MIN_CDR_SIZE: usize = Header::MIN_CDR_SIZE + 16;

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string_seq(&self.name);
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            header: Header::read(r)?,
            name: r.string_seq()?,
            position: r.f64_seq()?,
            velocity: r.f64_seq()?,
            effort: r.f64_seq()?,
        })
    }
}
