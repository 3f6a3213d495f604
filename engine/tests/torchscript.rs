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
use p2pt_engine::perception::torchscript::{TorchScriptMesher, TorchScriptSegmenter};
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

/// One simulated human clip (a spoon, 15 frames at 160 × 120, a static camera) in `dir/clips`:
/// the folder and the file.
fn spoon_clip(dir: &Path, library: &ToolLibrary) -> (PathBuf, PathBuf) {
    let clips = dir.join("clips");
    let config = p2pt_engine::sim::human::HumanClipConfig {
        duration_s: [1.5, 1.5],
        egocentric_fraction: 0.0,
        ..p2pt_engine::sim::human::HumanClipConfig::preview()
    };
    let report = p2pt_engine::sim::human::generate_corpus(library, 1, 3, &config, &clips, &NoProgress).unwrap();
    let file = report.files[0].clone();
    (clips, file)
}

/// The pipeline on the clips of `clips` into `out`.
fn run_pipeline(
    clips: &Path,
    options: &RunOptions,
    config: &PipelineConfig,
    library: &ToolLibrary,
    out: &Path,
) -> Result<pipeline::PipelineReport, p2pt_engine::perception::PerceptionError> {
    pipeline::run(&[clips.to_owned()], options, config, library, out, &NoProgress)
}

fn intrinsics() -> Intrinsics {
    Intrinsics::d435(320, 240)
}

/// A red hammer on a grey-brown table: the hammer's model and true `camera_from_tool`, and the
/// frame rendered with and without it.
struct HammerScene {
    tool: p2pt_engine::perception::mesh::ToolModel,
    camera_from_tool: Pose,
    frame: Observation,
    table: Observation,
}

impl HammerScene {
    fn new() -> Self {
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
        let (frame, table) = (render(true), render(false));
        Self {
            camera_from_tool: camera.world_from_camera.inverse() * world_from_tool,
            tool,
            frame,
            table,
        }
    }

    /// The hammer's pixels: where the render with it is nearer than the one without.
    fn truth(&self) -> p2pt_engine::perception::segment::Mask {
        let (d1, d0) = (self.frame.depth.as_ref().unwrap(), self.table.depth.as_ref().unwrap());
        p2pt_engine::perception::segment::Mask {
            width: 320,
            height: 240,
            data: d1.iter().zip(d0).map(|(a, b)| *a > 0.0 && *a < b - 1e-3).collect(),
        }
    }
}

#[test]
fn an_exported_segmenter_finds_the_tool_through_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    // Red minus green: the red hammer against the table. Sensitive to the channel order and to
    // the image's layout (a transposed or channel-swapped input finds nothing like the hammer).
    let model = trace(&dir.path().join("red.pt"), 240, 320, |rgb, _| {
        (rgb.narrow(1, 0, 1) - rgb.narrow(1, 1, 1) - 0.12) * 40.0
    });
    let scene = HammerScene::new();
    let (frame, table) = (&scene.frame, &scene.table);
    let mut segmenter = TorchScriptSegmenter::load(&model).unwrap();
    assert!(segmenter.name().contains("red.pt"));
    let (mask, score) = segmenter.segment(0, frame, &intrinsics()).unwrap();
    let truth = scene.truth().data;
    let both = mask.data.iter().zip(&truth).filter(|(a, b)| **a && **b).count();
    let either = mask.data.iter().zip(&truth).filter(|(a, b)| **a || **b).count();
    let iou = both as f64 / either as f64;
    assert!(truth.iter().filter(|t| **t).count() > 300, "the hammer is in view");
    assert!(iou > 0.85, "IoU with the hammer's pixels {iou:.3}");
    assert!(score > 0.5 && score <= 1.0, "score {score}");
    // The table alone: nothing.
    let (empty, empty_score) = segmenter.segment(1, table, &intrinsics()).unwrap();
    assert_eq!(empty.count(), 0);
    assert_eq!(empty_score, 0.0);
}

#[test]
fn segmenter_files_that_break_the_contract_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let frame = HammerScene::new().frame;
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
    let (clips, file) = spoon_clip(dir.path(), &library);
    // A background-subtraction model exported as TorchScript: the clip's farthest depth per
    // pixel baked in as the background, foreground 8 mm or more in front of it.
    let clip = Clip::read(&file, None).unwrap();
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
        run_pipeline(&clips, &options, &PipelineConfig::shipped().unwrap(), &library, out)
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

/// Traces `f(rgb, mask, depth, intrinsics)` on inputs of `h × w` into a mesher saved at `path`.
fn trace_mesher(path: &Path, h: i64, w: i64, mut f: impl FnMut(&[Tensor]) -> Vec<Tensor>) -> PathBuf {
    let inputs = [
        Tensor::zeros([1, 3, h, w], tch::kind::FLOAT_CPU),
        Tensor::zeros([1, 1, h, w], tch::kind::FLOAT_CPU),
        Tensor::ones([1, 1, h, w], tch::kind::FLOAT_CPU),
        Tensor::from_slice(&[100f32, 100.0, 50.0, 50.0]),
    ];
    CModule::create_by_tracing("Mesher", "forward", &inputs, &mut f)
        .unwrap()
        .save(path)
        .unwrap();
    path.to_owned()
}

/// The centre of the masked pixels with depth, back-projected through `[fx, fy, cx, cy]`:
/// `[3]`, in the camera frame (m).
fn masked_centre(mask: &Tensor, depth: &Tensor, k: &Tensor, h: i64, w: i64) -> Tensor {
    let valid = mask * depth.gt(0.0).to_kind(tch::Kind::Float);
    let u = Tensor::arange(w, tch::kind::FLOAT_CPU).view([1, 1, 1, w]);
    let v = Tensor::arange(h, tch::kind::FLOAT_CPU).view([1, 1, h, 1]);
    let x = (u - k.get(2)) * depth / k.get(0);
    let y = (v - k.get(3)) * depth / k.get(1);
    let n = valid.sum(tch::Kind::Float).clamp_min(1.0);
    Tensor::stack(
        &[
            (x * &valid).sum(tch::Kind::Float) / &n,
            (y * &valid).sum(tch::Kind::Float) / &n,
            (depth * &valid).sum(tch::Kind::Float) / &n,
        ],
        0,
    )
}

/// A mesh turned by `rotation` (row-major 3 × 3) as constant tensors: its vertices `[V, 3]` and
/// faces `[F · 3]`. Made before tracing: a tensor made inside the traced function from Rust data
/// is not recorded as a constant.
fn mesh_constants(mesh: &p2pt_engine::mesh::TriMesh, rotation: [f32; 9]) -> (Tensor, Tensor) {
    let v: Vec<f32> = mesh
        .vertices
        .iter()
        .flat_map(|p| p.coords.iter().map(|&x| x as f32))
        .collect();
    let f: Vec<i64> = mesh
        .triangles
        .iter()
        .flat_map(|t| t.iter().map(|&i| i64::from(i)))
        .collect();
    let r = Tensor::from_slice(&rotation).view([3, 3]);
    (
        Tensor::from_slice(&v).view([-1, 3]).matmul(&r.transpose(0, 1)),
        Tensor::from_slice(&f),
    )
}

/// The contract's triangle corners `[F, 3, 3]` of `mesh_constants`' mesh moved by the traced
/// `offset` `[3]`.
fn mesh_tensors(constants: &(Tensor, Tensor), offset: &Tensor) -> Vec<Tensor> {
    let vertices = &constants.0 + offset.view([1, 3]);
    vec![vertices.index_select(0, &constants.1).view([-1, 3, 3])]
}

/// Every triangle's corners (m).
fn corners(mesh: &p2pt_engine::mesh::TriMesh) -> Vec<Point3<f64>> {
    mesh.triangles
        .iter()
        .flat_map(|t| t.iter().map(|&i| mesh.vertices[i as usize]))
        .collect()
}

#[test]
fn an_exported_mesher_reconstructs_the_tool_through_the_contract() {
    let dir = tempfile::tempdir().unwrap();
    let library = ToolLibrary::try_builtin().unwrap();
    let template = library.get(ToolCategory::Hammer).unwrap().mesh.clone();
    // The template put where the masked depth's centre is: sensitive to the order of the inputs
    // (mask, depth, intrinsics) and to the image's layout.
    let constants = mesh_constants(&template, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let model = trace_mesher(&dir.path().join("mesher.pt"), 240, 320, |xs| {
        let centre = masked_centre(&xs[1], &xs[2], &xs[3], 240, 320);
        mesh_tensors(&constants, &centre)
    });
    let scene = HammerScene::new();
    let (frame, mask) = (&scene.frame, scene.truth());
    let d1 = frame.depth.as_ref().unwrap();
    let k = intrinsics();
    let (mut sum, mut n) = (Vector3::zeros(), 0.0);
    for (i, _) in mask.data.iter().enumerate().filter(|(_, m)| **m) {
        let z = f64::from(d1[i]);
        let (u, v) = ((i % 320) as f64, (i / 320) as f64);
        sum += Vector3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z);
        n += 1.0;
    }
    let centre = sum / n;
    let mut mesher = TorchScriptMesher::load(&model).unwrap();
    assert!(mesher.name().contains("mesher.pt"));
    let mesh = mesher.mesh(0, frame, &mask, &k).unwrap();
    assert_eq!(mesh.triangles.len(), template.triangles.len());
    // Corners at one place are one vertex: no more vertices than the template's.
    assert!(mesh.vertices.len() <= template.vertices.len());
    let worst = corners(&mesh)
        .iter()
        .zip(&corners(&template))
        .map(|(a, b)| (a - (b + centre)).norm())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-4,
        "a corner {worst:.6} m from the template's at the masked centre"
    );
}

#[test]
fn mesher_files_that_break_the_contract_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let frame = HammerScene::new().frame;
    let mask = p2pt_engine::perception::segment::Mask {
        width: 320,
        height: 240,
        data: vec![true; 320 * 240],
    };
    let tri = box_mesh([0.1, 0.02, 0.02]).unwrap();
    let at = Tensor::from_slice(&[0f32, 0.0, 0.5]);
    let constants = mesh_constants(&tri, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    type Traced<'a> = Box<dyn FnMut(&[Tensor]) -> Vec<Tensor> + 'a>;
    let cases: Vec<(&str, Traced, &str)> = vec![
        (
            "indexed.pt",
            Box::new(|_: &[Tensor]| vec![at.view([1, 3]).repeat([3, 1])]),
            "the output is [3, 3]: the contract is the triangles' corners [F, 3, 3]",
        ),
        (
            "no_faces.pt",
            Box::new(|_: &[Tensor]| vec![Tensor::zeros([0, 3, 3], tch::kind::FLOAT_CPU)]),
            "the mesh has no faces",
        ),
        (
            "nan.pt",
            Box::new(|xs: &[Tensor]| {
                let out = mesh_tensors(&constants, &at);
                vec![&out[0] * (xs[2].sum(tch::Kind::Float) * f64::NAN)]
            }),
            "a corner of triangle 0 is not a finite number",
        ),
    ];
    for (name, mut f, expected) in cases {
        let path = trace_mesher(&dir.path().join(name), 240, 320, &mut f);
        let err = TorchScriptMesher::load(&path)
            .unwrap()
            .mesh(0, &frame, &mask, &intrinsics())
            .unwrap_err()
            .to_string();
        assert!(err.contains(name) && err.contains(expected), "{name}: {err}");
    }
    let err = TorchScriptMesher::load(&dir.path().join("missing.pt"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("missing.pt") && err.contains("no such mesher model"),
        "{err}"
    );
}

#[test]
fn the_pipeline_tracks_a_mesh_an_exported_model_made() {
    let dir = tempfile::tempdir().unwrap();
    let library = ToolLibrary::try_builtin().unwrap();
    let (clips, file) = spoon_clip(dir.path(), &library);
    let clip = Clip::read(&file, None).unwrap();
    let (w, h) = (clip.intrinsics.width as i64, clip.intrinsics.height as i64);
    let template = library.get(clip.meta.tool).unwrap().mesh.clone();
    // The clip's template, turned by 90° about x and put at the masked depth's centre: a mesh in
    // a frame of its own, which the score must align with the ground truth's.
    let turned = [1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0];
    let constants = mesh_constants(&template, turned);
    let model = trace_mesher(&dir.path().join("mesher.pt"), h, w, |xs| {
        let centre = masked_centre(&xs[1], &xs[2], &xs[3], h, w);
        mesh_tensors(&constants, &centre)
    });
    let run_with = |mesh_model: Option<&Path>, mesh: MeshSource, out: &Path| {
        let options = RunOptions {
            mesh_model: mesh_model.map(Path::to_owned),
            mesh,
            ..RunOptions::default()
        };
        run_pipeline(&clips, &options, &PipelineConfig::shipped().unwrap(), &library, out)
    };
    let run = |model: Option<&Path>, out: &str| {
        let report = run_with(model, MeshSource::Template(None), &dir.path().join(out)).unwrap();
        assert_eq!(report.processed.len(), 1, "{:?}", report.failed);
        report.processed[0].clone()
    };
    let made = run(Some(&model), "with_model");
    let builtin = run(None, "template");
    let auc = made.errors.as_ref().unwrap().errors.auc_add_s;
    let template_auc = builtin.errors.as_ref().unwrap().errors.auc_add_s;
    let mesh_error = made.errors.as_ref().unwrap().mesh_error_m.unwrap();
    eprintln!(
        "ADD-S AUC {auc:.3} with the model's mesh (aligned; {:.1} mm from the template's surface), {template_auc:.3} with the template",
        mesh_error * 1e3
    );
    // The template's own shape: only the samples and the alignment part it from itself.
    assert!(
        mesh_error < 0.005,
        "the model's mesh {:.1} mm from the template",
        mesh_error * 1e3
    );
    assert!(builtin.errors.as_ref().unwrap().mesh_error_m.is_none());
    assert!(made.mesh.contains("mesher.pt"), "{}", made.mesh);
    // The mesh written beside the episode is the model's: the template's size and faces.
    let obj = made.output.with_extension("tool.obj");
    let written = p2pt_engine::mesh::io::load_mesh(&obj, p2pt_engine::mesh::LengthUnit::Metre).unwrap();
    assert_eq!(written.triangles.len(), template.triangles.len());
    assert!((written.diameter() - template.diameter()).abs() < 1e-3);
    // A mesh behind the camera breaks the contract (the frame's camera frame): the clip fails,
    // naming the model.
    let back = Tensor::from_slice(&[0f32, 0.0, -0.5]);
    let behind = trace_mesher(&dir.path().join("behind.pt"), h, w, |_| mesh_tensors(&constants, &back));
    let report = run_with(Some(&behind), MeshSource::Template(None), &dir.path().join("behind")).unwrap();
    assert!(report.processed.is_empty());
    let error = &report.failed[0].error;
    assert!(
        error.contains("behind.pt") && error.contains("behind the camera"),
        "{error}"
    );
    // 0.754 against 0.479 when written (1.5 mm from the template's surface): the alignment takes
    // out any error the same on every frame (of a 15-frame clip, much of it), so an aligned score
    // is not comparable with a template's; it must only not lose the tool.
    assert!(
        auc > 0.3 && auc >= template_auc - 0.15,
        "ADD-S AUC {auc:.3} with the model's mesh, {template_auc:.3} with the template"
    );
    // Two mesh stages, or a file that is no model, are refused before any clip is tracked.
    let out = dir.path().join("bad");
    let file = MeshSource::File {
        path: obj.clone(),
        unit: p2pt_engine::mesh::LengthUnit::Metre,
        symmetry: Default::default(),
    };
    let err = run_with(Some(&model), file, &out).unwrap_err().to_string();
    assert!(err.contains("two mesh stages"), "{err}");
    let garbage = dir.path().join("garbage.pt");
    std::fs::write(&garbage, b"nope").unwrap();
    let err = run_with(Some(&garbage), MeshSource::Template(None), &out)
        .unwrap_err()
        .to_string();
    assert!(err.contains("garbage.pt"), "{err}");
    assert!(!out.exists(), "nothing written for a refused run");
}

/// Traces `f(observed, rendered)` on crops of `size` pixels into a module saved at `path`.
fn trace_crops(path: &Path, size: i64, mut f: impl FnMut(&Tensor, &Tensor) -> Tensor) -> PathBuf {
    let inputs = [
        Tensor::zeros([3, 7, size, size], tch::kind::FLOAT_CPU),
        Tensor::zeros([3, 4, size, size], tch::kind::FLOAT_CPU),
    ];
    CModule::create_by_tracing("Crops", "forward", &inputs, &mut |xs: &[Tensor]| {
        vec![f(&xs[0], &xs[1])]
    })
    .unwrap()
    .save(path)
    .unwrap();
    path.to_owned()
}

/// Per hypothesis `[N]`: rendered pixels whose observed point lies within 1 cm of the model's,
/// less those where the camera sees more than 1 cm behind the model (through it).
fn geometric_score(observed: &Tensor, rendered: &Tensor) -> Tensor {
    let silhouette = rendered.narrow(1, 3, 1);
    let seen = observed
        .narrow(1, 3, 3)
        .abs()
        .sum_dim_intlist(&[1i64][..], true, tch::Kind::Float)
        .gt(0.0);
    let both = &silhouette * seen.to_kind(tch::Kind::Float);
    let gap = observed.narrow(1, 3, 3) - rendered.narrow(1, 0, 3);
    let near = gap.norm_scalaropt_dim(2.0, 1, true).lt(0.01).to_kind(tch::Kind::Float);
    let through = gap.narrow(1, 2, 1).gt(0.01).to_kind(tch::Kind::Float);
    (&both * (near - through)).sum_dim_intlist(&[1i64, 2, 3][..], false, tch::Kind::Float)
}

/// Per hypothesis `[N, 6]`: no turn, and the move from the rendered points' centre to the
/// observed tool points' centre (the candidate mask's) — the translation that lays one on the
/// other.
fn centre_refiner(observed: &Tensor, rendered: &Tensor) -> Tensor {
    let centre = |points: &Tensor, weight: &Tensor| {
        (points * weight).sum_dim_intlist(&[2i64, 3][..], false, tch::Kind::Float)
            / weight
                .sum_dim_intlist(&[2i64, 3][..], false, tch::Kind::Float)
                .clamp_min(1.0)
    };
    let seen = observed
        .narrow(1, 3, 3)
        .abs()
        .sum_dim_intlist(&[1i64][..], true, tch::Kind::Float)
        .gt(0.0);
    let tool = observed.narrow(1, 6, 1) * seen.to_kind(tch::Kind::Float);
    let moved = centre(&observed.narrow(1, 3, 3), &tool) - centre(&rendered.narrow(1, 0, 3), &rendered.narrow(1, 3, 1));
    Tensor::cat(&[moved.zeros_like(), moved], 1)
}

#[test]
fn an_exported_refiner_moves_a_hypothesis_onto_the_tool_through_the_contract() {
    use p2pt_engine::perception::hypothesis::PoseRefiner;
    use p2pt_engine::perception::torchscript::TorchScriptRefiner;
    use p2pt_engine::perception::track::{Tracker, TrackerConfig};
    let dir = tempfile::tempdir().unwrap();
    let model = trace_crops(&dir.path().join("refiner.pt"), 64, centre_refiner);
    let scene = HammerScene::new();
    let (tool, truth, frame, mask) = (&scene.tool, scene.camera_from_tool, &scene.frame, scene.truth());
    let mut tracker = Tracker::new(tool, &intrinsics(), TrackerConfig::default()).unwrap();
    let mut refiner = TorchScriptRefiner::load(&model).unwrap();
    assert!(refiner.name().contains("refiner.pt"));
    // 2 cm off across the view and 1 cm in depth: each step moves the hypothesis by the offset of
    // the centres it sees.
    let mut pose = Pose::from_translation(0.015, -0.012, 0.01) * truth;
    let start = (pose.translation() - truth.translation()).norm();
    for _ in 0..4 {
        let crops = tracker.crops(frame, &mask, &[pose], 64).unwrap();
        let update = refiner.refine(&crops).unwrap()[0];
        assert_eq!(update.rotation, Vector3::zeros());
        pose = update.apply(&pose, &crops[0].centre);
    }
    let end = (pose.translation() - truth.translation()).norm();
    assert!(
        start > 0.02 && end < 0.004,
        "{:.1} mm off before, {:.1} mm after",
        start * 1e3,
        end * 1e3
    );
}

#[test]
fn an_exported_scorer_orders_the_registration() {
    use p2pt_engine::perception::torchscript::TorchScriptScorer;
    use p2pt_engine::perception::track::{Tracker, TrackerConfig};
    let dir = tempfile::tempdir().unwrap();
    let good = trace_crops(&dir.path().join("scorer.pt"), 64, geometric_score);
    let worst = trace_crops(&dir.path().join("worst.pt"), 64, |o, r| -geometric_score(o, r));
    let scene = HammerScene::new();
    let (tool, truth, frame, mask) = (&scene.tool, scene.camera_from_tool, &scene.frame, scene.truth());
    let config = TrackerConfig {
        model_crop_px: 64,
        ..TrackerConfig::default()
    };
    let register = |scorer: &Path| {
        let mut tracker = Tracker::new(tool, &intrinsics(), config.clone()).unwrap();
        tracker.set_models(None, Some(Box::new(TorchScriptScorer::load(scorer).unwrap())));
        let (pose, _) = tracker.register(frame, &mask).unwrap();
        tracker.pose_distance(&pose, &truth)
    };
    // The scorer's order is the registration's: a sensible one finds the hammer, its negation
    // takes the worst of the refined hypotheses.
    let found = register(&good);
    let inverted = register(&worst);
    assert!(found < 0.01, "registered {:.1} mm from the truth", found * 1e3);
    assert!(
        inverted > 0.03,
        "the inverted scorer's registration is {:.1} mm from the truth",
        inverted * 1e3
    );
}

#[test]
fn refiner_and_scorer_files_that_break_the_contract_are_refused_by_name() {
    use p2pt_engine::perception::hypothesis::{PoseCrop, PoseRefiner, PoseScorer};
    use p2pt_engine::perception::torchscript::{TorchScriptRefiner, TorchScriptScorer};
    let dir = tempfile::tempdir().unwrap();
    let crops = vec![
        PoseCrop {
            size: 8,
            observed: vec![0.0; 7 * 64],
            rendered: vec![0.0; 4 * 64],
            centre: Point3::new(0.0, 0.0, 0.5),
        };
        2
    ];
    let five = trace_crops(&dir.path().join("five.pt"), 8, |o, _| {
        o.narrow(1, 0, 5).mean_dim(&[2i64, 3][..], false, tch::Kind::Float)
    });
    let err = TorchScriptRefiner::load(&five)
        .unwrap()
        .refine(&crops)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("five.pt") && err.contains("[2, 5] for 2 hypotheses"),
        "{err}"
    );
    let nan = trace_crops(&dir.path().join("nan.pt"), 8, |o, _| {
        o.narrow(1, 0, 6).mean_dim(&[2i64, 3][..], false, tch::Kind::Float) * f64::NAN
    });
    let err = TorchScriptRefiner::load(&nan)
        .unwrap()
        .refine(&crops)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("nan.pt") && err.contains("hypothesis 0 is not a finite number"),
        "{err}"
    );
    let grid = trace_crops(&dir.path().join("grid.pt"), 8, |o, _| o.narrow(1, 0, 1));
    let err = TorchScriptScorer::load(&grid)
        .unwrap()
        .score(&crops)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("grid.pt") && err.contains("one score per hypothesis"),
        "{err}"
    );
    let err = TorchScriptScorer::load(&dir.path().join("missing.pt"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("missing.pt") && err.contains("no such scorer model"),
        "{err}"
    );
    // A scorer of [N, 1] is the contract too.
    let column = trace_crops(&dir.path().join("column.pt"), 8, |o, _| {
        o.narrow(1, 0, 1).mean_dim(&[2i64, 3][..], false, tch::Kind::Float)
    });
    assert_eq!(
        TorchScriptScorer::load(&column).unwrap().score(&crops).unwrap(),
        vec![0.0, 0.0]
    );
}

#[test]
fn the_pipeline_registers_with_an_exported_refiner_and_scorer() {
    use p2pt_engine::perception::pipeline::TrackModels;
    let dir = tempfile::tempdir().unwrap();
    let library = ToolLibrary::try_builtin().unwrap();
    let (clips, _) = spoon_clip(dir.path(), &library);
    let models = TrackModels {
        refiner: Some(trace_crops(&dir.path().join("refiner.pt"), 32, centre_refiner)),
        scorer: Some(trace_crops(&dir.path().join("scorer.pt"), 32, geometric_score)),
    };
    let mut settings = PipelineConfig::shipped().unwrap();
    settings.track.model_crop_px = 32;
    settings.track.model_refine_iterations = 2;
    let run = |track_models: TrackModels, rgb_only: bool, out: &str| {
        let options = RunOptions {
            track_models,
            rgb_only,
            ..RunOptions::default()
        };
        run_pipeline(&clips, &options, &settings, &library, &dir.path().join(out)).unwrap()
    };
    let with = run(models.clone(), false, "models");
    assert_eq!(with.processed.len(), 1, "{:?}", with.failed);
    let auc = with.processed[0].errors.as_ref().unwrap().errors.auc_add_s;
    let without = run(TrackModels::default(), false, "builtin");
    let builtin_auc = without.processed[0].errors.as_ref().unwrap().errors.auc_add_s;
    eprintln!("ADD-S AUC {auc:.3} with the exported refiner and scorer, {builtin_auc:.3} without");
    assert!(auc > 0.3, "ADD-S AUC {auc:.3} with the exported refiner and scorer");
    // The models are run: a refiner that breaks the contract fails the clip, naming its file.
    let five = TrackModels {
        refiner: Some(trace_crops(&dir.path().join("five.pt"), 32, |o, _| {
            o.narrow(1, 0, 5).mean_dim(&[2i64, 3][..], false, tch::Kind::Float)
        })),
        scorer: None,
    };
    let broken = run(five, false, "broken");
    assert!(broken.processed.is_empty());
    assert!(broken.failed[0].error.contains("five.pt"), "{}", broken.failed[0].error);
    // Without depth they cannot run: the clip fails, naming itself, and nothing is tracked.
    let rgb = run(models, true, "rgb");
    assert!(rgb.processed.is_empty());
    let failure = &rgb.failed[0];
    assert!(failure.error.contains("depth tracker"), "{}", failure.error);
}
