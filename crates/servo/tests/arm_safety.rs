//! The arm controller's stages: null-space secondary task, singularity slow-down, whole-vector
//! limit scaling, and the integrator's acceleration limit.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use nalgebra::{DMatrix, Point3};
use vservo_robot::math::JointVec;
use vservo_robot::{Chain, Frame};
use vservo_servo::arm::{ArmConfig, ArmController, JointIntegrator, position_scale};
use vservo_servo::features::square_points;
use vservo_servo::{Feature, LawConfig, LawInput, PointFeature, Task};

fn er20() -> Chain {
    Chain::er20_1780(0.104).unwrap()
}

/// A point 1 m in front of the camera, slightly off-centre, seen at `q`.
fn centring_features(chain: &Chain, q: &JointVec) -> (Task, Vec<Feature>) {
    let w_m_c = chain.fk_frame(q, Frame::Camera);
    let w_p = w_m_c * Point3::new(0.1, -0.05, 1.0);
    let c_p = (w_m_c.inverse() * w_p).coords;
    let desired = vec![Feature::Point(
        PointFeature::try_new(0.0, 0.0, 1.0).unwrap(),
    )];
    let task = Task::new(desired, LawConfig::default()).unwrap();
    (
        task,
        vec![Feature::Point(
            PointFeature::from_camera_point(&c_p).unwrap(),
        )],
    )
}

#[test]
fn joint_limit_avoidance_acts_in_the_null_space_of_a_centring_task() {
    let chain = er20();
    // q4 at 170° is inside the upper activation band (above 180° − 36°).
    let q = JointVec::new(0.1, -0.2, 0.3, 170f64.to_radians(), -1.0, 0.2);
    let (task, current) = centring_features(&chain, &q);
    let ctl = ArmController::new(chain.clone(), ArmConfig::default()).unwrap();
    let mut ws = task.workspace();
    let cmd = ctl
        .command(&q, &task, &current, &LawInput::default(), &mut ws)
        .unwrap();
    assert_eq!(cmd.law.rank, 2);
    assert_eq!(cmd.null_space_dim, 4);
    assert!(cmd.secondary.norm() > 1e-3, "{:?}", cmd.secondary);
    // The secondary motion does not disturb the task: J q̇₂ = L c_J q̇₂ = 0.
    let c_j = chain.jacobian_local(&q, Frame::Camera);
    let j = ws.interaction() * DMatrix::from_column_slice(6, 6, c_j.as_slice());
    let disturbance = &j * DMatrix::from_column_slice(6, 1, cmd.secondary.as_slice());
    assert!(disturbance.norm() < 1e-12, "{disturbance}");
    // And it lowers q4's excursion towards its limit (gradient descent of the band cost).
    let raw = vservo_servo::arm::JointLimitAvoidance::default().command(&q, &chain.limits());
    assert!(raw[3] < 0.0 && raw.dot(&cmd.secondary) > 0.0);
}

#[test]
fn a_full_rank_task_leaves_no_null_space() {
    let chain = er20();
    let q = JointVec::new(0.0, -0.2, 0.3, 170f64.to_radians(), -1.0, 0.0);
    let c_m_o = vservo_robot::math::Pose::translation(0.05, 0.0, 0.8);
    let feats = |m: &vservo_robot::math::Pose| -> Vec<Feature> {
        square_points(0.1)
            .iter()
            .map(|p| {
                Feature::Point(
                    PointFeature::from_camera_point(&(m * Point3::from(*p)).coords).unwrap(),
                )
            })
            .collect()
    };
    let task = Task::new(
        feats(&vservo_robot::math::Pose::translation(0.0, 0.0, 0.75)),
        LawConfig::default(),
    )
    .unwrap();
    let ctl = ArmController::new(chain, ArmConfig::default()).unwrap();
    let mut ws = task.workspace();
    let cmd = ctl
        .command(&q, &task, &feats(&c_m_o), &LawInput::default(), &mut ws)
        .unwrap();
    assert_eq!(cmd.law.rank, 6);
    assert_eq!(cmd.null_space_dim, 0);
    assert_eq!(cmd.secondary, JointVec::zeros());
}

#[test]
fn commands_towards_a_singularity_slow_down_and_stop() {
    let chain = er20();
    let ctl = ArmController::new(chain.clone(), ArmConfig::default()).unwrap();
    // Near the wrist singularity (q5 → 0), κ(c_J) is large.
    for (q5, expect_stop) in [(0.07, false), (0.02, true)] {
        let q = JointVec::new(0.0, -0.2, 0.3, 0.0, q5, 0.0);
        let kappa =
            vservo_robot::kinematics::condition_number(&chain.jacobian_local(&q, Frame::Camera));
        assert!(kappa > 30.0, "κ = {kappa}");
        let (task, current) = centring_features(&chain, &q);
        let mut ws = task.workspace();
        let cmd = ctl
            .command(&q, &task, &current, &LawInput::default(), &mut ws)
            .unwrap();
        assert!(cmd.q_dot.iter().all(|x| x.is_finite()));
        if cmd.singularity_scale < 1.0 {
            if expect_stop {
                assert_eq!(cmd.singularity_scale, 0.0);
                assert_eq!(cmd.q_dot, JointVec::zeros());
            } else {
                assert!(cmd.singularity_scale > 0.0);
            }
        }
    }
}

#[test]
fn limits_scale_the_whole_command() {
    let chain = er20();
    let limits = chain.limits();
    let dt = 0.04;
    // Joint 2 is 0.01 rad from its upper limit and commanded towards it.
    let mut q = JointVec::zeros();
    q[1] = limits[1].max - 0.01;
    let q_dot = JointVec::new(0.2, 1.0, -0.3, 0.0, 0.1, 0.0);
    let s = position_scale(&q, &q_dot, &limits, dt);
    assert!(s < 1.0 && s > 0.0);
    let scaled = q_dot * s;
    assert!(q[1] + scaled[1] * dt <= limits[1].max);
    // The ratios between joints are kept.
    assert!((scaled[0] / scaled[1] - 0.2).abs() < 1e-15);
    // Moving away from the limit is not scaled.
    assert_eq!(position_scale(&q, &(-q_dot), &limits, dt), 1.0);

    // The integrator limits the acceleration by one factor and never leaves the limits.
    let integ = JointIntegrator::new(&chain, dt).unwrap();
    let cmd = JointVec::new(3.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let step = integ
        .step(&JointVec::zeros(), &JointVec::zeros(), &cmd)
        .unwrap();
    assert!(step.acceleration_scale < 1.0);
    assert!((step.q_dot[0] - limits[0].max_acceleration * dt).abs() < 1e-12);
    let mut q_near = JointVec::zeros();
    q_near[2] = limits[2].max - 1e-4;
    let mut v = JointVec::zeros();
    v[2] = 1.0;
    assert!(integ.step(&q_near, &v, &v).is_err());
}
