//! `std_msgs/msg`.

use crate::ros2::cdr::{CdrReader, CdrWriter, DecodeError};
use crate::ros2::type_hash::{Field, TypeDescription, ValueType};

use super::builtin_interfaces::{Time, TIME};
use super::Message;

/// `std_msgs/msg/Header`: time stamp and coordinate frame.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Header {
    /// `builtin_interfaces/Time stamp`
    pub stamp: Time,
    /// `string frame_id`
    pub frame_id: String,
}

/// Type description of [`Header`].
pub static HEADER: TypeDescription = TypeDescription {
    type_name: "std_msgs/msg/Header",
    fields: &[
        Field::single("stamp", ValueType::Nested(&TIME)),
        Field::single("frame_id", ValueType::String),
    ],
};

impl Message for Header {
    const DESCRIPTION: &'static TypeDescription = &HEADER;
    const MIN_CDR_SIZE: usize = Time::MIN_CDR_SIZE + 4;

    fn write(&self, w: &mut CdrWriter) {
        self.stamp.write(w);
        w.string(&self.frame_id);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            stamp: Time::read(r)?,
            frame_id: r.string()?,
        })
    }
}

/// `std_msgs/msg/String` (named `StringMsg` here so it does not shadow Rust's `String`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StringMsg {
    /// `string data`
    pub data: String,
}

/// Type description of [`StringMsg`].
pub static STRING: TypeDescription = TypeDescription {
    type_name: "std_msgs/msg/String",
    fields: &[Field::single("data", ValueType::String)],
};

impl Message for StringMsg {
    const DESCRIPTION: &'static TypeDescription = &STRING;
    const MIN_CDR_SIZE: usize = 4;

    fn write(&self, w: &mut CdrWriter) {
        w.string(&self.data);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self { data: r.string()? })
    }
}
