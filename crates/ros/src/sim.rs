//! The embedded simulator as a ROS 2 message source: [`SimBridge`] steps a `vservo_sim::World`
//! and turns each step into encoded messages ([`Outgoing`]) for any [`Sink`] (an MCAP
//! [`crate::record::Recorder`], a DDS node).
//!
//! One step at simulation time `t` (s), in order:
//! 1. `/joint_states` (positions, and the velocities last commanded) and `/tf`
//!    ([`crate::convert`]: world → arm → flange → hand camera, world → side camera, world →
//!    each target);
//! 2. every `image_every` steps, per camera: `image_raw` (rgb8), `depth/image_raw` (32FC1, m)
//!    and both `camera_info`s, stamped `t`;
//! 3. the hand camera's ground-truth boxes as `/vservo/detections` (score 1: the simulator's
//!    truth, not a detector's output);
//! 4. the arm integrates the commanded joint velocity over `dt = 1/step_hz` (explicit Euler,
//!    clamped to the joint limits) and time advances by `dt`.
//!
//! The same world, commands and settings give the same messages byte for byte.

use crate::cdr;
use crate::config::{RosConfig, Topics};
use crate::convert::{
    self, HAND_CAMERA_FRAME, SIDE_CAMERA_FRAME, WORLD_FRAME, camera_info, depth_image, rgb8_image,
};
use crate::error::{Error, Result};
use crate::msg::builtin_interfaces::Time;
use crate::msg::sensor_msgs::{CameraInfo, Image, JointState};
use crate::msg::std_msgs::Header;
use crate::msg::tf2_msgs::TFMessage;
use crate::msg::vision_msgs::Detection2DArray;
use crate::msg::{Message, MsgDef};
use vservo_robot::math::JointVec;
use vservo_sim::{CameraId, World};
use vservo_vision::Camera;
use vservo_vision::render::Frame;

/// The QoS class of a topic (see [`crate::config::Qos`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TopicClass {
    /// Images and depth.
    Image,
    /// State: joint states, tf, camera info, detections, servo outputs.
    State,
    /// Commands to a robot.
    Command,
}

/// One encoded message addressed to a topic.
#[derive(Debug, Clone)]
pub struct Outgoing {
    /// ROS topic name (`/joint_states`).
    pub topic: String,
    /// Its message type.
    pub def: &'static MsgDef,
    /// Its QoS class.
    pub class: TopicClass,
    /// Simulation time of the message.
    pub stamp: Time,
    /// CDR payload with the encapsulation header.
    pub payload: Vec<u8>,
}

impl Outgoing {
    /// Encodes `msg` for `topic`.
    pub fn new<M: Message>(topic: &str, class: TopicClass, stamp: Time, msg: &M) -> Result<Self> {
        Ok(Self {
            topic: topic.to_string(),
            def: M::DEF,
            class,
            stamp,
            payload: cdr::encode(msg)?,
        })
    }
}

/// Something that takes encoded messages: a recorder or a DDS node.
pub trait Sink {
    /// Takes one message.
    fn send(&mut self, msg: &Outgoing) -> Result<()>;
}

impl Sink for crate::record::Recorder {
    fn send(&mut self, msg: &Outgoing) -> Result<()> {
        self.write_cdr(&msg.topic, msg.def, msg.stamp, &msg.payload)
    }
}

/// Collects messages in memory (tests, benchmarks).
impl Sink for Vec<Outgoing> {
    fn send(&mut self, msg: &Outgoing) -> Result<()> {
        self.push(msg.clone());
        Ok(())
    }
}

/// One step's messages as built ([`SimBridge::build`]), before encoding.
#[derive(Debug, Clone)]
pub struct StepMessages {
    /// Simulation time of the step.
    pub stamp: Time,
    /// The arm's joint positions and commanded velocities.
    pub joint_state: JointState,
    /// World → arm → flange → hand camera, world → side camera, world → each target.
    pub tf: TFMessage,
    /// The cameras rendered this step (hand, then side; none between `image_every` steps).
    pub cameras: Vec<CameraMessages>,
}

/// One camera's messages of a step.
#[derive(Debug, Clone)]
pub struct CameraMessages {
    /// Which camera.
    pub camera: CameraId,
    /// `image_raw` (rgb8).
    pub image: Image,
    /// `camera_info`, also published as the depth camera's.
    pub info: CameraInfo,
    /// `depth/image_raw` (32FC1, m).
    pub depth: Image,
    /// The hand camera's ground-truth boxes (none for the side camera).
    pub detections: Option<Detection2DArray>,
}

impl StepMessages {
    /// The encoded messages in publishing order: joint states, tf, then per camera image,
    /// camera info, depth, depth camera info and (hand camera) detections.
    pub fn encode(&self, topics: &Topics) -> Result<Vec<Outgoing>> {
        let stamp = self.stamp;
        let mut out = vec![
            Outgoing::new(
                &topics.joint_states,
                TopicClass::State,
                stamp,
                &self.joint_state,
            )?,
            Outgoing::new(&topics.tf, TopicClass::State, stamp, &self.tf)?,
        ];
        for c in &self.cameras {
            let t = match c.camera {
                CameraId::Hand => &topics.hand_camera,
                CameraId::Side => &topics.side_camera,
            };
            out.push(Outgoing::new(&t.image, TopicClass::Image, stamp, &c.image)?);
            out.push(Outgoing::new(
                &t.camera_info,
                TopicClass::State,
                stamp,
                &c.info,
            )?);
            out.push(Outgoing::new(&t.depth, TopicClass::Image, stamp, &c.depth)?);
            out.push(Outgoing::new(
                &t.depth_camera_info,
                TopicClass::State,
                stamp,
                &c.info,
            )?);
            if let Some(d) = &c.detections {
                out.push(Outgoing::new(
                    &topics.detections,
                    TopicClass::State,
                    stamp,
                    d,
                )?);
            }
        }
        Ok(out)
    }
}

/// The simulator as a message source (module doc).
pub struct SimBridge {
    world: World,
    config: RosConfig,
    frame: Frame,
    q_dot: JointVec,
    step: u64,
}

impl SimBridge {
    /// A bridge over `world` with the topic names and rates of `config` (validated here).
    pub fn new(world: World, config: RosConfig) -> Result<Self> {
        config.validate()?;
        let frame = Frame::new(&world.intrinsics(CameraId::Hand)?);
        Ok(Self {
            world,
            config,
            frame,
            q_dot: JointVec::zeros(),
            step: 0,
        })
    }

    /// The world.
    #[must_use]
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &RosConfig {
        &self.config
    }

    /// The step period `1/step_hz` (s).
    #[must_use]
    pub fn dt(&self) -> f64 {
        1.0 / self.config.rates.step_hz
    }

    /// Sets the joint velocity (rad/s) the arm follows from the next step on; non-finite
    /// values are an error and leave the previous command.
    pub fn command_velocity(&mut self, q_dot: &JointVec) -> Result<()> {
        if let Some(i) = q_dot.iter().position(|v| !v.is_finite()) {
            return Err(Error::BadMessage {
                type_name: "std_msgs/msg/Float64MultiArray",
                reason: format!("joint {} velocity {} is not finite", i + 1, q_dot[i]),
            });
        }
        self.q_dot = *q_dot;
        Ok(())
    }

    /// The last commanded joint velocity (rad/s).
    #[must_use]
    pub fn commanded_velocity(&self) -> JointVec {
        self.q_dot
    }

    /// Emits the messages of the current step to `sink`, then advances the world by one step
    /// (module doc): [`Self::build`], [`StepMessages::encode`], [`Self::advance`]. Returns how
    /// many messages were sent.
    pub fn step(&mut self, sink: &mut dyn Sink) -> Result<usize> {
        let out = self.build()?.encode(&self.config.topics)?;
        for m in &out {
            sink.send(m)?;
        }
        self.advance()?;
        Ok(out.len())
    }

    /// The current step's messages as built, before encoding (items 1-3 of the module doc);
    /// the world does not move.
    pub fn build(&mut self) -> Result<StepMessages> {
        let stamp = Time::from_seconds(self.world.time());
        let chain = self.world.chain().clone();
        let q = self.world.joints();
        let joint_state = convert::joint_state(&chain, stamp, &q, Some(&self.q_dot));
        let mut tfs = convert::arm_transforms(&chain, stamp, &q);
        tfs.push(convert::transform(
            stamp,
            WORLD_FRAME,
            SIDE_CAMERA_FRAME,
            &self.world.camera_pose(CameraId::Side)?,
        ));
        for i in 0..self.world.object_count() {
            if let Some(w_m_o) = self.world.object_pose(i) {
                let name = self.world.config().objects[i].name.clone();
                tfs.push(convert::transform(stamp, WORLD_FRAME, &name, &w_m_o));
            }
        }
        let mut cameras = Vec::new();
        if self
            .step
            .is_multiple_of(u64::from(self.config.rates.image_every))
        {
            for (cam, frame_id) in [
                (CameraId::Hand, HAND_CAMERA_FRAME),
                (CameraId::Side, SIDE_CAMERA_FRAME),
            ] {
                cameras.push(self.camera_messages(cam, frame_id, stamp)?);
            }
        }
        Ok(StepMessages {
            stamp,
            joint_state,
            tf: convert::tf_message(tfs),
            cameras,
        })
    }

    fn camera_messages(
        &mut self,
        cam: CameraId,
        frame_id: &str,
        stamp: Time,
    ) -> Result<CameraMessages> {
        let intr = self.world.intrinsics(cam)?;
        if self.frame.width != intr.width_px as usize
            || self.frame.height != intr.height_px as usize
        {
            self.frame = Frame::new(&intr);
        }
        self.world.render(cam, &mut self.frame)?;
        let header = Header::new(stamp, frame_id);
        let (w, h) = (self.frame.width, self.frame.height);
        let detections = if cam == CameraId::Hand {
            let dets = self
                .world
                .truth(cam, &self.frame)?
                .into_iter()
                .filter_map(|o| {
                    o.bbox
                        .map(|b| convert::detection(header.clone(), o.class.name(), 1.0, b))
                })
                .collect();
            Some(convert::detections(header.clone(), dets))
        } else {
            None
        };
        Ok(CameraMessages {
            camera: cam,
            image: rgb8_image(header.clone(), w, h, &self.frame.rgb)?,
            info: camera_info(&Camera::pinhole(intr), header.clone()),
            depth: depth_image(header, w, h, &self.frame.depth)?,
            detections,
        })
    }

    /// Integrates the commanded joint velocity over one step and advances time (item 4 of the
    /// module doc).
    pub fn advance(&mut self) -> Result<()> {
        let dt = self.dt();
        if self.q_dot.iter().any(|v| *v != 0.0) {
            let mut q = self.world.joints() + self.q_dot * dt;
            for (v, j) in q.iter_mut().zip(self.world.chain().joints()) {
                *v = v.clamp(j.limits.min, j.limits.max);
            }
            self.world.set_joints(&q)?;
        }
        self.world.step(dt)?;
        self.step += 1;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::msg::sensor_msgs::{Image, JointState};
    use crate::msg::tf2_msgs::TFMessage;
    use crate::msg::vision_msgs::Detection2DArray;

    fn bridge() -> SimBridge {
        SimBridge::new(World::default_world(None).unwrap(), RosConfig::default()).unwrap()
    }

    #[test]
    fn one_step_publishes_every_topic_once() {
        let mut b = bridge();
        let mut out: Vec<Outgoing> = Vec::new();
        let n = b.step(&mut out).unwrap();
        assert_eq!(n, out.len());
        let topics: Vec<&str> = out.iter().map(|m| m.topic.as_str()).collect();
        for t in [
            "/joint_states",
            "/tf",
            "/camera/hand/image_raw",
            "/camera/hand/camera_info",
            "/camera/hand/depth/image_raw",
            "/camera/hand/depth/camera_info",
            "/camera/side/image_raw",
            "/camera/side/depth/image_raw",
            "/vservo/detections",
        ] {
            assert_eq!(topics.iter().filter(|x| **x == t).count(), 1, "{t}");
        }
        let img: Image = cdr::decode(&out[2].payload).unwrap();
        assert_eq!(
            (img.width, img.height, img.encoding.as_str()),
            (640, 480, "rgb8")
        );
        assert_eq!(img.data.len(), 640 * 480 * 3);
        let tf: TFMessage = cdr::decode(&out[1].payload).unwrap();
        assert!(tf.transforms.len() >= 9);
        let det = out
            .iter()
            .find(|m| m.topic == "/vservo/detections")
            .unwrap();
        let det: Detection2DArray = cdr::decode(&det.payload).unwrap();
        assert_eq!(det.header.frame_id, HAND_CAMERA_FRAME);
    }

    #[test]
    fn commanded_velocity_moves_the_arm_within_limits() {
        let mut b = bridge();
        let q0 = b.world().joints();
        let v = JointVec::new(0.3, 0.0, 0.0, 0.0, 0.0, 0.0);
        b.command_velocity(&v).unwrap();
        let mut sink: Vec<Outgoing> = Vec::new();
        b.step(&mut sink).unwrap();
        let q1 = b.world().joints();
        assert!((q1[0] - q0[0] - 0.3 / 30.0).abs() < 1e-12);
        assert!(b.command_velocity(&JointVec::repeat(f64::NAN)).is_err());
        assert_eq!(b.commanded_velocity(), v);
        sink.clear();
        b.step(&mut sink).unwrap();
        let js: JointState = cdr::decode(&sink[0].payload).unwrap();
        assert_eq!(js.velocity[0], 0.3);
        assert_eq!(js.header.stamp, Time::from_seconds(1.0 / 30.0));
    }
}
