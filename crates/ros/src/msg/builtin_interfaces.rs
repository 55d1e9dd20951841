//! `builtin_interfaces`: time stamps and durations.
//!
//! A [`Time`] is `sec` seconds plus `nanosec` ∈ [0, 10⁹) nanoseconds since the clock's epoch; in
//! vservo the clock is simulation time, zero at the start of a run.

use super::message;
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds in [0, 10⁹).
    pub nanosec: u32,
}
message!(
    Time,
    "builtin_interfaces",
    "Time",
    "int32 sec\nuint32 nanosec\n",
    []
);

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds in [0, 10⁹).
    pub nanosec: u32,
}
message!(
    Duration,
    "builtin_interfaces",
    "Duration",
    "int32 sec\nuint32 nanosec\n",
    []
);

const NS: i64 = 1_000_000_000;

fn split_nanos(ns: i64) -> (i32, u32) {
    let sec = ns
        .div_euclid(NS)
        .clamp(i64::from(i32::MIN), i64::from(i32::MAX));
    (sec as i32, ns.rem_euclid(NS) as u32)
}

fn nanos_of_seconds(t: f64) -> i64 {
    // Saturating float → int conversion; NaN maps to 0.
    (t * 1e9).round() as i64
}

impl Time {
    /// The time `ns` nanoseconds after the epoch.
    #[must_use]
    pub fn from_nanos(ns: i64) -> Self {
        let (sec, nanosec) = split_nanos(ns);
        Self { sec, nanosec }
    }

    /// The time `t` seconds after the epoch, rounded to the nanosecond (NaN gives 0).
    #[must_use]
    pub fn from_seconds(t: f64) -> Self {
        Self::from_nanos(nanos_of_seconds(t))
    }

    /// Nanoseconds since the epoch.
    #[must_use]
    pub fn nanos(&self) -> i64 {
        i64::from(self.sec) * NS + i64::from(self.nanosec)
    }

    /// Seconds since the epoch.
    #[must_use]
    pub fn seconds(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

impl Duration {
    /// A duration of `t` seconds, rounded to the nanosecond (NaN gives 0).
    #[must_use]
    pub fn from_seconds(t: f64) -> Self {
        let (sec, nanosec) = split_nanos(nanos_of_seconds(t));
        Self { sec, nanosec }
    }

    /// The duration in seconds.
    #[must_use]
    pub fn seconds(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_split_into_sec_and_nanosec() {
        assert_eq!(
            Time::from_seconds(1.25),
            Time {
                sec: 1,
                nanosec: 250_000_000
            }
        );
        // Negative times keep nanosec in [0, 1e9), as ROS requires.
        assert_eq!(
            Time::from_seconds(-0.25),
            Time {
                sec: -1,
                nanosec: 750_000_000
            }
        );
        assert_eq!(Time::from_seconds(f64::NAN), Time::default());
        assert_eq!(Time::from_seconds(0.1).nanos(), 100_000_000);
        assert_eq!(Duration::from_seconds(2.5).seconds(), 2.5);
    }
}
