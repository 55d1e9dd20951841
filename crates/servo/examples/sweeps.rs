#![allow(missing_docs, clippy::unwrap_used)]
use vservo_robot::math::{Pose, Vec3, pose_from_tu};
use vservo_servo::scenario::square_points;
use vservo_servo::{Feature, PointFeature};
fn main() {
    let mk = |c_m_o: &Pose| -> Vec<Feature> { square_points(0.1).iter().map(|p| Feature::Point(PointFeature::from_camera_point(&(c_m_o * nalgebra::Point3::from(*p)).coords).unwrap())).collect() };
    for c_m_o in [Pose::translation(0.0, 0.0, 0.75), pose_from_tu(Vec3::new(0.15, -0.1, 1.0), Vec3::new(0.17, -0.17, 0.87))] {
        let f = mk(&c_m_o);
        let mut l = nalgebra::DMatrix::zeros(8, 6);
        let mut s = vec![0.0; 8];
        for (i, x) in f.iter().enumerate() { x.write(&mut s, &mut l, 2 * i); }
        let svd = vservo_servo::linalg::jacobi_svd(&mut l);
        println!("sweeps {} sv {:?}", svd.sweeps, svd.singular_values.as_slice());
    }
}
