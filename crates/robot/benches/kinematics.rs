#![allow(missing_docs, clippy::expect_used)] // criterion_group! generates undocumented items; setup may panic
//! Criterion benchmarks of the per-step kinematics: FK, Jacobian, FK + Jacobian in one pass,
//! and analytic IK (all branches, and the nearest one). Inputs are built in setup.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use vservo_robot::Chain;
use vservo_robot::math::JointVec;

fn kinematics(c: &mut Criterion) {
    let chain = Chain::er20_1780(0.104).expect("preset");
    let ik = chain.analytic_ik().expect("ER20 geometry");
    let q = JointVec::new(0.3, -0.4, 0.6, 1.0, -0.8, 2.0);
    let target = chain.fk(&q);
    let seed = q + JointVec::repeat(0.05);
    c.bench_function("fk", |b| b.iter(|| chain.fk(black_box(&q))));
    c.bench_function("jacobian", |b| b.iter(|| chain.jacobian(black_box(&q))));
    c.bench_function("fk_jacobian", |b| {
        b.iter(|| chain.fk_jacobian(black_box(&q)))
    });
    c.bench_function("ik_all_branches", |b| {
        b.iter(|| ik.solve_all(black_box(&target), black_box(&seed)))
    });
    c.bench_function("ik_nearest", |b| {
        b.iter(|| ik.solve_nearest(black_box(&target), black_box(&seed)))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = kinematics
}
criterion_main!(benches);
