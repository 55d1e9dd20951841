//! One task update: 4 image points (8 feature rows), `L(s)` (current), SVD pseudo-inverse, gain.
//! Inputs are built in setup; the measured call is [`Task::compute`] alone.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use vservo_robot::math::{Pose, Vec3, pose_from_tu};
use vservo_servo::features::square_points;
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
        // The same features every call: warm-started from its own decomposition, the SVD would
        // converge in one sweep, so the fixed-pose figures are cold (as ViSP computes them).
        let task = Task::new(
            desired.clone(),
            LawConfig {
                interaction,
                warm_start: false,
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
    let task = Task::new(
        desired.clone(),
        LawConfig {
            warm_start: false,
            ..LawConfig::default()
        },
    )
    .unwrap();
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

/// The hand one-sided Jacobi SVD of [`vservo_servo::linalg`] (QR-preconditioned, the default,
/// and plain) against nalgebra's SVD
/// (Householder bidiagonalisation + implicit QR) on the benchmark's 8×6 interaction matrix L(s),
/// alone and as the pseudo-inverse the task law needs. Both sides start from a copy of L, the
/// hand one into a reused buffer (its real use), nalgebra's dynamic one into a fresh matrix.
fn bench_svd(c: &mut Criterion) {
    use nalgebra::{DMatrix, SMatrix};
    use vservo_servo::linalg::{Regularization, jacobi_svd, jacobi_svd_plain, pseudo_inverse};
    let current = features(&pose_from_tu(
        Vec3::new(0.15, -0.1, 1.0),
        Vec3::new(10f64.to_radians(), -10f64.to_radians(), 50f64.to_radians()),
    ));
    let mut l = DMatrix::<f64>::zeros(8, 6);
    for (k, f) in current.iter().enumerate() {
        let Feature::Point(p) = f else {
            unreachable!("point features")
        };
        l.view_mut((2 * k, 0), (2, 6)).copy_from(&p.interaction());
    }
    let l_static = SMatrix::<f64, 8, 6>::from_iterator(l.iter().copied());
    let mut w = l.clone();
    let mut pinv = DMatrix::<f64>::zeros(6, 8);
    c.bench_function("svd/8x6/hand_jacobi", |b| {
        b.iter(|| {
            w.copy_from(black_box(&l));
            jacobi_svd(&mut w).singular_values
        })
    });
    c.bench_function("svd/8x6/hand_jacobi_plain", |b| {
        b.iter(|| {
            w.copy_from(black_box(&l));
            jacobi_svd_plain(&mut w).singular_values
        })
    });
    c.bench_function("svd/8x6/nalgebra_dynamic", |b| {
        b.iter(|| black_box(&l).clone().svd(true, true).singular_values)
    });
    c.bench_function("svd/8x6/nalgebra_static", |b| {
        b.iter(|| black_box(l_static).svd(true, true).singular_values)
    });
    let threshold = Regularization::Truncated { threshold: 1e-6 };
    c.bench_function("pinv/8x6/hand_jacobi", |b| {
        b.iter(|| {
            w.copy_from(black_box(&l));
            let svd = jacobi_svd(&mut w);
            pseudo_inverse(&w, &svd, threshold, &mut pinv);
            pinv[(0, 0)]
        })
    });
    c.bench_function("pinv/8x6/nalgebra_dynamic", |b| {
        b.iter(|| black_box(&l).clone().pseudo_inverse(1e-6).unwrap()[(0, 0)])
    });
    c.bench_function("pinv/8x6/nalgebra_static", |b| {
        b.iter(|| black_box(l_static).pseudo_inverse(1e-6).unwrap()[(0, 0)])
    });
}

/// The task update along a servo run, as a loop calls it: the features of the 700 iterations of
/// ViSP's tutorial-ibvs-4pts (L(s), λ = 0.5, dt = 0.04 s, from the pose above), replayed in
/// order, with each SVD warm-started from the previous step's (the default) and cold. One
/// iteration of the bench is one update; the sequence wraps around.
fn bench_sequence(c: &mut Criterion) {
    use vservo_servo::camera_robot::exp_map;
    let desired = features(&Pose::translation(0.0, 0.0, 0.75));
    let mut c_m_o = pose_from_tu(
        Vec3::new(0.15, -0.1, 1.0),
        Vec3::new(10f64.to_radians(), -10f64.to_radians(), 50f64.to_radians()),
    );
    let config = LawConfig {
        interaction: InteractionKind::Current,
        ..LawConfig::default()
    };
    let task = Task::new(desired.clone(), config).unwrap();
    let mut ws = task.workspace();
    let mut sequence = Vec::with_capacity(700);
    for _ in 0..700 {
        let f = features(&c_m_o);
        let out = task.compute(&f, &LawInput::default(), &mut ws).unwrap();
        sequence.push(f);
        // The camera moves by the twist in its own frame: c_M_o ← exp(v dt)⁻¹ c_M_o.
        c_m_o = exp_map(&out.v, 0.04).inverse() * c_m_o;
    }
    for (name, warm_start) in [("warm", true), ("cold", false)] {
        let task = Task::new(
            desired.clone(),
            LawConfig {
                warm_start,
                ..config
            },
        )
        .unwrap();
        let mut ws = task.workspace();
        let mut k = 0;
        c.bench_function(
            &format!("task_update/8_features/current_servo_run/{name}"),
            |b| {
                b.iter(|| {
                    let out = task
                        .compute(
                            black_box(&sequence[k]),
                            black_box(&LawInput::default()),
                            &mut ws,
                        )
                        .unwrap();
                    k = (k + 1) % sequence.len();
                    out
                })
            },
        );
    }
}

criterion_group!(benches, bench_task, bench_svd, bench_sequence);
criterion_main!(benches);
