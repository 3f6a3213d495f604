//! The online tracker (pixels to poses frame by frame, as a policy on the robot gets its tool
//! pose): the robot's own pixels are filtered out, and the tool is followed through a scripted
//! expert's episode — lying on the table, grasped, carried — from frames a policy's plans apart.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::collections::VecDeque;

use p2pt_engine::perception::mesh::MeshSource;
use p2pt_engine::perception::online::{OnlineTracker, RobotSelfFilter, RobotView};
use p2pt_engine::perception::pipeline::PipelineConfig;
use p2pt_engine::sim::policy::{ExpertPolicy, Observation, Policy};
use p2pt_engine::sim::world::{Action, ROBOT_INSTANCE, TABLE_INSTANCE, TOOL_INSTANCE, default_cameras};
use p2pt_engine::sim::{SimAssets, SimConfig, TaskInstance, TaskKind, Thresholds, World};

fn world(assets: &std::sync::Arc<SimAssets>, task: TaskKind, seed: u64) -> World {
    let tool = assets.tool(task.tool()).unwrap();
    let instance = TaskInstance::generate(task, seed, tool, &Thresholds::shipped().unwrap()).unwrap();
    let config = SimConfig {
        cameras: default_cameras(320, 240),
        ..SimConfig::default()
    };
    World::new(assets.clone(), config, instance, p2pt_engine::sim::expert::HOME).unwrap()
}

/// Tracks the tool of `task` through the expert's episode, a frame every `every` control steps;
/// returns (translation error m, lost) per tracked frame, and the frames tracked while held.
fn follow(task: TaskKind, seed: u64, every: usize) -> (Vec<(f64, bool)>, usize) {
    let assets = SimAssets::load().unwrap();
    let mut world = world(&assets, task, seed);
    let tool = MeshSource::Template(None).load(&assets.library, task.tool()).unwrap();
    let rendered = world.render().unwrap();
    let (_, camera, _) = rendered.iter().find(|(n, _, _)| n == "front").unwrap();
    let config = PipelineConfig::shipped().unwrap();
    let filter = RobotSelfFilter::new(assets.clone()).unwrap();
    let mut tracker = OnlineTracker::new(&tool, camera, &config, Some(filter)).unwrap();
    let mut expert = ExpertPolicy::new(assets.clone(), 30.0);
    expert.reset(world.instance()).unwrap();
    let mut queue: VecDeque<Action> = VecDeque::new();
    let mut out = Vec::new();
    let mut held = 0;
    for step in 0..1200 {
        let state = world.state();
        if step % every == 0 {
            let rendered = world.render().unwrap();
            let (_, _, frame) = rendered.iter().find(|(n, _, _)| n == "front").unwrap();
            let robot = RobotView {
                q: state.q,
                finger: state.finger,
                world_from_tcp: state.tcp,
            };
            let e = tracker
                .update(state.t, frame.rgb(), frame.depth(), Some(&robot))
                .unwrap();
            out.push((e.world_from_tool.translation_distance(&state.tool), e.lost));
            held += usize::from(state.holding);
        }
        if queue.is_empty() {
            let status = world.status();
            let chunk = expert
                .act(&Observation {
                    robot: &state,
                    instruction: "",
                    images: &[],
                    status: &status,
                })
                .unwrap();
            if chunk.done {
                break;
            }
            queue.extend(chunk.actions.iter().take(chunk.execute.max(1)).copied());
        }
        let Some(action) = queue.pop_front() else { break };
        world.step(&action).unwrap();
    }
    (out, held)
}

#[test]
fn the_robot_s_own_pixels_are_filtered_out_and_the_tool_s_are_kept() {
    let assets = SimAssets::load().unwrap();
    let mut world = world(&assets, TaskKind::Hammer, 3);
    // Reach towards the hammer so that the arm and the tool share the view.
    let mut filter = RobotSelfFilter::new(assets.clone()).unwrap();
    let state = world.state();
    let rendered = world.render().unwrap();
    let (_, camera, frame) = rendered.iter().find(|(n, _, _)| n == "front").unwrap();
    let robot = RobotView {
        q: state.q,
        finger: state.finger,
        world_from_tcp: state.tcp,
    };
    let own = filter.mask(camera, &robot.q, robot.finger, frame.depth()).unwrap();
    let (mut robot_px, mut robot_hit, mut tool_px, mut tool_hit, mut other_hit) = (0, 0, 0, 0, 0);
    for (i, &id) in frame.mask().iter().enumerate() {
        let is_robot = (ROBOT_INSTANCE..TABLE_INSTANCE).contains(&id);
        robot_px += usize::from(is_robot);
        robot_hit += usize::from(is_robot && own.data[i]);
        tool_px += usize::from(id == TOOL_INSTANCE);
        tool_hit += usize::from(id == TOOL_INSTANCE && own.data[i]);
        other_hit += usize::from(!is_robot && id != TOOL_INSTANCE && own.data[i]);
    }
    assert!(robot_px > 500, "the robot is in view ({robot_px} px)");
    assert!(tool_px > 50, "the tool is in view ({tool_px} px)");
    assert!(
        robot_hit as f64 > 0.97 * robot_px as f64,
        "{robot_hit} of {robot_px} robot pixels filtered"
    );
    assert_eq!(tool_hit, 0, "tool pixels taken for the robot");
    assert!(
        (other_hit as f64) < 0.02 * robot_px as f64,
        "{other_hit} pixels of the scene taken for the robot"
    );
    // A depth image of the wrong size is refused by name.
    let e = filter
        .mask(camera, &robot.q, robot.finger, &[0.0; 10])
        .unwrap_err()
        .to_string();
    assert!(e.contains("depth"), "{e}");
}

#[test]
fn the_tool_is_followed_through_expert_episodes_from_frames_a_plan_apart() {
    // A frame every 16 control steps (0.53 s), as the policy's receding horizon looks, through
    // one expert episode of each task: the tool on the table, grasped, carried, used.
    let mut all = Vec::new();
    for task in TaskKind::ALL {
        let (errors, held) = follow(task, 5, 16);
        assert!(errors.len() > 10, "{task:?}: {} frames", errors.len());
        assert!(held > 3, "{task:?}: the tool was carried in {held} tracked frames");
        let mut t: Vec<f64> = errors.iter().map(|(e, _)| *e).collect();
        t.sort_by(f64::total_cmp);
        let median = t[t.len() / 2];
        eprintln!(
            "{task:?}: {} frames ({held} held): median error {:.1} mm, p90 {:.1} mm, {:.0}% within 2 cm, {} lost; per frame (mm) {:?}",
            t.len(),
            median * 1e3,
            t[t.len() * 9 / 10] * 1e3,
            t.iter().filter(|&&e| e < 0.02).count() as f64 * 100.0 / t.len() as f64,
            errors.iter().filter(|(_, l)| *l).count(),
            errors.iter().map(|(e, _)| (e * 1e3).round() as i64).collect::<Vec<_>>()
        );
        assert!(median < 0.01, "{task:?}: median error {:.1} mm", median * 1e3);
        all.extend(t);
    }
    let within = all.iter().filter(|&&e| e < 0.02).count() as f64 / all.len() as f64;
    assert!(within > 0.8, "{:.0}% of frames within 2 cm", within * 100.0);
}
