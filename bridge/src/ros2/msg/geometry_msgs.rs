//! `geometry_msgs/msg`.

use crate::ros2::cdr::{CdrReader, CdrWriter, DecodeError};
use crate::ros2::type_hash::{Field, TypeDescription, ValueType};

use super::std_msgs::{Header, HEADER};
use super::Message;

/// A message of `float64` fields only: the struct, its description and its encoding.
macro_rules! float64_message {
    ($(#[$doc:meta])* $name:ident, $desc:ident, $type_name:literal, [$($field:ident),+]) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name {
            $(
                #[doc = concat!("`float64 ", stringify!($field), "`")]
                pub $field: f64,
            )+
        }

        #[doc = concat!("Type description of [`", stringify!($name), "`].")]
        pub static $desc: TypeDescription = TypeDescription {
            type_name: $type_name,
            fields: &[$(Field::single(stringify!($field), ValueType::Float64)),+],
        };

        impl Message for $name {
            const DESCRIPTION: &'static TypeDescription = &$desc;
            const MIN_CDR_SIZE: usize = 8 * [$(stringify!($field)),+].len();

            fn write(&self, w: &mut CdrWriter) {
                $(w.f64(self.$field);)+
            }

            fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
                Ok(Self { $($field: r.f64()?),+ })
            }
        }
    };
}

float64_message!(
    /// `geometry_msgs/msg/Point`: a position in metres.
    Point, POINT, "geometry_msgs/msg/Point", [x, y, z]
);
float64_message!(
    /// `geometry_msgs/msg/Vector3`: a free vector.
    Vector3, VECTOR3, "geometry_msgs/msg/Vector3", [x, y, z]
);
float64_message!(
    /// `geometry_msgs/msg/Quaternion` (`x y z w`; the `.msg` default is the identity, which
    /// [`Default`] reproduces).
    Quaternion, QUATERNION, "geometry_msgs/msg/Quaternion", [x, y, z, w]
);

impl Default for Point {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }
    }
}

impl Default for Vector3 {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }
    }
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Pose`: position and orientation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pose {
    /// `Point position`
    pub position: Point,
    /// `Quaternion orientation`
    pub orientation: Quaternion,
}

/// Type description of [`Pose`].
pub static POSE: TypeDescription = TypeDescription {
    type_name: "geometry_msgs/msg/Pose",
    fields: &[
        Field::single("position", ValueType::Nested(&POINT)),
        Field::single("orientation", ValueType::Nested(&QUATERNION)),
    ],
};

impl Message for Pose {
    const DESCRIPTION: &'static TypeDescription = &POSE;
    const MIN_CDR_SIZE: usize = Point::MIN_CDR_SIZE + Quaternion::MIN_CDR_SIZE;

    fn write(&self, w: &mut CdrWriter) {
        self.position.write(w);
        self.orientation.write(w);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            position: Point::read(r)?,
            orientation: Quaternion::read(r)?,
        })
    }
}

/// `geometry_msgs/msg/PoseStamped`: a pose with time stamp and frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PoseStamped {
    /// `std_msgs/Header header`
    pub header: Header,
    /// `Pose pose`
    pub pose: Pose,
}

/// Type description of [`PoseStamped`].
pub static POSE_STAMPED: TypeDescription = TypeDescription {
    type_name: "geometry_msgs/msg/PoseStamped",
    fields: &[
        Field::single("header", ValueType::Nested(&HEADER)),
        Field::single("pose", ValueType::Nested(&POSE)),
    ],
};

impl Message for PoseStamped {
    const DESCRIPTION: &'static TypeDescription = &POSE_STAMPED;
    const MIN_CDR_SIZE: usize = Header::MIN_CDR_SIZE + Pose::MIN_CDR_SIZE;

    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        self.pose.write(w);
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            header: Header::read(r)?,
            pose: Pose::read(r)?,
        })
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`: a pose and the row-major 6x6 covariance of
/// (x, y, z, rotation about x, y, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseWithCovariance {
    /// `Pose pose`
    pub pose: Pose,
    /// `float64[36] covariance`
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

/// Type description of [`PoseWithCovariance`].
pub static POSE_WITH_COVARIANCE: TypeDescription = TypeDescription {
    type_name: "geometry_msgs/msg/PoseWithCovariance",
    fields: &[
        Field::single("pose", ValueType::Nested(&POSE)),
        Field::array("covariance", ValueType::Float64, 36),
    ],
};

impl Message for PoseWithCovariance {
    const DESCRIPTION: &'static TypeDescription = &POSE_WITH_COVARIANCE;
    const MIN_CDR_SIZE: usize = Pose::MIN_CDR_SIZE + 36 * 8;

    fn write(&self, w: &mut CdrWriter) {
        self.pose.write(w);
        for c in self.covariance {
            w.f64(c);
        }
    }

    fn read(r: &mut CdrReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            pose: Pose::read(r)?,
            covariance: r.f64_array()?,
        })
    }
}
