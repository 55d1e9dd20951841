//! Watching a run from outside: an [`Observer`] sees every hand-camera frame of the loop as the
//! law will (image, depth, the detector's boxes, the arm's state) and every command of the servo
//! law (feature error, camera twist), e.g. to record it as a ROS 2 bag (`vservo run --record
//! FILE.mcap`, `vservo_ros::run_bag`).
//!
//! Conventions: `t` is simulation time (s) at the frame's capture; `q`, `q_dot` the arm's
//! joint angles (rad) and velocities (rad/s) then; boxes `[u0, v0, u1, v1]` in continuous pixel
//! coordinates (see [`crate::detector`]). An observer that fails stops the run with its error.

use crate::detector::Detection;
use crate::error::Result;
use vservo_robot::Chain;
use vservo_vision::Intrinsics;

/// One hand-camera frame of the loop.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// Capture time (s).
    pub t: f64,
    /// Joint angles (rad).
    pub q: [f64; 6],
    /// Joint velocities (rad/s).
    pub q_dot: [f64; 6],
    /// The arm (joint names, link frames, camera mount).
    pub chain: &'a Chain,
    /// The hand camera.
    pub intrinsics: &'a Intrinsics,
    /// RGB8, row-major.
    pub rgb: &'a [u8],
    /// Metric depth (m), non-finite where nothing is seen.
    pub depth: &'a [f32],
    /// Every detection of the frame.
    pub detections: &'a [Detection],
    /// The phase of the loop (`retract`, `acquire`, `approach`, `servo`, `track`).
    pub phase: &'a str,
}

/// One command of the servo law (servo and track phases).
#[derive(Debug, Clone, Copy)]
pub struct ControlView<'a> {
    /// Time of the control step (s).
    pub t: f64,
    /// The feature error `s − s*` the law used (normalised image coordinates).
    pub feature_error: &'a [f64],
    /// The commanded camera twist `c_J q̇` (m/s, rad/s, camera frame).
    pub camera_twist: [f64; 6],
}

/// Sees every hand-camera frame and every servo command of a run.
pub trait Observer {
    /// Called once per camera frame, after detection.
    fn frame(&mut self, view: &FrameView<'_>) -> Result<()>;

    /// Called once per command of the servo law (not for holds). Default: nothing.
    fn control(&mut self, _view: &ControlView<'_>) -> Result<()> {
        Ok(())
    }
}

/// The observer that does nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoObserver;

impl Observer for NoObserver {
    fn frame(&mut self, _: &FrameView<'_>) -> Result<()> {
        Ok(())
    }
}
