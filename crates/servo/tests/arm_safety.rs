//! The arm controller's stages: null-space secondary task, singularity damping or slow-down, whole-vector
//! limit scaling, and the integrator's acceleration limit.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use nalgebra::{DMatrix, Point3};
use vservo_robot::math::JointVec;
use vservo_robot::{Chain, Frame};
use vservo_servo::arm::{
    ArmConfig, ArmController, JointIntegrator, PositionLimitHandling, SingularityHandling,
    clamp_at_limits, position_scale,
};
use vservo_servo::features::square_points;
use vservo_servo::{Feature, LawConfig, LawInput, PointFeature, Task};

fn er20() -> Chain {
    Chain::er20_1780(0.104).unwrap()
}

/// A point 1 m in front of the camera, slightly off-centre, seen at `q`.
fn centring_features(chain: &Chain, q: &JointVec) -> (Task, Vec<Feature>) {
    centring_features_at(chain, q, 0.1, -0.05)
}

/// A point at `(x, y, 1)` m in the camera frame at `q`, to be centred.
fn centring_features_at(chain: &Chain, q: &JointVec, x: f64, y: f64) -> (Task, Vec<Feature>) {
    let w_m_c = chain.fk_frame(q, Frame::Camera);
    let w_p = w_m_c * Point3::new(x, y, 1.0);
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
fn slowdown_scales_commands_towards_a_singularity_and_stops_them_at_kappa_stop() {
    let chain = er20();
    let config = ArmConfig {
        singularity: SingularityHandling::Slowdown,
        ..ArmConfig::default()
    };
    let ctl = ArmController::new(chain.clone(), config).unwrap();
    // Near the wrist singularity (q5 → 0), κ(c_J) is large: between κ_lo = 30 and κ_stop = 60
    // at q5 = 0.1, above κ_stop at q5 = 0.02. Centring a point on one side moves the arm
    // towards the singularity (scaled, or stopped), on the other side away from it (untouched).
    let mut towards = [0; 2];
    for (k, q5) in [0.1, 0.02].into_iter().enumerate() {
        let q = JointVec::new(0.0, -0.2, 0.3, 0.0, q5, 0.0);
        let kappa =
            vservo_robot::kinematics::condition_number(&chain.jacobian_local(&q, Frame::Camera));
        for side in [1.0, -1.0] {
            let (task, current) = centring_features_at(&chain, &q, 0.1 * side, -0.05 * side);
            let mut ws = task.workspace();
            let cmd = ctl
                .command(&q, &task, &current, &LawInput::default(), &mut ws)
                .unwrap();
            assert!((cmd.condition - kappa).abs() < 1e-9 * kappa);
            let raw = cmd.law.v + cmd.secondary;
            let ahead = vservo_robot::kinematics::condition_number(
                &chain.jacobian_local(&(q + raw * config.dt), Frame::Camera),
            );
            let want = if ahead <= kappa {
                1.0
            } else if q5 > 0.05 {
                assert!(kappa > 30.0 && kappa < 60.0, "κ = {kappa}");
                1.0 - (kappa - 30.0) / 30.0
            } else {
                assert!(kappa >= 60.0, "κ = {kappa}");
                0.0
            };
            towards[k] += usize::from(ahead > kappa);
            assert!((cmd.singularity_scale - want).abs() < 1e-12, "q5 = {q5}");
            let applied = cmd.q_dot / (cmd.velocity_scale * cmd.position_scale);
            if want == 0.0 {
                assert_eq!(cmd.q_dot, JointVec::zeros());
            } else {
                assert!((applied - raw * want).norm() < 1e-12 * raw.norm());
            }
        }
    }
    assert_eq!(
        towards,
        [1, 1],
        "one side of each pose moves towards the singularity"
    );
}

#[test]
fn damping_shrinks_only_the_nearly_singular_directions() {
    let chain = er20();
    let ctl = ArmController::new(chain.clone(), ArmConfig::default()).unwrap();
    // Well conditioned (κ < 30): the command is not touched.
    let q = JointVec::new(0.1, -0.2, 0.3, 0.4, -1.0, 0.2);
    let (task, current) = centring_features(&chain, &q);
    let mut ws = task.workspace();
    let cmd = ctl
        .command(&q, &task, &current, &LawInput::default(), &mut ws)
        .unwrap();
    assert!(cmd.condition < 30.0);
    assert_eq!(cmd.singularity_scale, 1.0);
    let applied = cmd.q_dot / (cmd.velocity_scale * cmd.position_scale);
    assert!((applied - (cmd.law.v + cmd.secondary)).norm() < 1e-15 * applied.norm());

    // At q5 = 0.02 (κ > κ_stop) the slowdown stops the arm; damping keeps every component along
    // a right singular vector v_i with σ_i ≥ ε = σ_max/30 and scales the others by (σ_i/ε)².
    let q = JointVec::new(0.0, -0.2, 0.3, 0.0, 0.02, 0.0);
    let (task, current) = centring_features(&chain, &q);
    let mut ws = task.workspace();
    let cmd = ctl
        .command(&q, &task, &current, &LawInput::default(), &mut ws)
        .unwrap();
    assert!(cmd.condition > 60.0, "κ = {}", cmd.condition);
    assert!(cmd.singularity_scale > 0.0 && cmd.singularity_scale < 1.0);
    assert!(cmd.q_dot.norm() > 1e-3 && cmd.q_dot.iter().all(|x| x.is_finite()));
    let raw = cmd.law.v + cmd.secondary;
    let applied = cmd.q_dot / (cmd.velocity_scale * cmd.position_scale);
    let svd = chain.jacobian_local(&q, Frame::Camera).svd(false, true);
    let v_t = svd.v_t.unwrap();
    let eps = svd.singular_values.max() / 30.0;
    let mut damped = 0;
    for i in 0..6 {
        let v = v_t.row(i).transpose();
        let s = svd.singular_values[i];
        let keep = if s < eps { (s / eps).powi(2) } else { 1.0 };
        damped += usize::from(s < eps);
        assert!(
            (v.dot(&applied) - keep * v.dot(&raw)).abs() < 1e-12 * raw.norm(),
            "direction {i}: σ = {s}"
        );
    }
    assert_eq!(damped, 1, "one direction is lost at the wrist singularity");
    // The joint rate along the lost direction is bounded by |u·v_c| σ/ε² (it was |u·v_c|/σ).
    assert!(applied.norm() < raw.norm());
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

/// A joint at its limit that the command drives outward: the whole-vector factor holds the
/// arm still; clamping holds only that joint and makes the best twist with the other five.
#[test]
fn clamping_holds_only_the_joint_at_its_limit() {
    let chain = er20();
    let limits = chain.limits();
    let dt = 0.04;
    let mut q = JointVec::new(0.3, -0.4, 0.5, 0.2, -1.0, 0.4);
    q[4] = limits[4].min; // joint 5 at its lower limit, commanded further down
    let q_dot = JointVec::new(0.1, -0.2, 0.15, 0.05, -0.5, 0.1);
    let c_j = chain.jacobian_local(&q, Frame::Camera);
    assert_eq!(position_scale(&q, &q_dot, &limits, dt), 0.0);
    let (out, clamped) = clamp_at_limits(&q, &q_dot, &c_j, &limits, dt);
    assert_eq!(clamped, 1);
    assert_eq!(out[4], 0.0, "the joint at its limit does not move");
    assert!(out.norm() > 0.1, "the others do: {out:?}");
    assert_eq!(position_scale(&q, &out, &limits, dt), 1.0);
    // Least squares over the free joints: the twist error is orthogonal to their columns.
    let residual = c_j * out - c_j * q_dot;
    for i in (0..6).filter(|&i| i != 4) {
        let g = c_j.column(i).dot(&residual);
        assert!(g.abs() < 1e-9, "joint {i}: {g}");
    }
    // A better twist than only stopping joint 5 and leaving the others as they were.
    let mut frozen = q_dot;
    frozen[4] = 0.0;
    assert!(residual.norm() < (c_j * frozen - c_j * q_dot).norm());
    // Nothing to clamp: the command is returned as it is.
    assert_eq!(
        clamp_at_limits(&q, &(-q_dot), &c_j, &limits, dt),
        (-q_dot, 0)
    );
    // In the controller: Clamp keeps the arm moving where Scale stops it.
    let (task, current) = centring_features_at(&chain, &q, -0.1, 0.05);
    let mut ws = task.workspace();
    for (handling, moving) in [
        (PositionLimitHandling::Scale, false),
        (PositionLimitHandling::Clamp, true),
    ] {
        let cfg = ArmConfig {
            position_limits: handling,
            joint_limit_avoidance: None,
            ..ArmConfig::default()
        };
        let ctl = ArmController::new(chain.clone(), cfg).unwrap();
        let cmd = ctl
            .command(&q, &task, &current, &LawInput::default(), &mut ws)
            .unwrap();
        assert!(cmd.law.v[4] < 0.0, "the task drives joint 5 into its limit");
        assert_eq!(
            cmd.q_dot.norm() > 1e-6,
            moving,
            "{handling:?}: {:?}",
            cmd.q_dot
        );
        assert_eq!(cmd.clamped, usize::from(moving));
        assert!(q[4] + cmd.q_dot[4] * dt >= limits[4].min - 1e-15);
    }
}
