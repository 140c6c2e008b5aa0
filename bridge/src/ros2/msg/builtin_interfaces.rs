//! `builtin_interfaces/msg`.

use crate::ros2::cdr::{CdrReader, CdrWriter, DecodeError};
use crate::ros2::type_hash::{Field, TypeDescription, ValueType};

use super::Message;

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds (the latter in `[0, 1e9)`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Time {
    /// `int32 sec`
    pub sec: i32,
    /// `uint32 nanosec`
    pub nanosec: u32,
}

/// Type description of [`Time`].
pub static TIME: TypeDescription = TypeDescription {
    type_name: "builtin_interfaces/msg/Time",
    fields: &[
        Field::single("sec", ValueType::Int32),
        Field::single("nanosec", ValueType::Uint32),
    ],
};

impl Message for Time {
    const DESCRIPTION: &'static TypeDescription = &TIME;
    const MIN_CDR_SIZE: usize = 8;

    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            sec: r.i32()?,
            nanosec: r.u32()?,
        })
    }
}
