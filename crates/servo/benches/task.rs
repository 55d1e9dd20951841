//! One task update: 4 image points (8 feature rows), `L(s)` (current), SVD pseudo-inverse, gain.
//! Inputs are built in setup; the measured call is [`Task::compute`] alone.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use vservo_robot::math::{Pose, Vec3, pose_from_tu};
use vservo_servo::scenario::square_points;
use vservo_servo::{Feature, InteractionKind, LawConfig, LawInput, PointFeature, Task};

fn features(c_m_o: &Pose) -> Vec<Feature> {
    square_points(0.1)
        .iter()
        .map(|p| {
            Feature::Point(
                PointFeature::from_camera_point(&(c_m_o * nalgebra::Point3::from(*p)).coords)
                    .unwrap(),
            )
        })
        .collect()
}

fn bench_task(c: &mut Criterion) {
    let desired = features(&Pose::translation(0.0, 0.0, 0.75));
    let current = features(&pose_from_tu(
        Vec3::new(0.15, -0.1, 1.0),
        Vec3::new(10f64.to_radians(), -10f64.to_radians(), 50f64.to_radians()),
    ));
    for (name, interaction) in [
        ("current", InteractionKind::Current),
        ("desired", InteractionKind::Desired),
        ("mean", InteractionKind::Mean),
    ] {
        let task = Task::new(
            desired.clone(),
            LawConfig {
                interaction,
                ..LawConfig::default()
            },
        )
        .unwrap();
        let mut ws = task.workspace();
        let input = LawInput::default();
        c.bench_function(&format!("task_update/8_features/{name}"), |b| {
            b.iter(|| {
                task.compute(black_box(&current), black_box(&input), &mut ws)
                    .unwrap()
            })
        });
    }
    // Eye-in-hand: J = L · c_J.
    let chain = vservo_robot::Chain::er20_1780(0.104).unwrap();
    let q = vservo_robot::math::JointVec::new(0.1, -0.3, 0.4, 0.2, 0.9, -0.1);
    let c_j = chain.jacobian_local(&q, vservo_robot::Frame::Camera);
    let task = Task::new(desired.clone(), LawConfig::default()).unwrap();
    let mut ws = task.workspace();
    let input = LawInput {
        c_j: Some(&c_j),
        ..LawInput::default()
    };
    c.bench_function("task_update/8_features/eye_in_hand_joint_space", |b| {
        b.iter(|| {
            task.compute(black_box(&current), black_box(&input), &mut ws)
                .unwrap()
        })
    });
}

criterion_group!(benches, bench_task);
criterion_main!(benches);
