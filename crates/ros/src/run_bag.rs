//! A closed-loop run as a ROS 2 bag (`vservo run --record FILE.mcap`): per hand-camera frame,
//! `/joint_states`, `/tf` (world → base_link → link1 … flange → hand_camera_optical_frame),
//! the hand camera's rgb8 image, 32FC1 depth (m) and camera info, and the detector's boxes as
//! `vision_msgs/Detection2DArray` on `/vservo/detections`; topic names from [`Topics`].
//!
//! Stamps are simulation time, so the same seed gives the same bytes (see [`crate::record`]).
//! Boxes arrive in continuous pixel coordinates `[u0, v0, u1, v1)` (pixel `(i, j)` covers
//! `[i, i + 1) × [j, j + 1)`) and are stored over the inclusive pixel indices they touch,
//! clamped to the image, as [`convert::detection`] expects.
//!
//! The feature error `s − s*` of each servo command goes to `/vservo/feature_error`
//! (std_msgs/Float64MultiArray) and its camera twist to `/vservo/camera_twist`
//! (geometry_msgs/TwistStamped, hand camera optical frame), stamped with the control step's time.
//!
//! [`RunBag`] is a `vservo_run::Observer`: `vservo_run::run_observed(…, &mut bag)` records a run.

use std::path::Path;

use crate::config::Topics;
use crate::convert::{self, HAND_CAMERA_FRAME};
use crate::error::Result;
use crate::msg::builtin_interfaces::Time;
use crate::msg::std_msgs::{Float64MultiArray, Header};
use crate::record::{RecordSummary, Recorder};
use vservo_robot::math::JointVec;
use vservo_run::{ControlView, FrameView, Observer};
use vservo_vision::Camera;

/// Writes the frames of a run into an MCAP bag.
pub struct RunBag {
    recorder: Recorder,
    topics: Topics,
}

impl RunBag {
    /// Starts a bag that [`RunBag::finish`] will place at `path`.
    pub fn create(path: impl AsRef<Path>, topics: Topics) -> Result<Self> {
        Ok(Self {
            recorder: Recorder::create(path)?,
            topics,
        })
    }

    /// Records one frame.
    pub fn record_frame(&mut self, f: &FrameView<'_>) -> Result<()> {
        let stamp = Time::from_seconds(f.t);
        let q = JointVec::from(f.q);
        let q_dot = JointVec::from(f.q_dot);
        let js = convert::joint_state(f.chain, stamp, &q, Some(&q_dot));
        self.recorder.write(&self.topics.joint_states, stamp, &js)?;
        let tf = convert::tf_message(convert::arm_transforms(f.chain, stamp, &q));
        self.recorder.write(&self.topics.tf, stamp, &tf)?;
        let header = Header::new(stamp, HAND_CAMERA_FRAME);
        let (w, h) = (
            f.intrinsics.width_px as usize,
            f.intrinsics.height_px as usize,
        );
        let cam = &self.topics.hand_camera;
        let info = convert::camera_info(&Camera::pinhole(*f.intrinsics), header.clone());
        let image = convert::rgb8_image(header.clone(), w, h, f.rgb)?;
        self.recorder.write(&cam.image, stamp, &image)?;
        self.recorder.write(&cam.camera_info, stamp, &info)?;
        let depth = convert::depth_image(header.clone(), w, h, f.depth)?;
        self.recorder.write(&cam.depth, stamp, &depth)?;
        self.recorder.write(&cam.depth_camera_info, stamp, &info)?;
        let dets = f
            .detections
            .iter()
            .filter_map(|d| {
                pixel_indices(&d.box_px, w, h)
                    .map(|px| convert::detection(header.clone(), &d.class, d.score, px))
            })
            .collect();
        self.recorder.write(
            &self.topics.detections,
            stamp,
            &convert::detections(header, dets),
        )?;
        Ok(())
    }

    /// Records one servo command: its feature error and camera twist.
    pub fn record_control(&mut self, c: &ControlView<'_>) -> Result<()> {
        let stamp = Time::from_seconds(c.t);
        let e = Float64MultiArray {
            data: c.feature_error.to_vec(),
            ..Default::default()
        };
        self.recorder.write(&self.topics.feature_error, stamp, &e)?;
        let twist = convert::twist_stamped(stamp, HAND_CAMERA_FRAME, &c.camera_twist);
        self.recorder
            .write(&self.topics.camera_twist, stamp, &twist)
    }

    /// Closes the bag (summary, index) and moves it into place.
    pub fn finish(self) -> Result<RecordSummary> {
        self.recorder.finish()
    }
}

fn observer_error(e: crate::Error) -> vservo_run::Error {
    vservo_run::Error::Observer {
        message: e.to_string(),
    }
}

impl Observer for RunBag {
    fn frame(&mut self, view: &FrameView<'_>) -> vservo_run::Result<()> {
        self.record_frame(view).map_err(observer_error)
    }

    fn control(&mut self, view: &ControlView<'_>) -> vservo_run::Result<()> {
        self.record_control(view).map_err(observer_error)
    }
}

/// The inclusive pixel indices `[x0, y0, x1, y1]` a continuous box touches, clamped to a
/// `w × h` image; `None` for a non-finite box or one outside the image.
fn pixel_indices(b: &[f64; 4], w: usize, h: usize) -> Option<[usize; 4]> {
    if !b.iter().all(|v| v.is_finite()) || w == 0 || h == 0 {
        return None;
    }
    let clamp = |v: f64, n: usize| v.clamp(0.0, (n - 1) as f64) as usize;
    let (x0, y0) = (b[0].floor(), b[1].floor());
    let (x1, y1) = (b[2].ceil() - 1.0, b[3].ceil() - 1.0);
    if x1 < 0.0 || y1 < 0.0 || x0 > (w - 1) as f64 || y0 > (h - 1) as f64 || x1 < x0 || y1 < y0 {
        return None;
    }
    Some([clamp(x0, w), clamp(y0, h), clamp(x1, w), clamp(y1, h)])
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn servo_commands_go_to_the_feature_error_and_twist_topics() {
        let dir = std::env::temp_dir().join(format!("vservo-runbag-{}", std::process::id()));
        let path = dir.join("c.mcap");
        let mut bag = RunBag::create(&path, Topics::default()).unwrap();
        for k in 0..3 {
            let view = ControlView {
                t: 0.05 * f64::from(k),
                feature_error: &[0.1, -0.2, 0.3, 0.0, 0.0, 0.1, -0.1, 0.2],
                camera_twist: [0.01, 0.0, -0.02, 0.0, 0.1, 0.0],
            };
            Observer::control(&mut bag, &view).unwrap();
        }
        let s = bag.finish().unwrap();
        assert_eq!(s.messages["/vservo/feature_error"], 3);
        assert_eq!(s.messages["/vservo/camera_twist"], 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn continuous_boxes_become_the_pixels_they_touch() {
        // Pixels 10…19 × 5…7 inclusive are [10, 20) × [5, 8).
        assert_eq!(
            pixel_indices(&[10.0, 5.0, 20.0, 8.0], 64, 48),
            Some([10, 5, 19, 7])
        );
        assert_eq!(
            pixel_indices(&[10.2, 5.5, 19.5, 7.1], 64, 48),
            Some([10, 5, 19, 7])
        );
        // Clamped to the image; outside or broken boxes are dropped.
        assert_eq!(
            pixel_indices(&[-3.0, -1.0, 80.0, 50.0], 64, 48),
            Some([0, 0, 63, 47])
        );
        assert_eq!(pixel_indices(&[70.0, 5.0, 80.0, 8.0], 64, 48), None);
        assert_eq!(pixel_indices(&[f64::NAN, 5.0, 20.0, 8.0], 64, 48), None);
    }
}
