//! The simulator's speed (`cargo bench -p p2pt-engine --bench sim`): one 30 Hz control step of
//! the work cell (≈17 physics substeps at 500 Hz with contact queries), rendering both D435
//! views of the full task scene at 224×224 and 640×480, and planning an expert episode.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use p2pt_engine::sim::expert::{self, HOME};
use p2pt_engine::sim::world::default_cameras;
use p2pt_engine::sim::{SimAssets, SimConfig, TaskInstance, TaskKind, Thresholds, World};

fn bench(c: &mut Criterion) {
    let assets = SimAssets::load().unwrap();
    let thresholds = Thresholds::shipped().unwrap();
    let task = TaskKind::Hammer;
    let tool = assets.tool(task.tool()).unwrap();
    let instance = TaskInstance::generate(task, 0, tool, &thresholds).unwrap();
    let plan = expert::plan(&assets, &instance, 30.0).unwrap();

    // One control step, cycling through the expert's episode (moving, grasping, striking).
    let no_cameras = SimConfig {
        cameras: Vec::new(),
        ..SimConfig::default()
    };
    let mut world = World::new(assets.clone(), no_cameras.clone(), instance.clone(), HOME).unwrap();
    let mut k = 0;
    c.bench_function("sim/control_step_30hz", |b| {
        b.iter(|| {
            if k == plan.steps.len() {
                world = World::new(assets.clone(), no_cameras.clone(), instance.clone(), HOME).unwrap();
                k = 0;
            }
            world.step(black_box(&plan.steps[k].action)).unwrap();
            k += 1;
        })
    });

    for (w, h) in [(224, 224), (640, 480)] {
        let config = SimConfig {
            cameras: default_cameras(w, h),
            ..SimConfig::default()
        };
        let mut world = World::new(assets.clone(), config, instance.clone(), HOME).unwrap();
        // Mid-task: the hammer in the hand above the nail.
        for step in plan.steps.iter().take(plan.steps.len() * 2 / 3) {
            world.step(&step.action).unwrap();
        }
        c.bench_function(&format!("sim/render_both_views_{w}x{h}"), |b| {
            b.iter(|| black_box(world.render().unwrap()))
        });
    }

    c.bench_function("sim/expert_plan_hammer", |b| {
        b.iter(|| black_box(expert::plan(&assets, &instance, 30.0).unwrap()))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
