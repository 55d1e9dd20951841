//! Bad input never yields a NaN velocity: it is a clear error, or a reported rank drop.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use vservo_robot::math::{Jacobian, Vec3};
use vservo_servo::features::square_points;
use vservo_servo::{BoundingBox, Error, Feature, LawConfig, LawInput, PointFeature, Task, ThetaU};

fn points(z: f64) -> Vec<Feature> {
    square_points(0.1)
        .iter()
        .map(|p| {
            Feature::Point(PointFeature::from_camera_point(&(p + Vec3::new(0.0, 0.0, z))).unwrap())
        })
        .collect()
}

#[test]
fn point_behind_the_camera_is_an_error() {
    for z in [0.0, -0.5, f64::NAN, f64::INFINITY] {
        let e = PointFeature::from_camera_point(&Vec3::new(0.1, 0.1, z)).unwrap_err();
        assert!(matches!(e, Error::InvalidDepth { .. }), "{e}");
        assert!(e.to_string().contains("depth"), "{e}");
        assert!(PointFeature::try_new(0.1, 0.2, z).is_err());
    }
    let e = vservo_servo::features::points_from_camera(&[
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(0.0, 0.0, 1.0),
        Vec3::new(0.1, 0.0, -2.0),
    ])
    .unwrap_err();
    assert!(
        matches!(e, Error::InvalidDepth { index: 2, z } if z == -2.0),
        "{e}"
    );
}

#[test]
fn nan_features_are_errors() {
    assert!(matches!(
        PointFeature::try_new(f64::NAN, 0.0, 1.0),
        Err(Error::NonFinite { .. })
    ));
    assert!(PointFeature::from_camera_point(&Vec3::new(0.0, f64::NAN, 1.0)).is_err());
    assert!(BoundingBox::from_extent(0.1, 0.0, -0.1, 0.2, 1.0).is_err());
    let task = Task::new(points(0.75), LawConfig::default()).unwrap();
    let mut ws = task.workspace();
    // NaN feed-forward or robot Jacobian.
    let nan = [f64::NAN; 8];
    let input = LawInput {
        de_dt: Some(&nan),
        ..LawInput::default()
    };
    assert!(matches!(
        task.compute(&points(1.0), &input, &mut ws),
        Err(Error::NonFinite { .. })
    ));
    let mut j = Jacobian::identity();
    j[(2, 3)] = f64::NAN;
    let input = LawInput {
        c_j: Some(&j),
        ..LawInput::default()
    };
    assert!(task.compute(&points(1.0), &input, &mut ws).is_err());
    // Wrong length of de/dt.
    let short = [0.0; 3];
    let input = LawInput {
        de_dt: Some(&short),
        ..LawInput::default()
    };
    assert!(matches!(
        task.compute(&points(1.0), &input, &mut ws),
        Err(Error::DimensionMismatch {
            expected: 8,
            found: 3,
            ..
        })
    ));
}

#[test]
fn mismatched_or_missing_features_are_errors() {
    assert!(matches!(
        Task::new(Vec::new(), LawConfig::default()),
        Err(Error::EmptyTask)
    ));
    let task = Task::new(points(0.75), LawConfig::default()).unwrap();
    let mut ws = task.workspace();
    let three = &points(1.0)[..3];
    assert!(matches!(
        task.compute(three, &LawInput::default(), &mut ws),
        Err(Error::DimensionMismatch {
            expected: 4,
            found: 3,
            ..
        })
    ));
    let mut mixed = points(1.0);
    mixed[1] = Feature::ThetaU(ThetaU::zero());
    assert!(matches!(
        task.compute(&mixed, &LawInput::default(), &mut ws),
        Err(Error::FeatureMismatch { index: 1, .. })
    ));
}

#[test]
fn too_few_features_is_a_reported_rank_drop() {
    // One point: 2 rows, rank 2, least-norm command, 4-dimensional null space.
    let desired = vec![Feature::Point(
        PointFeature::try_new(0.0, 0.0, 0.75).unwrap(),
    )];
    let task = Task::new(desired, LawConfig::default()).unwrap();
    let mut ws = task.workspace();
    let current = [Feature::Point(
        PointFeature::try_new(0.1, -0.05, 1.0).unwrap(),
    )];
    let out = task
        .compute(&current, &LawInput::default(), &mut ws)
        .unwrap();
    assert_eq!(out.rank, 2);
    assert!(out.v.iter().all(|x| x.is_finite()));
    // The surplus singular values are zero to rounding (the sweeps stop at ε‖A‖_F).
    assert!(out.singular_values[2] <= 1e-15 * out.singular_values[0]);
    let p = ws.null_space_projector();
    assert!((p.trace() - 4.0).abs() < 1e-12);
    // The command lies in the row space: the projector removes it entirely.
    assert!((p * out.v).norm() < 1e-12);
    // Two coincident points: 4 rows, still rank 2.
    let f = Feature::Point(PointFeature::try_new(0.0, 0.0, 0.75).unwrap());
    let task = Task::new(vec![f, f], LawConfig::default()).unwrap();
    let mut ws = task.workspace();
    let c = current[0];
    let out = task
        .compute(&[c, c], &LawInput::default(), &mut ws)
        .unwrap();
    assert_eq!(out.rank, 2);
    assert!(out.v.iter().all(|x| x.is_finite()));
}

#[test]
fn bad_configurations_are_rejected() {
    let cfg = LawConfig {
        threshold: 0.0,
        ..LawConfig::default()
    };
    assert!(Task::new(points(0.75), cfg).is_err());
    let cfg = LawConfig {
        continuous_mu: Some(f64::NAN),
        ..LawConfig::default()
    };
    let e = Task::new(points(0.75), cfg).unwrap_err();
    assert!(e.to_string().contains("continuous_mu"), "{e}");
}
