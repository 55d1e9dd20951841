//! Interaction matrices against central finite differences of the projection: for a camera
//! moving with the twist `v` (camera frame), `ṡ ≈ (s(exp(v h)) − s(exp(−v h))) / 2h = L_s v`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use approx::assert_relative_eq;
use nalgebra::{DVector, Point3};
use vservo_robot::math::{Pose, Twist, Vec3, pose_from_tu};
use vservo_servo::camera_robot::exp_map;
use vservo_servo::{BoundingBox, Feature, LogDepth, PointFeature, ThetaU};

const H: f64 = 1e-6;

fn twists() -> Vec<Twist> {
    let mut out = Vec::new();
    for i in 0..6 {
        let mut v = Twist::zeros();
        v[i] = 1.0;
        out.push(v);
    }
    out.push(Twist::new(0.3, -0.2, 0.5, 0.4, -0.7, 0.9));
    out
}

fn scenes() -> Vec<Pose> {
    vec![
        pose_from_tu(Vec3::new(0.15, -0.1, 1.0), Vec3::new(0.17, -0.17, 0.87)),
        pose_from_tu(Vec3::new(-0.3, 0.2, 0.6), Vec3::new(0.5, 0.3, -0.2)),
        Pose::translation(0.0, 0.0, 0.75),
    ]
}

/// Checks `L v` of `feature_at(c_m_o)` against the finite difference for every twist.
fn check(feature_at: impl Fn(&Pose) -> Feature, c_m_o: &Pose, tol: f64) {
    let f0 = feature_at(c_m_o);
    let l = f0.interaction();
    for v in twists() {
        let moved = |h: f64| exp_map(&v, h).inverse() * c_m_o;
        let fd: DVector<f64> =
            (feature_at(&moved(H)).value() - feature_at(&moved(-H)).value()) / (2.0 * H);
        let lv = &l * DVector::from_column_slice(v.as_slice());
        assert_relative_eq!(lv, fd, epsilon = tol);
    }
}

fn rectangle() -> [Vec3; 4] {
    [
        Vec3::new(-0.12, -0.08, 0.0),
        Vec3::new(0.12, -0.08, 0.0),
        Vec3::new(0.12, 0.08, 0.0),
        Vec3::new(-0.12, 0.08, 0.0),
    ]
}

fn corners(c_m_o: &Pose) -> [PointFeature; 4] {
    rectangle().map(|p| PointFeature::from_camera_point(&(c_m_o * Point3::from(p)).coords).unwrap())
}

#[test]
fn point_matrix_matches_finite_differences() {
    for c_m_o in scenes() {
        for p in rectangle() {
            check(
                |m| {
                    Feature::Point(
                        PointFeature::from_camera_point(&(m * Point3::from(p)).coords).unwrap(),
                    )
                },
                &c_m_o,
                1e-7,
            );
        }
    }
}

#[test]
fn box_corner_matrix_matches_finite_differences() {
    for c_m_o in scenes() {
        check(
            |m| Feature::BoxCorners(BoundingBox::from_points(corners(m)).unwrap()),
            &c_m_o,
            1e-7,
        );
    }
}

#[test]
fn compact_box_matrix_matches_finite_differences() {
    for c_m_o in scenes() {
        check(
            |m| Feature::BoxCompact(BoundingBox::from_points(corners(m)).unwrap()),
            &c_m_o,
            1e-6,
        );
    }
    // A fronto-parallel box at the image centre: the log-area row is [0, 0, 2/Z, 0, 0, 0].
    let b = BoundingBox::from_extent(-0.1, -0.1, 0.1, 0.1, 0.5).unwrap();
    let l = Feature::BoxCompact(b).interaction();
    assert_relative_eq!(l[(2, 2)], 4.0, epsilon = 1e-12);
    assert_relative_eq!(l.row(3).norm(), 0.0, epsilon = 1e-12);
}

#[test]
fn log_depth_matrix_matches_finite_differences() {
    for c_m_o in scenes() {
        let p = Vec3::new(0.05, -0.07, 0.0);
        check(
            |m| {
                let pt = PointFeature::from_camera_point(&(m * Point3::from(p)).coords).unwrap();
                Feature::LogDepth(LogDepth::try_new(pt, 0.75).unwrap())
            },
            &c_m_o,
            1e-7,
        );
    }
}

#[test]
fn theta_u_matrix_matches_finite_differences() {
    // s = θu of cd_R_c; a camera motion exp(v h) gives cd_R_c(h) = cd_R_c exp(ω h).
    for tu in [
        Vec3::new(0.3, -0.5, 0.8),
        Vec3::new(1e-6, 2e-6, 0.0),
        Vec3::new(0.0, 0.0, 2.5),
        Vec3::zeros(),
    ] {
        let cd_m_c = pose_from_tu(Vec3::new(0.1, 0.2, 0.3), tu);
        let feature_at = |m: &Pose| Feature::ThetaU(ThetaU::from_rotation(&m.rotation));
        let l = feature_at(&cd_m_c).interaction();
        for v in twists() {
            let moved = |h: f64| cd_m_c * exp_map(&v, h);
            let fd = (feature_at(&moved(H)).value() - feature_at(&moved(-H)).value()) / (2.0 * H);
            let lv = &l * DVector::from_column_slice(v.as_slice());
            assert_relative_eq!(lv, fd, epsilon = 1e-7);
        }
    }
}
