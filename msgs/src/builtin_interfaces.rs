//! builtin_interfaces: `Time` and `Duration`, and their conversions to `std::time` and
//! nanoseconds.

use serde::{Deserialize, Serialize};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::schema::ros_message;

const NANOS_PER_SEC: i64 = 1_000_000_000;

/// builtin_interfaces/Time: seconds and nanoseconds since the epoch of its clock.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// builtin_interfaces/Duration: a signed span, `sec` may be negative, `nanosec` is always
/// in `[0, 1e9)`.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TimeError {
    #[error("{field}: {nanos} ns is outside the range of a ROS int32 seconds field")]
    OutOfRange { field: &'static str, nanos: i128 },
    #[error("{field}: nanosec {nanosec} is not below 1e9")]
    Nanosec { field: &'static str, nanosec: u32 },
    #[error("{field}: negative value {nanos} ns has no std::time equivalent")]
    Negative { field: &'static str, nanos: i64 },
}

fn split_nanos(nanos: i128, field: &'static str) -> Result<(i32, u32), TimeError> {
    let sec = nanos.div_euclid(NANOS_PER_SEC as i128);
    let nanosec = nanos.rem_euclid(NANOS_PER_SEC as i128) as u32;
    let sec = i32::try_from(sec).map_err(|_| TimeError::OutOfRange { field, nanos })?;
    Ok((sec, nanosec))
}

macro_rules! time_like {
    ($ty:ident, $field:literal) => {
        impl $ty {
            pub const ZERO: $ty = $ty { sec: 0, nanosec: 0 };

            /// From signed nanoseconds (negative values give a negative `sec` and a
            /// non-negative `nanosec`, as ROS normalises them).
            pub fn from_nanos(nanos: i64) -> Result<Self, TimeError> {
                let (sec, nanosec) = split_nanos(nanos as i128, $field)?;
                Ok(Self { sec, nanosec })
            }

            /// Signed nanoseconds. Always representable: 2^31 s is about 2.1e18 ns.
            pub fn to_nanos(&self) -> i64 {
                self.sec as i64 * NANOS_PER_SEC + self.nanosec as i64
            }

            /// Seconds as a float, for rates and plots.
            pub fn as_secs_f64(&self) -> f64 {
                self.sec as f64 + self.nanosec as f64 * 1e-9
            }

            /// Rejects a `nanosec` of 1e9 or more, which ROS never produces.
            pub fn validate(&self) -> Result<(), TimeError> {
                if self.nanosec >= NANOS_PER_SEC as u32 {
                    return Err(TimeError::Nanosec {
                        field: $field,
                        nanosec: self.nanosec,
                    });
                }
                Ok(())
            }
        }
    };
}
time_like!(Time, "builtin_interfaces/Time");
time_like!(Duration, "builtin_interfaces/Duration");

impl Time {
    /// The wall clock now.
    pub fn now() -> Self {
        Self::try_from(SystemTime::now()).unwrap_or_default()
    }

    /// Time elapsed from `earlier` to `self` (negative when `self` is earlier).
    pub fn since(&self, earlier: Time) -> Duration {
        let nanos = self.to_nanos() - earlier.to_nanos();
        let (sec, nanosec) = split_nanos(nanos as i128, "builtin_interfaces/Duration")
            .unwrap_or((i32::MAX, 999_999_999));
        Duration { sec, nanosec }
    }
}

impl TryFrom<SystemTime> for Time {
    type Error = TimeError;
    fn try_from(t: SystemTime) -> Result<Self, TimeError> {
        let nanos = match t.duration_since(UNIX_EPOCH) {
            Ok(d) => d.as_nanos() as i128,
            Err(e) => -(e.duration().as_nanos() as i128),
        };
        let (sec, nanosec) = split_nanos(nanos, "builtin_interfaces/Time")?;
        Ok(Self { sec, nanosec })
    }
}

impl From<Time> for SystemTime {
    fn from(t: Time) -> SystemTime {
        let nanos = t.to_nanos();
        if nanos >= 0 {
            UNIX_EPOCH + std::time::Duration::from_nanos(nanos as u64)
        } else {
            UNIX_EPOCH - std::time::Duration::from_nanos(nanos.unsigned_abs())
        }
    }
}

impl TryFrom<std::time::Duration> for Duration {
    type Error = TimeError;
    fn try_from(d: std::time::Duration) -> Result<Self, TimeError> {
        let (sec, nanosec) = split_nanos(d.as_nanos() as i128, "builtin_interfaces/Duration")?;
        Ok(Self { sec, nanosec })
    }
}

impl TryFrom<Duration> for std::time::Duration {
    type Error = TimeError;
    fn try_from(d: Duration) -> Result<Self, TimeError> {
        d.validate()?;
        let nanos = d.to_nanos();
        if nanos < 0 {
            return Err(TimeError::Negative {
                field: "builtin_interfaces/Duration",
                nanos,
            });
        }
        Ok(std::time::Duration::from_nanos(nanos as u64))
    }
}

ros_message!(
    Time,
    "builtin_interfaces",
    "Time",
    "int32 sec\nuint32 nanosec\n",
    []
);
ros_message!(
    Duration,
    "builtin_interfaces",
    "Duration",
    "int32 sec\nuint32 nanosec\n",
    []
);
