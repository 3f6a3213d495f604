//! Model-backed segmentation: TorchScript modules traced here with tch (real TorchScript
//! archives, saved and loaded back as a user's export would be), through the documented
//! contract on rendered frames and in the pipeline; files that break the contract are refused,
//! naming the file.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use nalgebra::{Point3, UnitQuaternion, Vector3};
use tch::{CModule, Tensor};

use p2pt_engine::episode::Intrinsics;
use p2pt_engine::mesh::primitives::box_mesh;
use p2pt_engine::perception::clip::{Clip, Observation};
use p2pt_engine::perception::mesh::MeshSource;
use p2pt_engine::perception::pipeline::{self, PipelineConfig, RunOptions};
use p2pt_engine::perception::segment::Segmenter;
use p2pt_engine::perception::torchscript::TorchScriptSegmenter;
use p2pt_engine::pose::Pose;
use p2pt_engine::progress::NoProgress;
use p2pt_engine::render::{Camera, Frame, Renderer, Scene};
use p2pt_engine::tool::{ToolCategory, ToolLibrary};

/// Traces `f(rgb, depth)` on inputs of `h × w` into a TorchScript module saved at `path`.
fn trace(path: &Path, h: i64, w: i64, mut f: impl FnMut(&Tensor, &Tensor) -> Tensor) -> PathBuf {
    let inputs = [
        Tensor::zeros([1, 3, h, w], tch::kind::FLOAT_CPU),
        Tensor::zeros([1, 1, h, w], tch::kind::FLOAT_CPU),
    ];
    let module = CModule::create_by_tracing("Segmenter", "forward", &inputs, &mut |xs: &[Tensor]| {
        vec![f(&xs[0], &xs[1])]
    })
    .unwrap();
    module.save(path).unwrap();
    path.to_owned()
}

fn intrinsics() -> Intrinsics {
    Intrinsics::d435(320, 240)
}

/// A red hammer on a grey-brown table, with and without the hammer.
fn hammer_on_table() -> (Observation, Observation) {
    let library = ToolLibrary::try_builtin().unwrap();
    let tool = MeshSource::Template(Some(ToolCategory::Hammer))
        .load(&library, ToolCategory::Hammer)
        .unwrap();
    let rest = library.get(ToolCategory::Hammer).unwrap().table_from_tool_rest;
    let world_from_tool = Pose::from_parts(
        Vector3::new(0.02, -0.03, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.6),
    ) * rest;
    let camera = Camera::look_at(
        intrinsics(),
        Point3::new(-0.45, 0.0, 0.55),
        Point3::new(0.0, 0.0, 0.0),
        Vector3::z(),
    )
    .unwrap();
    let render = |with_tool: bool| {
        let mut scene = Scene::new();
        let table = box_mesh([1.6, 1.6, 0.04]).unwrap();
        scene
            .add(&table, Pose::from_translation(0.0, 0.0, -0.02), 2, [120, 110, 100])
            .unwrap();
        if with_tool {
            scene.add(&tool.mesh, world_from_tool, 1, [200, 60, 40]).unwrap();
        }
        let mut frame = Frame::new(320, 240);
        Renderer::new().render(&scene, &camera, &mut frame).unwrap();
        Observation {
            t: 0.0,
            rgb: frame.rgb().to_vec(),
            depth: Some(frame.depth().to_vec()),
            world_from_camera: Some(camera.world_from_camera),
        }
    };
    (render(true), render(false))
}

#[test]
fn an_exported_segmenter_finds_the_tool_through_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    // Red minus green: the red hammer against the table. Sensitive to the channel order and to
    // the image's layout (a transposed or channel-swapped input finds nothing like the hammer).
    let model = trace(&dir.path().join("red.pt"), 240, 320, |rgb, _| {
        (rgb.narrow(1, 0, 1) - rgb.narrow(1, 1, 1) - 0.12) * 40.0
    });
    let (frame, table) = hammer_on_table();
    let mut segmenter = TorchScriptSegmenter::load(&model).unwrap();
    assert!(segmenter.name().contains("red.pt"));
    let (mask, score) = segmenter.segment(0, &frame, &intrinsics()).unwrap();
    // The hammer's pixels: where the render with it is nearer than the one without.
    let (d1, d0) = (frame.depth.as_ref().unwrap(), table.depth.as_ref().unwrap());
    let truth: Vec<bool> = d1.iter().zip(d0).map(|(a, b)| *a > 0.0 && *a < b - 1e-3).collect();
    let both = mask.data.iter().zip(&truth).filter(|(a, b)| **a && **b).count();
    let either = mask.data.iter().zip(&truth).filter(|(a, b)| **a || **b).count();
    let iou = both as f64 / either as f64;
    assert!(truth.iter().filter(|t| **t).count() > 300, "the hammer is in view");
    assert!(iou > 0.85, "IoU with the hammer's pixels {iou:.3}");
    assert!(score > 0.5 && score <= 1.0, "score {score}");
    // The table alone: nothing.
    let (empty, empty_score) = segmenter.segment(1, &table, &intrinsics()).unwrap();
    assert_eq!(empty.count(), 0);
    assert_eq!(empty_score, 0.0);
}

#[test]
fn segmenter_files_that_break_the_contract_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let (frame, _) = hammer_on_table();
    // Missing, and not TorchScript at all.
    let missing = dir.path().join("missing.pt");
    let err = TorchScriptSegmenter::load(&missing).unwrap_err().to_string();
    assert!(err.contains("missing.pt") && err.contains("no such"), "{err}");
    let garbage = dir.path().join("garbage.pt");
    std::fs::write(&garbage, b"not a zip archive").unwrap();
    let err = TorchScriptSegmenter::load(&garbage).unwrap_err().to_string();
    assert!(
        err.contains("garbage.pt") && err.contains("not a TorchScript module"),
        "{err}"
    );
    // An output of another size.
    let small = trace(&dir.path().join("small.pt"), 240, 320, |rgb, _| {
        rgb.narrow(1, 0, 1).narrow(2, 0, 10).narrow(3, 0, 10)
    });
    let err = TorchScriptSegmenter::load(&small)
        .unwrap()
        .segment(3, &frame, &intrinsics())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("small.pt") && err.contains("frame 3") && err.contains("[1, 1, 10, 10]"),
        "{err}"
    );
    // NaN in the output.
    let nan = trace(&dir.path().join("nan.pt"), 240, 320, |_, depth| depth * f64::NAN);
    let err = TorchScriptSegmenter::load(&nan)
        .unwrap()
        .segment(0, &frame, &intrinsics())
        .unwrap_err()
        .to_string();
    assert!(err.contains("nan.pt") && err.contains("NaN"), "{err}");
    // A forward of one argument: libtorch's own complaint, first line only, naming the file.
    let one = dir.path().join("one.pt");
    CModule::create_by_tracing(
        "Segmenter",
        "forward",
        &[Tensor::zeros([1, 3, 240, 320], tch::kind::FLOAT_CPU)],
        &mut |xs: &[Tensor]| vec![xs[0].narrow(1, 0, 1)],
    )
    .unwrap()
    .save(&one)
    .unwrap();
    let err = TorchScriptSegmenter::load(&one)
        .unwrap()
        .segment(0, &frame, &intrinsics())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("one.pt") && err.contains("forward failed") && !err.contains('\n'),
        "{err}"
    );
}

#[test]
fn the_pipeline_tracks_with_an_exported_segmenter() {
    let dir = tempfile::tempdir().unwrap();
    let library = ToolLibrary::try_builtin().unwrap();
    let clips = dir.path().join("clips");
    // A static camera, 15 frames at 160 × 120.
    let config = p2pt_engine::sim::human::HumanClipConfig {
        duration_s: [1.5, 1.5],
        egocentric_fraction: 0.0,
        ..p2pt_engine::sim::human::HumanClipConfig::preview()
    };
    let report = p2pt_engine::sim::human::generate_corpus(&library, 1, 3, &config, &clips, &NoProgress).unwrap();
    // A background-subtraction model exported as TorchScript: the clip's farthest depth per
    // pixel baked in as the background, foreground 8 mm or more in front of it.
    let clip = Clip::read(&report.files[0], None).unwrap();
    let (w, h) = (clip.intrinsics.width as usize, clip.intrinsics.height as usize);
    let mut background = vec![0f32; w * h];
    for frame in &clip.frames {
        for (b, &d) in background.iter_mut().zip(frame.depth.as_ref().unwrap()) {
            *b = b.max(d);
        }
    }
    let background = Tensor::from_slice(&background).view([1, 1, h as i64, w as i64]);
    let model = trace(&dir.path().join("background.pt"), h as i64, w as i64, |_, depth| {
        let logits = (&background - depth - 0.008) * 400.0;
        logits.where_self(&depth.gt(0.0), &Tensor::from(-10.0f32))
    });
    let nothing = trace(&dir.path().join("nothing.pt"), h as i64, w as i64, |_, depth| {
        depth.zeros_like() - 1.0
    });
    let run_with = |segment_model: Option<&Path>, mask_from: Option<&Path>, out: &Path| {
        let options = RunOptions {
            segment_model: segment_model.map(Path::to_owned),
            mask_from: mask_from.map(Path::to_owned),
            ..RunOptions::default()
        };
        pipeline::run(
            std::slice::from_ref(&clips),
            &options,
            &PipelineConfig::shipped().unwrap(),
            &library,
            out,
            &NoProgress,
        )
    };
    let run = |model: Option<&Path>, out: &str| {
        let report = run_with(model, None, &dir.path().join(out)).unwrap();
        assert_eq!(report.processed.len(), 1, "{:?}", report.failed);
        report.processed[0].clone()
    };
    let found = run(Some(&model), "with_model");
    let auc = found.errors.as_ref().unwrap().errors.auc_add_s;
    let builtin = run(None, "builtin");
    let builtin_auc = builtin.errors.as_ref().unwrap().errors.auc_add_s;
    eprintln!("ADD-S AUC {auc:.3} with the exported segmenter, {builtin_auc:.3} with the built-in one");
    // One spoon clip of 15 frames at 160 × 120, where a frame or two decides a few hundredths:
    // 0.559 against 0.397 when written; 0.551 against 0.265 before the tight occluder refinement
    // became the default (2026-12-25), 0.422 against 0.479 with it. A segmenter that finds the
    // tool keeps well clear of the blind run below (lost on every frame) and near the built-in.
    assert!(
        auc > 0.35 && auc >= builtin_auc - 0.1,
        "ADD-S AUC {auc:.3} with the exported segmenter, {builtin_auc:.3} with the built-in one"
    );
    // The model is what the tracker sees: a model that finds nothing loses the tool.
    let blind = run(Some(&nothing), "blind");
    assert!(
        blind.quality.lost_fraction > 0.9,
        "lost on {:.2} of the frames with a segmenter that finds nothing",
        blind.quality.lost_fraction
    );
    // A bad model is refused before any clip is tracked, naming it; so are two segment stages.
    let garbage = dir.path().join("garbage.pt");
    std::fs::write(&garbage, b"nope").unwrap();
    let out = dir.path().join("bad");
    let err = run_with(Some(&garbage), None, &out).unwrap_err().to_string();
    assert!(err.contains("garbage.pt"), "{err}");
    assert!(!out.exists(), "nothing written for a refused run");
    let err = run_with(Some(&model), Some(dir.path()), &out).unwrap_err().to_string();
    assert!(err.contains("two segment stages"), "{err}");
}
