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

impl Time {
    const NANOS_PER_SEC: i64 = 1_000_000_000;

    /// The time `ns` nanoseconds after the epoch of its clock (negative: before it), or `None`
    /// when the seconds do not fit the message's `int32` (before 1901 or after 2038 on the Unix
    /// epoch).
    #[must_use]
    pub fn from_nanos(ns: i64) -> Option<Self> {
        let sec = i32::try_from(ns.div_euclid(Self::NANOS_PER_SEC)).ok()?;
        let nanosec = u32::try_from(ns.rem_euclid(Self::NANOS_PER_SEC)).ok()?;
        Some(Self { sec, nanosec })
    }

    /// Nanoseconds after the epoch. Exact for every value, including a `nanosec` of a second or
    /// more as a careless writer may send.
    #[must_use]
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * Self::NANOS_PER_SEC + i64::from(self.nanosec)
    }

    /// True when `nanosec` is below one second, as the message definition requires.
    #[must_use]
    pub fn is_normalized(&self) -> bool {
        i64::from(self.nanosec) < Self::NANOS_PER_SEC
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nanoseconds_convert_both_ways() {
        let t = Time::from_nanos(-1_700_000_000).unwrap();
        // -1.7 s is {sec: -2, nanosec: 3e8}, as the message definition's own example says.
        assert_eq!(
            t,
            Time {
                sec: -2,
                nanosec: 300_000_000
            }
        );
        assert_eq!(t.as_nanos(), -1_700_000_000);
        assert_eq!(Time::from_nanos(i64::MAX), None);
        let unnormalized = Time {
            sec: 1,
            nanosec: 1_500_000_000,
        };
        assert!(!unnormalized.is_normalized());
        assert_eq!(unnormalized.as_nanos(), 2_500_000_000);
    }
}
