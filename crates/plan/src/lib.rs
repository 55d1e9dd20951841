//! # vservo-plan
//!
//! Joint-space trajectory planning for the paper's dataset (Hao, Zhang, Honarvar Shakibaei Asli,
//! *Electronics* 2024, 13, 3487, §3.3 and §4.3): the 3-5-3 spline in closed form with exact peaks
//! ([`spline`]), segment durations by PSO ([`pso`], [`cost`]) and by an exact ratio search
//! ([`ratio`]), a time-optimal rsruckig reference ([`reference`]), random waypoints from the
//! reachable workspace ([`waypoints`]), one planned trajectory for the figures ([`plan`]) and the
//! trajectory dataset with its CSV and Parquet writers ([`dataset`]).
//!
//! Units are SI (rad, rad/s, rad/s², s, m); joint vectors are [`vservo_robot::math::JointVec`].

pub mod cost;
pub mod dataset;
pub mod error;
pub mod figures;
pub mod motion;
pub mod plan;
pub mod pso;
pub mod ratio;
pub mod reference;
pub mod spline;
pub mod waypoints;

pub use error::{Error, Result};
pub use spline::{Durations, JointSpline, LimitUsage, Peaks, Spline353};
