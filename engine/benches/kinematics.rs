//! FK, closed-form IK and DLS IK on the UR10e, per call. The DH product is the baseline the
//! other figures are read against (`cargo bench -p p2pt-engine --bench kinematics`).
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use p2pt_engine::robot::ik::DlsSolver;
use p2pt_engine::robot::ur::{UrIk, UrParams};
use p2pt_engine::robot::{RobotModel, SerialChain};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn samples(n: usize) -> Vec<[f64; 6]> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-3.0..3.0)))
        .collect()
}

fn bench(c: &mut Criterion) {
    let model = RobotModel::from_urdf_file(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/robots/ur10e/ur10e_2f140.urdf"),
    )
    .unwrap();
    let chain = SerialChain::new(&model, "base", "tool0").unwrap();
    let params = UrParams::UR10E;
    let ik = UrIk::new(params);
    let qs = samples(256);
    let targets: Vec<_> = qs.iter().map(|q| params.forward_kinematics(q)).collect();
    let mut i = 0;
    let mut next = || {
        i = (i + 1) % qs.len();
        i
    };

    let mut g = c.benchmark_group("fk");
    g.bench_function("dh_product (baseline)", |b| {
        b.iter(|| black_box(params.forward_kinematics(black_box(&qs[next()]))))
    });
    g.bench_function("chain_urdf", |b| {
        b.iter(|| black_box(chain.forward_kinematics(black_box(&qs[next()])).unwrap()))
    });
    let full: Vec<Vec<f64>> = qs.iter().map(|q| q.iter().copied().chain([0.2]).collect()).collect();
    g.bench_function("whole_tree_19_links", |b| {
        b.iter(|| black_box(model.forward_kinematics(black_box(&full[next()])).unwrap()))
    });
    g.bench_function("jacobian_6x6", |b| {
        b.iter(|| black_box(chain.jacobian(black_box(&qs[next()])).unwrap()))
    });
    g.finish();

    let mut g = c.benchmark_group("ik");
    g.bench_function("closed_form_all_8", |b| {
        b.iter(|| {
            let k = next();
            black_box(ik.solve_all(black_box(&targets[k]), &qs[k]))
        })
    });
    g.bench_function("closed_form_nearest_verified", |b| {
        b.iter(|| {
            let k = next();
            black_box(ik.solve_nearest(black_box(&targets[k]), &qs[k]).ok())
        })
    });
    let solver = DlsSolver::default();
    let seeds: Vec<Vec<f64>> = qs.iter().map(|q| q.iter().map(|v| v + 0.1).collect()).collect();
    g.bench_function("dls_from_0.1rad_seed", |b| {
        b.iter(|| {
            let k = next();
            black_box(solver.solve(&chain, black_box(&targets[k]), &seeds[k]).ok())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
