//! The app's panels: menu and status bars, the dataset browser, camera panels with overlays,
//! the timeline and plots, verification, the runner (collect, evaluate, watch live) and jobs.

use std::collections::HashMap;
use std::path::PathBuf;

use egui::{Color32, Pos2, Rect, Stroke, Vec2};
use egui_plot::{Line, Plot, PlotPoints, VLine};
use nalgebra::Point3;
use p2pt_engine::episode::dataset::set_verification;
use p2pt_engine::episode::{Source, Verification};
use p2pt_engine::sim::TaskKind;
use p2pt_engine::sim::collect::{CollectConfig, RecordOptions};
use p2pt_engine::sim::eval::{EvalConfig, RolloutOptions};
use p2pt_engine::sim::policy::PolicySpec;
use p2pt_engine::sim::world::default_cameras;
use p2pt_engine::sim::{SimConfig, Thresholds};
use p2pt_viewer::scene::{PinholeIntrinsics, View};

use super::jobs::{self, Job, LiveRollout};
use super::{PlotTab, Workstation, percentiles};
use crate::scene3d::colours;

/// Camera pictures and masks uploaded to egui, per camera: (record index, texture).
#[derive(Default)]
pub struct Textures {
    images: HashMap<String, (usize, egui::TextureHandle)>,
    masks: HashMap<String, (usize, egui::TextureHandle)>,
}

/// Dataset browser filters and sort.
#[derive(Debug, Clone, Default)]
pub struct BrowserFilter {
    /// Task ("" = all).
    pub task: String,
    /// Tool category ("" = all).
    pub tool: String,
    /// Source (None = all).
    pub source: Option<Source>,
    /// Status (None = all).
    pub status: Option<Verification>,
    /// Substring of the file name.
    pub text: String,
    /// Sort column and descending.
    pub sort: (usize, bool),
}

fn srgb(rgb: [u8; 3], alpha: f32) -> Color32 {
    Color32::from_rgba_unmultiplied(rgb[0], rgb[1], rgb[2], (alpha * 255.0) as u8)
}

fn status_label(v: Verification) -> &'static str {
    match v {
        Verification::NeedsReview => "needs review",
        Verification::Accepted => "accepted",
        Verification::Rejected => "rejected",
    }
}

fn status_colour(v: Verification) -> Color32 {
    match v {
        Verification::NeedsReview => Color32::from_rgb(230, 190, 80),
        Verification::Accepted => Color32::from_rgb(110, 200, 120),
        Verification::Rejected => Color32::from_rgb(230, 100, 90),
    }
}

impl Workstation {
    /// Keyboard shortcuts (ignored while a text field has focus) and dropped files.
    pub(super) fn handle_input(&mut self, ctx: &egui::Context) {
        let dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_owned())
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        });
        for path in dropped {
            self.open(ctx, &path);
        }
        if ctx.egui_wants_keyboard_input() {
            return;
        }
        let frame_dt = self.shown().map(|(p, _)| 1.0 / p.fps()).unwrap_or(1.0 / 30.0);
        let duration = self.shown().map(|(p, _)| p.duration).unwrap_or(0.0);
        use egui::Key;
        let pressed = |key| ctx.input(|i| i.key_pressed(key));
        if pressed(Key::Space) {
            self.playing = !self.playing;
        }
        if pressed(Key::ArrowRight) {
            self.playing = false;
            self.time = (self.time + frame_dt).min(duration);
        }
        if pressed(Key::ArrowLeft) {
            self.playing = false;
            self.time = (self.time - frame_dt).max(0.0);
        }
        if pressed(Key::Home) {
            self.time = 0.0;
        }
        if pressed(Key::End) {
            self.time = duration;
        }
        if pressed(Key::CloseBracket) {
            self.settings.speed = (self.settings.speed * 2.0).min(8.0);
        }
        if pressed(Key::OpenBracket) {
            self.settings.speed = (self.settings.speed / 2.0).max(0.125);
        }
        if pressed(Key::L) {
            self.settings.looping = !self.settings.looping;
        }
        if pressed(Key::F12) {
            self.settings.debug_overlay = !self.settings.debug_overlay;
        }
        if pressed(Key::A) {
            self.verify(Verification::Accepted);
        }
        if pressed(Key::R) {
            self.verify(Verification::Rejected);
        }
        if pressed(Key::N) {
            self.verify(Verification::NeedsReview);
        }
        if pressed(Key::U) {
            self.next_unreviewed(ctx);
        }
    }

    pub(super) fn menu_bar_ui(&mut self, ui: &mut egui::Ui) {
        egui::Panel::top("menu").show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.menu_button("File", |ui| {
                    ui.label("Open a file or folder:");
                    ui.horizontal(|ui| {
                        ui.text_edit_singleline(&mut self.open_text);
                        if ui.button("Open").clicked() {
                            let path = PathBuf::from(self.open_text.trim());
                            let ctx = ui.ctx().clone();
                            self.open(&ctx, &path);
                            ui.close();
                        }
                    });
                    ui.separator();
                    ui.label("Recent");
                    let recent = self.settings.recent.clone();
                    for path in recent {
                        if ui.button(path.display().to_string()).clicked() {
                            let ctx = ui.ctx().clone();
                            self.open(&ctx, &path);
                            ui.close();
                        }
                    }
                    ui.separator();
                    if ui.button("Save as .rrd").clicked() {
                        self.save_rrd(ui.ctx(), false);
                        ui.close();
                    }
                    if ui.button("Open in Rerun").clicked() {
                        self.save_rrd(ui.ctx(), true);
                        ui.close();
                    }
                });
                ui.menu_button("View", |ui| {
                    let l = &mut self.settings.layers;
                    ui.checkbox(&mut l.robot, "Robot");
                    ui.checkbox(&mut l.tool, "Tool");
                    ui.checkbox(&mut l.trajectory, "Tool trajectory");
                    ui.checkbox(&mut l.predicted, "Predicted poses");
                    ui.checkbox(&mut l.chunk, "Action chunk (path + ghosts)");
                    ui.checkbox(&mut l.cameras, "Camera frustums + pictures");
                    ui.checkbox(&mut l.points, "Point clouds from depth");
                    ui.checkbox(&mut l.props, "Table and props");
                    ui.checkbox(&mut l.grid, "Grid");
                    ui.separator();
                    ui.checkbox(&mut self.settings.overlay_silhouette, "Camera overlay: tool silhouette");
                    ui.checkbox(&mut self.settings.overlay_mask, "Camera overlay: segmentation mask");
                    ui.checkbox(&mut self.settings.overlay_predicted, "Camera overlay: predicted poses");
                    ui.checkbox(&mut self.settings.debug_overlay, "Frame-time overlay (F12)");
                });
                ui.menu_button("Help", |ui| {
                    ui.label(
                        "Space play/pause · ←/→ frame step · Home/End · [ ] speed · L loop\n\
                         A accept · R reject · N needs review · U next unreviewed · F12 frame times\n\
                         3D: left drag orbit · right/middle drag pan · wheel zoom · double click reset\n\
                         Drop an .mcap or a folder on the window to open it.",
                    );
                });
            });
        });
    }

    pub(super) fn status_bar_ui(&mut self, ui: &mut egui::Ui) {
        egui::Panel::bottom("status").show(ui, |ui| {
            ui.horizontal(|ui| {
                if let Some((text, error)) = self.messages.back() {
                    let colour = if *error { Color32::LIGHT_RED } else { Color32::GRAY };
                    ui.colored_label(colour, text);
                } else {
                    ui.label("ready");
                }
            });
        });
    }

    /// Timeline (always) and the plots above it.
    pub(super) fn timeline_and_plots_ui(&mut self, ui: &mut egui::Ui) {
        let (duration, fps) = self.shown().map(|(p, _)| (p.duration, p.fps())).unwrap_or((0.0, 30.0));
        egui::Panel::bottom("timeline").show(ui, |ui| {
            ui.horizontal(|ui| {
                let live = self.live.as_ref().is_some_and(|l| !l.ended);
                if ui
                    .button(if self.playing { "Pause" } else { "Play" })
                    .on_hover_text("Space")
                    .clicked()
                {
                    self.playing = !self.playing;
                }
                if ui.button("|<").on_hover_text("Home").clicked() {
                    self.time = 0.0;
                }
                if ui.button("<").on_hover_text("previous frame (←)").clicked() {
                    self.time = (self.time - 1.0 / fps).max(0.0);
                }
                if ui.button(">").on_hover_text("next frame (→)").clicked() {
                    self.time = (self.time + 1.0 / fps).min(duration);
                }
                ui.spacing_mut().slider_width = (ui.available_width() - 330.0).max(100.0);
                ui.add_enabled(
                    !live,
                    egui::Slider::new(&mut self.time, 0.0..=duration.max(1e-3))
                        .show_value(false)
                        .smart_aim(false),
                );
                ui.label(format!(
                    "{:.2} / {:.2} s · frame {}",
                    self.time,
                    duration,
                    (self.time * fps).round()
                ));
                egui::ComboBox::from_id_salt("speed")
                    .selected_text(format!("{}×", self.settings.speed))
                    .width(60.0)
                    .show_ui(ui, |ui| {
                        for s in [0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0] {
                            ui.selectable_value(&mut self.settings.speed, s, format!("{s}×"));
                        }
                    });
                ui.checkbox(&mut self.settings.looping, "loop");
            });
        });
        egui::Panel::bottom("plots")
            .resizable(true)
            .default_size(200.0)
            .min_size(140.0)
            .show(ui, |ui| {
                ui.horizontal(|ui| {
                    ui.selectable_value(&mut self.plot_tab, PlotTab::Pose, "Tool pose");
                    ui.selectable_value(&mut self.plot_tab, PlotTab::Quality, "QC");
                    ui.selectable_value(&mut self.plot_tab, PlotTab::Joints, "Joints");
                    ui.selectable_value(&mut self.plot_tab, PlotTab::Actions, "Actions");
                });
                let time = self.time;
                let tab = self.plot_tab;
                let Some((playback, _)) = self.shown() else {
                    ui.label("no episode");
                    return;
                };
                let mut lines: Vec<(String, Vec<[f64; 2]>, Option<Color32>)> = Vec::new();
                match tab {
                    PlotTab::Pose => {
                        let poses = playback.tool_poses(f64::INFINITY);
                        let names = ["x (m)", "y (m)", "z (m)", "rx (rad)", "ry (rad)", "rz (rad)"];
                        for (k, name) in names.iter().enumerate() {
                            let points = poses
                                .iter()
                                .map(|(t, p)| {
                                    let v = if k < 3 {
                                        p.translation()[k]
                                    } else {
                                        p.rotation().scaled_axis()[k - 3]
                                    };
                                    [*t, v]
                                })
                                .collect();
                            lines.push((name.to_string(), points, None));
                        }
                    }
                    PlotTab::Quality => {
                        let mut by_name: std::collections::BTreeMap<String, Vec<[f64; 2]>> = Default::default();
                        for (t, values) in &playback.quality.0 {
                            for (name, v) in values {
                                by_name.entry(name.clone()).or_default().push([*t, *v]);
                            }
                        }
                        lines.extend(by_name.into_iter().map(|(n, p)| (n, p, None)));
                    }
                    PlotTab::Joints => {
                        let n = playback.joints.0.first().map(|(_, q)| q.len()).unwrap_or(0);
                        for j in 0..n {
                            let points = playback
                                .joints
                                .0
                                .iter()
                                .filter_map(|(t, q)| q.get(j).map(|v| [*t, *v]))
                                .collect();
                            lines.push((format!("joint {j} (rad)"), points, None));
                        }
                    }
                    PlotTab::Actions => {
                        let n = playback.actions.0.first().map(|(_, a)| a.len()).unwrap_or(0);
                        for j in 0..n {
                            let points = playback
                                .actions
                                .0
                                .iter()
                                .filter_map(|(t, a)| a.get(j).map(|v| [*t, *v]))
                                .collect();
                            let name = if j + 1 == n {
                                "gripper (m)".to_owned()
                            } else {
                                format!("target {j} (rad)")
                            };
                            lines.push((name, points, None));
                        }
                        // Every predicted chunk (faint) and the one in force at the playhead.
                        let current = playback.chunks.index_at(time);
                        for (i, (t0, chunk)) in playback.chunks.0.iter().enumerate() {
                            let (name, colour) = if Some(i) == current {
                                ("current chunk", Color32::from_rgb(190, 140, 255))
                            } else {
                                ("predicted chunks", Color32::from_rgba_unmultiplied(170, 120, 255, 70))
                            };
                            for j in 0..n {
                                let points = chunk
                                    .actions
                                    .iter()
                                    .enumerate()
                                    .filter_map(|(k, a)| a.get(j).map(|v| [t0 + k as f64 * chunk.dt, *v]))
                                    .collect();
                                lines.push((name.to_owned(), points, Some(colour)));
                            }
                        }
                    }
                }
                if lines.is_empty() {
                    ui.label("nothing recorded for this plot");
                    return;
                }
                Plot::new(("plot", tab as u8))
                    .legend(egui_plot::Legend::default())
                    .allow_scroll(false)
                    .show(ui, |plot| {
                        for (name, points, colour) in lines {
                            let mut line = Line::new(name, PlotPoints::from(points));
                            if let Some(c) = colour {
                                line = line.color(c).style(egui_plot::LineStyle::dashed_loose());
                            }
                            plot.line(line);
                        }
                        plot.vline(VLine::new("now", time).color(Color32::WHITE));
                    });
            });
    }

    pub(super) fn side_panels_ui(&mut self, ui: &mut egui::Ui) {
        if self.dataset.is_some() {
            egui::Panel::left("browser")
                .resizable(true)
                .default_size(430.0)
                .show(ui, |ui| {
                    self.browser_ui(ui);
                });
        }
        egui::Panel::right("inspector")
            .resizable(true)
            .default_size(300.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    self.episode_info_ui(ui);
                    ui.separator();
                    self.verification_ui(ui);
                    ui.separator();
                    self.runner_ui(ui);
                    ui.separator();
                    self.jobs_ui(ui);
                });
            });
    }

    fn episode_info_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Episode");
        let Some((p, _)) = self.shown() else {
            ui.label("none open");
            return;
        };
        egui::Grid::new("info").num_columns(2).show(ui, |ui| {
            let rows = [
                ("file", p.path.display().to_string()),
                ("task", p.meta.task.clone()),
                ("tool", p.meta.tool.to_string()),
                ("source", format!("{:?}", p.meta.source).to_lowercase()),
                ("seed", p.meta.seed.map(|s| s.to_string()).unwrap_or_else(|| "—".into())),
                ("duration", format!("{:.2} s at {} Hz", p.duration, p.fps())),
                ("cameras", p.cameras.keys().cloned().collect::<Vec<_>>().join(", ")),
                (
                    "tool pose",
                    if p.tool.is_empty() {
                        "ground truth only".into()
                    } else {
                        "tracked".into()
                    },
                ),
            ];
            for (k, v) in rows {
                ui.label(k);
                ui.label(v);
                ui.end_row();
            }
        });
        ui.label(egui::RichText::new(&p.meta.instruction).italics());
        if let Some(live) = &self.live {
            ui.separator();
            ui.label(egui::RichText::new("Live rollout").strong());
            if let Some(status) = &live.status {
                let colour = if status.success {
                    Color32::LIGHT_GREEN
                } else if status.failed {
                    Color32::LIGHT_RED
                } else {
                    Color32::GRAY
                };
                ui.colored_label(colour, &status.message);
                for (name, v) in &status.values {
                    ui.label(format!("{name}: {v:.3}"));
                }
            }
        }
    }

    /// The file and folder of the episode on screen (not for live rollouts).
    fn episode_file(&self) -> Option<(PathBuf, String)> {
        if self.live.is_some() {
            return None;
        }
        let path = &self.episode.as_ref()?.playback.path;
        let file = path.file_name()?.to_string_lossy().into_owned();
        let root = path.parent().map(|p| p.to_owned()).unwrap_or_default();
        Some((root, file))
    }

    fn current_status(&self) -> Option<Verification> {
        let (root, file) = self.episode_file()?;
        if let Some(e) = self.dataset_entry(&root.join(&file)) {
            return Some(e.verification);
        }
        let sidecar = p2pt_engine::episode::dataset::read_sidecar(&root).ok()?;
        Some(
            sidecar
                .get(&file)
                .map(|e| e.status)
                .unwrap_or(self.episode.as_ref()?.playback.meta.verification),
        )
    }

    /// Sets the verification of the episode on screen (the dataset's sidecar).
    fn verify(&mut self, status: Verification) {
        let Some((root, file)) = self.episode_file() else {
            return;
        };
        match set_verification(&root, &file, status, &self.note_text) {
            Ok(()) => {
                if let Some(d) = &mut self.dataset
                    && super::same_folder(&root, &d.dataset.root)
                    && let Some(e) = d.dataset.entries.iter_mut().find(|e| e.file == file)
                {
                    e.verification = status;
                    e.note = self.note_text.clone();
                }
                self.say(format!("{file}: {}", status_label(status)), false);
            }
            Err(e) => self.say(format!("{file}: {e}"), true),
        }
    }

    /// Opens the next episode of the dataset (in the browser's order) that needs review.
    fn next_unreviewed(&mut self, ctx: &egui::Context) {
        let Some(d) = &self.dataset else {
            self.say("open a dataset folder to step through its unreviewed clips", true);
            return;
        };
        let order = self.browser_rows();
        let current = self.episode_file().map(|(_, f)| f);
        let start = current
            .as_ref()
            .and_then(|c| order.iter().position(|i| &d.dataset.entries[*i].file == c))
            .map(|p| p + 1)
            .unwrap_or(0);
        let next = (0..order.len()).map(|k| order[(start + k) % order.len()]).find(|&i| {
            d.dataset.entries[i].verification == Verification::NeedsReview
                && Some(&d.dataset.entries[i].file) != current.as_ref()
        });
        match next {
            Some(i) => {
                let path = d.dataset.root.join(&d.dataset.entries[i].file);
                self.open(ctx, &path);
            }
            None => self.say("every clip is reviewed", false),
        }
    }

    fn verification_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Verification");
        match self.current_status() {
            Some(status) => {
                ui.horizontal(|ui| {
                    ui.label("status:");
                    ui.colored_label(status_colour(status), status_label(status));
                });
                ui.horizontal(|ui| {
                    ui.label("note");
                    ui.text_edit_singleline(&mut self.note_text);
                });
                ui.horizontal(|ui| {
                    if ui.button("Accept (A)").clicked() {
                        self.verify(Verification::Accepted);
                    }
                    if ui.button("Reject (R)").clicked() {
                        self.verify(Verification::Rejected);
                    }
                    if ui.button("Review (N)").clicked() {
                        self.verify(Verification::NeedsReview);
                    }
                });
                if ui.button("Next unreviewed (U)").clicked() {
                    let ctx = ui.ctx().clone();
                    self.next_unreviewed(&ctx);
                }
            }
            None => {
                ui.label("open an episode file to verify it");
            }
        }
        if let Some(d) = &self.dataset {
            let stats = d.dataset.stats();
            ui.label(egui::RichText::new("Discarded per category").strong());
            egui::Grid::new("discard").striped(true).num_columns(4).show(ui, |ui| {
                ui.label("category");
                ui.label("rejected");
                ui.label("reviewed");
                ui.label("discard");
                ui.end_row();
                let mut total = (0, 0);
                for (tool, (rejected, reviewed)) in &stats.discard_per_tool {
                    ui.label(tool);
                    ui.label(rejected.to_string());
                    ui.label(reviewed.to_string());
                    ui.label(if *reviewed > 0 {
                        format!("{:.0}%", 100.0 * *rejected as f64 / *reviewed as f64)
                    } else {
                        "—".into()
                    });
                    ui.end_row();
                    total.0 += rejected;
                    total.1 += reviewed;
                }
                ui.label(egui::RichText::new("all").strong());
                ui.label(total.0.to_string());
                ui.label(total.1.to_string());
                ui.label(if total.1 > 0 {
                    format!("{:.0}%", 100.0 * total.0 as f64 / total.1 as f64)
                } else {
                    "—".into()
                });
                ui.end_row();
            });
        }
    }

    fn runner_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Simulator");
        let tasks = TaskKind::ALL;
        let task = tasks[self.runner_task.min(tasks.len() - 1)];
        ui.horizontal(|ui| {
            ui.label("task");
            egui::ComboBox::from_id_salt("runner task")
                .selected_text(task.name())
                .show_ui(ui, |ui| {
                    for (i, t) in tasks.iter().enumerate() {
                        ui.selectable_value(&mut self.runner_task, i, t.name());
                    }
                });
            ui.label("policy");
            ui.text_edit_singleline(&mut self.settings.policy);
        });
        let spec: Result<PolicySpec, String> = self
            .settings
            .policy
            .parse()
            .map_err(|e: p2pt_engine::sim::SimError| e.to_string());
        ui.horizontal(|ui| {
            ui.label("seed");
            ui.add(egui::DragValue::new(&mut self.live_seed));
            match self.live.as_ref().map(|l| l.ended) {
                Some(false) => {
                    if ui.button("Stop").clicked()
                        && let Some(live) = &self.live
                    {
                        // The rollout ends at its next step; what it recorded stays to scrub.
                        live.stop();
                    }
                }
                Some(true) => {
                    if ui.button("Close live").clicked() {
                        self.live = None;
                        self.textures = Textures::default();
                        self.time = 0.0;
                    }
                }
                None => {}
            }
            if self.live.as_ref().is_none_or(|l| l.ended) && ui.button("Watch live").clicked() {
                match &spec {
                    Ok(spec) => {
                        let name = format!("live {} seed {}", task.name(), self.live_seed);
                        let work = LiveRollout::job(
                            task,
                            self.live_seed,
                            spec.clone(),
                            self.settings.speed,
                            ui.ctx().clone(),
                        );
                        self.jobs.push(Job::spawn(ui.ctx(), name, work));
                    }
                    Err(e) => self.say(e.clone(), true),
                }
            }
        });
        ui.horizontal(|ui| {
            ui.label("demos");
            ui.add(egui::DragValue::new(&mut self.settings.collect_episodes).range(1..=1000));
            ui.label("into");
            ui.text_edit_singleline(&mut self.settings.collect_dir);
        });
        if ui.button("Collect expert demos").clicked() {
            let ctx = ui.ctx().clone();
            self.start_collect(&ctx, task);
        }
        ui.horizontal(|ui| {
            ui.label("trials");
            ui.add(egui::DragValue::new(&mut self.settings.eval_trials).range(1..=500));
            if ui.button("Evaluate on all tasks").clicked() {
                match (&spec, Thresholds::shipped()) {
                    (Ok(spec), Ok(thresholds)) => {
                        let config = EvalConfig {
                            tasks: TaskKind::ALL.to_vec(),
                            trials: self.settings.eval_trials,
                            seed: 1,
                            sim: SimConfig {
                                cameras: Vec::new(),
                                ..SimConfig::default()
                            },
                            thresholds,
                            rollout: RolloutOptions::default(),
                            save_trials: 0,
                            save_dir: None,
                        };
                        let name = format!("evaluate {} × {}", self.settings.policy, self.settings.eval_trials);
                        self.jobs
                            .push(Job::spawn(ui.ctx(), name, jobs::evaluate_policy(spec.clone(), config)));
                    }
                    (Err(e), _) => self.say(e.clone(), true),
                    (_, Err(e)) => self.say(e.to_string(), true),
                }
            }
        });
        if let Some(report) = &self.last_report {
            ui.label(egui::RichText::new(report).monospace().size(10.0));
        }
    }

    /// Starts collecting `settings.collect_episodes` expert demonstrations of `task` (seeds from
    /// the runner's seed) into `<collect_dir>/<task>` on a worker thread.
    pub(super) fn start_collect(&mut self, ctx: &egui::Context, task: TaskKind) {
        match Thresholds::shipped() {
            Ok(thresholds) => {
                let config = CollectConfig {
                    task,
                    episodes: self.settings.collect_episodes,
                    seed: self.live_seed,
                    sim: SimConfig {
                        cameras: default_cameras(320, 240),
                        ..SimConfig::default()
                    },
                    thresholds,
                    record: RecordOptions::default(),
                    keep_failures: false,
                };
                let dir = PathBuf::from(&self.settings.collect_dir).join(task.name());
                let name = format!("collect {} × {}", self.settings.collect_episodes, task.name());
                self.jobs.push(Job::spawn(ctx, name, jobs::collect_demos(config, dir)));
            }
            Err(e) => self.say(e.to_string(), true),
        }
    }

    fn jobs_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Jobs");
        if self.jobs.is_empty() {
            ui.label("none running");
        }
        for job in &self.jobs {
            let (stage, fraction) = job.progress.fraction();
            ui.label(format!(
                "{} — {stage} ({:.0} s)",
                job.name,
                job.started.elapsed().as_secs_f64()
            ));
            ui.horizontal(|ui| {
                match fraction {
                    Some(f) => ui.add(egui::ProgressBar::new(f).show_percentage().desired_width(180.0)),
                    None => ui.spinner(),
                };
                if ui.button("Cancel").clicked() {
                    job.progress.cancel();
                }
            });
        }
    }

    /// Writes the episode (or dataset) on screen as `.rrd` next to it; with `open`, then
    /// starts Rerun's viewer on it.
    fn save_rrd(&mut self, ctx: &egui::Context, open: bool) {
        let input = match (&self.episode, &self.dataset) {
            (Some(e), _) if self.live.is_none() => e.playback.path.clone(),
            (_, Some(d)) => d.dataset.root.clone(),
            _ => {
                self.say("open an episode or a folder first", true);
                return;
            }
        };
        if open && find_on_path("rerun").is_none() {
            self.say(RERUN_MISSING, true);
            return;
        }
        let output = jobs::rrd_path_for(&input);
        self.jobs.push(Job::spawn(
            ctx,
            format!("save {}", output.display()),
            jobs::save_rrd(input, output, open),
        ));
    }

    /// Starts Rerun's viewer on `rrd` (the child is reaped on a thread of its own).
    pub(super) fn open_in_rerun(&mut self, rrd: &std::path::Path) {
        let Some(rerun) = find_on_path("rerun") else {
            self.say(RERUN_MISSING, true);
            return;
        };
        match std::process::Command::new(rerun).arg(rrd).spawn() {
            Ok(mut child) => {
                std::thread::spawn(move || child.wait());
                self.say(format!("opened {} in Rerun", rrd.display()), false);
            }
            Err(e) => self.say(format!("starting rerun: {e}"), true),
        }
    }

    /// The browser's rows (indices into the dataset's entries) after filter and sort.
    fn browser_rows(&self) -> Vec<usize> {
        let Some(d) = &self.dataset else {
            return Vec::new();
        };
        let f = &self.browser_filter;
        let mut rows: Vec<usize> = d
            .dataset
            .entries
            .iter()
            .enumerate()
            .filter(|(_, e)| {
                (f.task.is_empty() || e.info.meta.task == f.task)
                    && (f.tool.is_empty() || e.info.meta.tool.to_string() == f.tool)
                    && f.source.is_none_or(|s| e.info.meta.source == s)
                    && f.status.is_none_or(|s| e.verification == s)
                    && (f.text.is_empty() || e.file.contains(&f.text))
            })
            .map(|(i, _)| i)
            .collect();
        let key = |i: &usize| {
            let e = &d.dataset.entries[*i];
            match f.sort.0 {
                1 => e.info.meta.task.clone(),
                2 => e.info.meta.tool.to_string(),
                3 => format!("{:?}", e.info.meta.source),
                4 => format!("{:012.3}", e.info.duration),
                5 => format!("{:?}", d.qc.get(&e.file)),
                6 => status_label(e.verification).to_owned(),
                _ => e.file.clone(),
            }
        };
        rows.sort_by_key(|i| key(i));
        if f.sort.1 {
            rows.reverse();
        }
        rows
    }

    fn browser_ui(&mut self, ui: &mut egui::Ui) {
        let Some(d) = &self.dataset else {
            return;
        };
        ui.heading(format!("Dataset · {}", d.dataset.root.display()));
        let tasks: std::collections::BTreeSet<String> =
            d.dataset.entries.iter().map(|e| e.info.meta.task.clone()).collect();
        let tools: std::collections::BTreeSet<String> =
            d.dataset.entries.iter().map(|e| e.info.meta.tool.to_string()).collect();
        let f = &mut self.browser_filter;
        ui.horizontal(|ui| {
            egui::ComboBox::from_id_salt("filter tool")
                .selected_text(if f.tool.is_empty() {
                    "all categories"
                } else {
                    f.tool.as_str()
                })
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut f.tool, String::new(), "all categories");
                    for t in &tools {
                        ui.selectable_value(&mut f.tool, t.clone(), t);
                    }
                });
            egui::ComboBox::from_id_salt("filter task")
                .selected_text(if f.task.is_empty() {
                    "all tasks"
                } else {
                    f.task.as_str()
                })
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut f.task, String::new(), "all tasks");
                    for t in &tasks {
                        ui.selectable_value(&mut f.task, t.clone(), t);
                    }
                });
            egui::ComboBox::from_id_salt("filter source")
                .selected_text(
                    f.source
                        .map(|s| format!("{s:?}").to_lowercase())
                        .unwrap_or_else(|| "all sources".into()),
                )
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut f.source, None, "all sources");
                    for s in [Source::Human, Source::Robot, Source::Rollout] {
                        ui.selectable_value(&mut f.source, Some(s), format!("{s:?}").to_lowercase());
                    }
                });
            egui::ComboBox::from_id_salt("filter status")
                .selected_text(f.status.map(status_label).unwrap_or("any status"))
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut f.status, None, "any status");
                    for s in [
                        Verification::NeedsReview,
                        Verification::Accepted,
                        Verification::Rejected,
                    ] {
                        ui.selectable_value(&mut f.status, Some(s), status_label(s));
                    }
                });
        });
        ui.horizontal(|ui| {
            ui.label("name contains");
            ui.text_edit_singleline(&mut f.text);
        });
        let rows = self.browser_rows();
        let Some(d) = &self.dataset else {
            return;
        };
        let current = self.episode_file().map(|(_, f)| f);
        let headers = ["file", "task", "tool", "source", "s", "QC", "status"];
        let mut clicked_header = None;
        let mut open = None;
        egui_extras::TableBuilder::new(ui)
            .striped(true)
            .column(egui_extras::Column::initial(150.0).resizable(true))
            .columns(egui_extras::Column::auto(), 6)
            .header(20.0, |mut header| {
                for (k, name) in headers.iter().enumerate() {
                    header.col(|ui| {
                        let arrow = if self.browser_filter.sort.0 == k {
                            if self.browser_filter.sort.1 { " v" } else { " ^" }
                        } else {
                            ""
                        };
                        if ui.button(format!("{name}{arrow}")).clicked() {
                            clicked_header = Some(k);
                        }
                    });
                }
            })
            .body(|body| {
                body.rows(18.0, rows.len(), |mut row| {
                    let e = &d.dataset.entries[rows[row.index()]];
                    row.set_selected(current.as_ref() == Some(&e.file));
                    row.col(|ui| {
                        if ui.link(&e.file).clicked() {
                            open = Some(d.dataset.root.join(&e.file));
                        }
                    });
                    row.col(|ui| {
                        ui.label(&e.info.meta.task);
                    });
                    row.col(|ui| {
                        ui.label(e.info.meta.tool.to_string());
                    });
                    row.col(|ui| {
                        ui.label(format!("{:?}", e.info.meta.source).to_lowercase());
                    });
                    row.col(|ui| {
                        ui.label(format!("{:.1}", e.info.duration));
                    });
                    row.col(|ui| {
                        let flag = d.qc.get(&e.file).copied().unwrap_or(jobs::QcFlag::None);
                        let colour = match flag {
                            jobs::QcFlag::Fail => Color32::LIGHT_RED,
                            jobs::QcFlag::Pass => Color32::LIGHT_GREEN,
                            jobs::QcFlag::None => Color32::GRAY,
                        };
                        ui.colored_label(colour, flag.label());
                    });
                    row.col(|ui| {
                        ui.colored_label(status_colour(e.verification), status_label(e.verification));
                    });
                });
            });
        if let Some(k) = clicked_header {
            let sort = &mut self.browser_filter.sort;
            *sort = if sort.0 == k { (k, !sort.1) } else { (k, false) };
        }
        if let Some(path) = open {
            let ctx = ui.ctx().clone();
            self.open(&ctx, &path);
        }
    }

    /// The central area: the 3D view on the left, the camera panels stacked on the right.
    pub(super) fn central_ui(&mut self, ui: &mut egui::Ui) {
        egui::CentralPanel::default().show(ui, |ui| {
            let rect = ui.available_rect_before_wrap();
            let cameras: Vec<String> = self
                .shown()
                .map(|(p, _)| p.cameras.keys().cloned().collect())
                .unwrap_or_default();
            let split = if cameras.is_empty() {
                rect.width()
            } else {
                (rect.width() * 0.6).round()
            };
            let view_rect = Rect::from_min_size(rect.min, Vec2::new(split - 4.0, rect.height()));
            self.view3d_ui(ui, view_rect);
            if cameras.is_empty() {
                return;
            }
            let column = Rect::from_min_max(Pos2::new(rect.min.x + split, rect.min.y), rect.max);
            let h = column.height() / cameras.len() as f32;
            for (k, camera) in cameras.iter().enumerate() {
                let cell = Rect::from_min_size(
                    Pos2::new(column.min.x, column.min.y + k as f32 * h),
                    Vec2::new(column.width(), h - 4.0),
                );
                self.camera_ui(ui, camera, cell);
            }
        });
    }

    /// One camera: its picture at the playhead with the overlays.
    fn camera_ui(&mut self, ui: &mut egui::Ui, camera: &str, cell: Rect) {
        let time = self.time;
        let settings = self.settings.clone();
        let painter = ui.painter_at(cell);
        painter.rect_filled(cell, 0.0, Color32::from_gray(20));
        let textures = &mut self.textures;
        let Some((playback, builder)) = (match (&mut self.live, &mut self.episode) {
            (Some(live), _) => Some((&live.playback, &mut live.builder)),
            (None, Some(e)) => Some((&e.playback, &mut e.builder)),
            _ => None,
        }) else {
            return;
        };
        let Some(track) = playback.cameras.get(camera) else {
            return;
        };
        let Some(k) = track.intrinsics.at(time).cloned() else {
            painter.text(
                cell.center(),
                egui::Align2::CENTER_CENTER,
                format!("{camera}: no calibration"),
                egui::FontId::proportional(13.0),
                Color32::GRAY,
            );
            return;
        };
        // The picture, fitted into the cell.
        let aspect = k.width as f32 / k.height.max(1) as f32;
        let (w, h) = if cell.width() / cell.height() > aspect {
            (cell.height() * aspect, cell.height())
        } else {
            (cell.width(), cell.width() / aspect)
        };
        let image_rect = Rect::from_center_size(cell.center(), Vec2::new(w, h));
        if let Some(index) = track.images.index_at(time) {
            let stale = textures.images.get(camera).is_none_or(|(i, _)| *i != index);
            if stale && let Some(picture) = builder.picture(playback, camera, time) {
                let colour = egui::ColorImage::from_rgba_unmultiplied(
                    [picture.width() as usize, picture.height() as usize],
                    picture.as_raw(),
                );
                match textures.images.get_mut(camera) {
                    Some((i, handle)) => {
                        handle.set(colour, egui::TextureOptions::LINEAR);
                        *i = index;
                    }
                    None => {
                        let handle =
                            ui.ctx()
                                .load_texture(format!("camera {camera}"), colour, egui::TextureOptions::LINEAR);
                        textures.images.insert(camera.to_owned(), (index, handle));
                    }
                }
            }
        }
        if let Some((_, handle)) = textures.images.get(camera) {
            painter.image(
                handle.id(),
                image_rect,
                Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                Color32::WHITE,
            );
        }
        // The segmentation mask, tinted.
        if settings.overlay_mask
            && let Some(index) = track.masks.index_at(time)
        {
            let stale = textures.masks.get(camera).is_none_or(|(i, _)| *i != index);
            if stale && let Some((_, png)) = track.masks.0.get(index) {
                match image::load_from_memory(png) {
                    Ok(mask) => {
                        let mask = mask.to_luma8();
                        let pixels: Vec<Color32> = mask
                            .pixels()
                            .map(|p| {
                                if p[0] > 0 {
                                    Color32::from_rgba_unmultiplied(60, 255, 120, 110)
                                } else {
                                    Color32::TRANSPARENT
                                }
                            })
                            .collect();
                        let colour = egui::ColorImage::new([mask.width() as usize, mask.height() as usize], pixels);
                        let handle =
                            ui.ctx()
                                .load_texture(format!("mask {camera}"), colour, egui::TextureOptions::NEAREST);
                        textures.masks.insert(camera.to_owned(), (index, handle));
                    }
                    Err(e) => tracing::warn!("{}: mask of '{camera}': {e}", playback.path.display()),
                }
            }
            if let Some((_, handle)) = textures.masks.get(camera) {
                painter.image(
                    handle.id(),
                    image_rect,
                    Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                    Color32::WHITE,
                );
            }
        }
        // Overlays projected with the camera's own pose and intrinsics.
        let Some(world_from_camera) = playback.world_from_camera(camera, time) else {
            return;
        };
        let view = View::pinhole(
            &world_from_camera.0,
            PinholeIntrinsics {
                fx: k.fx,
                fy: k.fy,
                cx: k.cx,
                cy: k.cy,
            },
            k.width,
            k.height,
        );
        let to_screen = |p: &Point3<f64>| -> Option<Pos2> {
            let [u, v] = view.project(p, k.width, k.height)?;
            Some(Pos2::new(
                image_rect.min.x + (u / k.width as f64) as f32 * image_rect.width(),
                image_rect.min.y + (v / k.height as f64) as f32 * image_rect.height(),
            ))
        };
        if let Some((world_from_tool, _)) = playback.world_from_tool(time) {
            if settings.overlay_silhouette
                && let Some(tool) = builder.tool()
            {
                let mut mesh = egui::Mesh::default();
                let colour = srgb(colours::PATH, 0.35);
                let placed = tool.mesh_at(&world_from_tool);
                let projected: Vec<Option<Pos2>> = placed.vertices.iter().map(to_screen).collect();
                let eye = Point3::from(world_from_camera.translation());
                for (f, t) in placed.triangles.iter().enumerate() {
                    // Front faces only (the mesh is closed and wound outwards), so the silhouette
                    // is one layer thick and evenly tinted.
                    let facing = placed
                        .triangle(f)
                        .map(|[a, b, c]| (b - a).cross(&(c - a)).dot(&(a - eye)) < 0.0)
                        .unwrap_or(false);
                    if !facing {
                        continue;
                    }
                    let corners = t.map(|i| projected.get(i as usize).copied().flatten());
                    if let [Some(a), Some(b), Some(c)] = corners {
                        let base = mesh.vertices.len() as u32;
                        for p in [a, b, c] {
                            mesh.colored_vertex(p, colour);
                        }
                        mesh.add_triangle(base, base + 1, base + 2);
                    }
                }
                painter.add(egui::Shape::mesh(mesh));
            }
            let origin = Point3::from(world_from_tool.translation());
            let r = world_from_tool.rotation();
            let axes = [
                (nalgebra::Vector3::x(), Color32::from_rgb(230, 60, 60)),
                (nalgebra::Vector3::y(), Color32::from_rgb(60, 210, 80)),
                (nalgebra::Vector3::z(), Color32::from_rgb(70, 110, 250)),
            ];
            if let Some(o) = to_screen(&origin) {
                for (axis, colour) in axes {
                    if let Some(tip) = to_screen(&(origin + r * axis * 0.06)) {
                        painter.line_segment([o, tip], Stroke::new(2.0, colour));
                    }
                }
            }
        }
        if settings.overlay_predicted
            && let Some(horizon) = playback.predicted_at(time)
        {
            let points: Vec<Pos2> = horizon
                .iter()
                .filter_map(|p| to_screen(&Point3::from(p.translation())))
                .collect();
            let n = points.len().max(2) as f32;
            for (i, pair) in points.windows(2).enumerate() {
                let alpha = 1.0 - 0.85 * i as f32 / (n - 1.0);
                painter.line_segment([pair[0], pair[1]], Stroke::new(2.5, srgb(colours::PREDICTED, alpha)));
            }
            // Every fourth predicted pose with its axes (3 cm), fading like the line.
            let axes = [
                (nalgebra::Vector3::x(), [230, 60, 60]),
                (nalgebra::Vector3::y(), [60, 210, 80]),
                (nalgebra::Vector3::z(), [70, 110, 250]),
            ];
            for (i, pose) in horizon.iter().enumerate().step_by(4) {
                let alpha = 1.0 - 0.85 * i as f32 / (horizon.len().max(2) - 1) as f32;
                let origin = Point3::from(pose.translation());
                let Some(o) = to_screen(&origin) else {
                    continue;
                };
                for (axis, rgb) in axes {
                    if let Some(tip) = to_screen(&(origin + pose.rotation() * axis * 0.03)) {
                        painter.line_segment([o, tip], Stroke::new(1.5, srgb(rgb, alpha)));
                    }
                }
                painter.circle_filled(o, 2.5, srgb(colours::PREDICTED, alpha));
            }
        }
        // QC values and the camera name.
        let mut lines = vec![camera.to_owned()];
        if let Some(values) = playback.quality.at(time) {
            lines.extend(values.iter().take(6).map(|(n, v)| format!("{n} {v:.3}")));
        }
        painter.text(
            image_rect.left_top() + Vec2::new(6.0, 4.0),
            egui::Align2::LEFT_TOP,
            lines.join("\n"),
            egui::FontId::monospace(11.0),
            Color32::from_rgb(250, 250, 210),
        );
    }

    pub(super) fn debug_overlay_ui(&self, ctx: &egui::Context) {
        let (ui50, ui99) = percentiles(self.stats.ui_ms.iter().copied());
        let (fr50, fr99) = percentiles(self.stats.interval_ms.iter().copied());
        egui::Area::new(egui::Id::unique("p2pt frame times"))
            .anchor(egui::Align2::RIGHT_TOP, Vec2::new(-320.0, 40.0))
            .show(ctx, |ui| {
                egui::Frame::popup(ui.style()).show(ui, |ui| {
                    ui.monospace(format!(
                        "ui work  p50 {ui50:6.2} ms  p99 {ui99:6.2} ms\nframe    p50 {fr50:6.2} ms  p99 {fr99:6.2} ms\n{} frames",
                        self.stats.frames
                    ));
                });
            });
    }
}

/// How to get Rerun's viewer when it is missing.
const RERUN_MISSING: &str = "Rerun's viewer is not installed: `pip install rerun-sdk==0.36.3` (or `cargo install \
     rerun-cli --version 0.36.3`), then try again; File ▸ Save as .rrd works without it";

use crate::cli::find_on_path;
