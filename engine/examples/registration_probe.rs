//! Where registration goes wrong: registers every Nth frame of each clip in a folder with no
//! initial guess, as the pipeline does, and sorts each miss by its cause.
//!
//! A frame counts as registered when the pose lands within 1 cm and 10° of the ground truth (its
//! nearest symmetric equivalent). A miss is a **search miss** when the ground truth, refined by
//! one tracking step on the same frame, outranks the registered pose (the search never reached
//! it), and a **score miss** when it does not (render-and-compare prefers the wrong pose). The
//! ground truth is read only to sort the outcome.
//!
//! ```text
//! cargo run -p p2pt-engine --example registration_probe -- CLIPS EVERY [NAME-FILTER] [--config FILE]
//! ```
//!
//! Prints one line per clip (`.` registered, `S<mm>/<deg>` search miss, `R<mm>/<deg>` score
//! miss) and the totals.

use std::path::{Path, PathBuf};

use p2pt_engine::perception::clip::Clip;
use p2pt_engine::perception::mesh::MeshSource;
use p2pt_engine::perception::pipeline::PipelineConfig;
use p2pt_engine::perception::segment::{DepthSegmenter, Segmenter};
use p2pt_engine::perception::track::Tracker;
use p2pt_engine::tool::ToolLibrary;

/// Registration outcomes over some frames.
#[derive(Default)]
struct Tally {
    frames: usize,
    registered: usize,
    search_misses: usize,
    score_misses: usize,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let config = match args.iter().position(|a| a == "--config") {
        Some(i) if i + 1 < args.len() => {
            let path = args.remove(i + 1);
            args.remove(i);
            PipelineConfig::from_file(Path::new(&path))?
        }
        _ => PipelineConfig::shipped()?,
    };
    let (Some(folder), Some(every)) = (args.first(), args.get(1)) else {
        return Err("usage: registration_probe CLIPS EVERY [NAME-FILTER] [--config FILE]".into());
    };
    let every: usize = every
        .parse()
        .map_err(|_| format!("EVERY must be a whole number, not {every:?}"))?;
    let filter = args.get(2).cloned().unwrap_or_default();
    let mut paths: Vec<PathBuf> = std::fs::read_dir(folder)
        .map_err(|e| format!("{folder}: {e}"))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap") && p.to_string_lossy().contains(&filter))
        .collect();
    paths.sort();
    let library = ToolLibrary::builtin();
    let mut total = Tally::default();
    for path in paths {
        let clip = Clip::read(&path, None)?;
        let tool = MeshSource::Template(None).load(&library, clip.meta.tool)?;
        let mut segmenter = DepthSegmenter::new(config.segment.clone())?;
        segmenter.prepare(&clip.frames, &clip.intrinsics)?;
        let mut tracker = Tracker::new(&tool, &clip.intrinsics, config.track.clone())?;
        // A tracking step only: never registered afresh, however low its confidence.
        let refine_only = p2pt_engine::perception::track::TrackerConfig {
            lost_confidence: 0.0,
            ..config.track.clone()
        };
        let mut from_truth = Tracker::new(&tool, &clip.intrinsics, refine_only)?;
        let mut tally = Tally::default();
        let mut line = String::new();
        for i in (0..clip.frames.len()).step_by(every.max(1)) {
            let Some(truth) = clip.ground_truth_in_camera(i) else {
                return Err(format!("{}: frame {i} has no ground truth", path.display()).into());
            };
            let (mask, _) = segmenter.segment(i, &clip.frames[i], &clip.intrinsics)?;
            let (pose, comparison) = tracker.register(&clip.frames[i], &mask)?;
            let truth = tracker.closest_equivalent(&truth, &pose);
            from_truth.start_from(truth);
            let refined = from_truth.step(&clip.frames[i], &mask)?;
            let (mm, deg) = (
                pose.translation_distance(&truth) * 1e3,
                pose.rotation_distance_deg(&truth),
            );
            tally.frames += 1;
            if mm < 10.0 && deg < 10.0 {
                tally.registered += 1;
                line += " .";
            } else if refined.comparison.rank() > comparison.rank() {
                tally.search_misses += 1;
                line += &format!(" S{mm:.0}/{deg:.0}");
            } else {
                tally.score_misses += 1;
                line += &format!(" R{mm:.0}/{deg:.0}");
            }
        }
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        println!(
            "{name:32} registered {}/{} search misses {} score misses {} |{line}",
            tally.registered, tally.frames, tally.search_misses, tally.score_misses
        );
        total.frames += tally.frames;
        total.registered += tally.registered;
        total.search_misses += tally.search_misses;
        total.score_misses += tally.score_misses;
    }
    println!(
        "all: registered {}/{} search misses {} score misses {}",
        total.registered, total.frames, total.search_misses, total.score_misses
    );
    Ok(())
}
