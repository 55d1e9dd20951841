//! Criterion benchmarks: one candidate evaluation (6 joints, exact peaks), one PSO timing, and
//! the full default dataset (1000 trajectories).

#![allow(missing_docs, clippy::expect_used)] // criterion_group! generates undocumented items; setup may panic

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use vservo_plan::cost::Problem;
use vservo_plan::dataset::{DatasetConfig, generate};
use vservo_plan::plan::{PlanConfig, optimise_pso};
use vservo_robot::Chain;
use vservo_robot::math::JointVec;

fn problem() -> Problem {
    let w = [
        JointVec::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        JointVec::new(0.6, -0.3, 0.4, 1.0, -0.5, 0.8),
        JointVec::new(1.2, 0.2, 0.1, -0.4, 0.6, 2.0),
        JointVec::new(0.9, 0.5, -0.2, 0.3, 1.0, 1.0),
    ];
    let chain = Chain::er20_1780(0.104).expect("preset");
    Problem::try_new(&w, &chain.limits()).expect("valid problem")
}

fn candidate(c: &mut Criterion) {
    let p = problem();
    let t = [0.9, 1.3, 0.7];
    c.bench_function("candidate_evaluation_6_joints_exact_peaks", |b| {
        b.iter(|| black_box(p.cost(black_box(&t), 10.0)))
    });
}

fn pso(c: &mut Criterion) {
    use rand::SeedableRng;
    let p = problem();
    let before = p.equal_split().expect("feasible");
    let cfg = PlanConfig::default();
    c.bench_function("pso_table7_one_trajectory", |b| {
        b.iter(|| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            black_box(optimise_pso(&p, &before, &cfg, &mut rng).expect("pso"))
        })
    });
}

fn dataset(c: &mut Criterion) {
    let chain = Chain::er20_1780(0.104).expect("preset");
    let cfg = DatasetConfig::default();
    let mut g = c.benchmark_group("dataset");
    g.sample_size(10);
    g.bench_function("default_1000_trajectories", |b| {
        b.iter(|| black_box(generate(&chain, &cfg, &|_| {}).expect("dataset")))
    });
    g.finish();
}

criterion_group!(benches, candidate, pso, dataset);
criterion_main!(benches);
