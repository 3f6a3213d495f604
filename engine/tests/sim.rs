//! Simulator tests: dynamics, grasping, the six success tests, the experts, determinism.

use std::sync::Arc;

use p2pt_engine::sim::eval::{RolloutOptions, rollout};
use p2pt_engine::sim::expert::HOME;
use p2pt_engine::sim::policy::ExpertPolicy;
use p2pt_engine::sim::{SimAssets, SimConfig, TaskInstance, TaskKind, Thresholds, World};

fn assets() -> Arc<SimAssets> {
    SimAssets::load().unwrap()
}

fn no_cameras() -> SimConfig {
    SimConfig {
        cameras: Vec::new(),
        ..SimConfig::default()
    }
}

#[test]
#[ignore = "slow: run with --release -- --ignored --nocapture"]
fn probe_expert() {
    let assets = assets();
    let thresholds = Thresholds::shipped().unwrap();
    let n: u64 = std::env::var("P2PT_PROBE_SEEDS").ok().and_then(|s| s.parse().ok()).unwrap_or(10);
    let only = std::env::var("P2PT_PROBE_TASK").ok();
    for task in TaskKind::ALL {
        if only.as_deref().is_some_and(|o| o != task.name()) {
            continue;
        }
        let tool = assets.tool(task.tool()).unwrap();
        let mut ok = 0;
        for seed in 0..n {
            let instance = TaskInstance::generate(task, seed, tool, &thresholds).unwrap();
            let awkward = instance.awkward_start;
            let mut world = World::new(assets.clone(), no_cameras(), instance, HOME).unwrap();
            let mut policy = ExpertPolicy::new(assets.clone(), 30.0);
            let options = RolloutOptions {
                max_seconds: 60.0,
                stop_after_success_s: None,
            };
            match rollout(&mut world, &mut policy, &options, None) {
                Ok(r) if r.success => ok += 1,
                Ok(r) => println!("{task} seed {seed} (awkward {awkward}): FAIL {} {:?}", r.message, r.counters),
                Err(e) => println!("{task} seed {seed} (awkward {awkward}): ERROR {e}"),
            }
        }
        println!("{task}: {ok}/{n}");
    }
}

#[test]
#[ignore = "debugging aid"]
fn probe_plan_screwdriver() {
    use nalgebra::{Point3, Vector3};
    let assets = assets();
    let thresholds = Thresholds::shipped().unwrap();
    let tool = assets.tool(TaskKind::Screwdriver.tool()).unwrap();
    let instance = TaskInstance::generate(TaskKind::Screwdriver, 0, tool, &thresholds).unwrap();
    let plan = p2pt_engine::sim::expert::plan(&assets, &instance, 30.0).unwrap();
    for (k, s) in plan.steps.iter().enumerate().filter(|(_, s)| s.phase == "turn").step_by(10) {
        let f = s.tool * tool.tool_from_function;
        let tip = f.transform_point(&Point3::origin());
        let z = f.transform_vector(&Vector3::z());
        let x = f.transform_vector(&Vector3::x());
        println!("{k} tip {:.4} {:.4} {:.4} axis {:.3} {:.3} {:.3} x {:.3} {:.3} q {:?}", tip.x, tip.y, tip.z, z.x, z.y, z.z, x.x, x.y, s.action.joint_targets.map(|v| (v * 100.0).round() / 100.0));
    }
}

#[test]
#[ignore = "debugging aid"]
fn probe_run_screwdriver() {
    use nalgebra::{Point3, Vector3};
    let assets = assets();
    let thresholds = Thresholds::shipped().unwrap();
    let tool = assets.tool(TaskKind::Screwdriver.tool()).unwrap();
    let instance = TaskInstance::generate(TaskKind::Screwdriver, 0, tool, &thresholds).unwrap();
    let plan = p2pt_engine::sim::expert::plan(&assets, &instance, 30.0).unwrap();
    let mut world = World::new(assets.clone(), no_cameras(), instance, HOME).unwrap();
    for (k, s) in plan.steps.iter().enumerate() {
        world.step(&s.action).unwrap();
        if s.phase == "turn" && k % 10 == 0 {
            let st = world.state();
            let f = st.tool * tool.tool_from_function;
            let pf = s.tool * tool.tool_from_function;
            let tip = f.transform_point(&Point3::origin());
            let ptip = pf.transform_point(&Point3::origin());
            let x = f.transform_vector(&Vector3::x());
            let px = pf.transform_vector(&Vector3::x());
            println!("{k} tip err {:.4} heading {:.1} planned {:.1} | {}", (tip - ptip).norm(), x.y.atan2(x.x).to_degrees(), px.y.atan2(px.x).to_degrees(), world.status().message);
        }
    }
}
