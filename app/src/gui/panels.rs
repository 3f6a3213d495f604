//! The app's panels: menu and status bars, the dataset browser, camera panels with overlays,
//! the timeline and plots, verification, the runner (collect, evaluate, watch live) and jobs.

use std::collections::HashMap;
use std::path::PathBuf;

use egui::{Color32, Pos2, Rect, Vec2};
use egui_plot::{Line, Plot, PlotPoints, VLine};
use p2pt_engine::episode::Verification;

use super::jobs::{self, Job};
use super::{PlotTab, Workstation, percentiles};

/// Camera pictures and masks uploaded to egui, per camera: (record index, texture).
#[derive(Default)]
pub struct Textures {
    /// Pictures.
    pub images: HashMap<String, (usize, egui::TextureHandle)>,
    /// Masks.
    pub masks: HashMap<String, (usize, egui::TextureHandle)>,
}

pub(super) fn srgb(rgb: [u8; 3], alpha: f32) -> Color32 {
    Color32::from_rgba_unmultiplied(rgb[0], rgb[1], rgb[2], (alpha * 255.0) as u8)
}

pub(super) fn status_label(v: Verification) -> &'static str {
    match v {
        Verification::NeedsReview => "needs review",
        Verification::Accepted => "accepted",
        Verification::Rejected => "rejected",
    }
}

pub(super) fn status_colour(v: Verification) -> Color32 {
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
        if self.teleop_input(ctx) || ctx.egui_wants_keyboard_input() {
            return;
        }
        let (duration, fps) = self.span().unwrap_or((0.0, 30.0));
        let frame_dt = 1.0 / fps;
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
                        "Space play/pause · Left/Right frame step · Home/End · [ ] speed · L loop\n\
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
        let (duration, fps) = self.span().unwrap_or((0.0, 30.0));
        egui::Panel::bottom("timeline").show(ui, |ui| {
            ui.horizontal(|ui| {
                let live = self.live.as_ref().is_some_and(|l| !l.ended);
                let hint = if live {
                    "Space: pause holds the view on a step while the rollout goes on; play follows it again"
                } else {
                    "Space"
                };
                if ui
                    .button(if self.playing { "Pause" } else { "Play" })
                    .on_hover_text(hint)
                    .clicked()
                {
                    self.playing = !self.playing;
                }
                if ui.button("|<").on_hover_text("Home").clicked() {
                    self.time = 0.0;
                }
                if ui.button("<").on_hover_text("previous frame (Left arrow)").clicked() {
                    self.time = (self.time - 1.0 / fps).max(0.0);
                }
                if ui.button(">").on_hover_text("next frame (Right arrow)").clicked() {
                    self.time = (self.time + 1.0 / fps).min(duration);
                }
                ui.spacing_mut().slider_width = (ui.available_width() - 330.0).max(100.0);
                ui.add_enabled(
                    !live || !self.playing,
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
                    ui.selectable_value(&mut self.plot_tab, PlotTab::Prediction, "Prediction")
                        .on_hover_text("error of the world model's predicted poses at the playhead, per step ahead");
                    ui.selectable_value(&mut self.plot_tab, PlotTab::Training, "Training")
                        .on_hover_text("the world model's training curves");
                    ui.selectable_value(&mut self.plot_tab, PlotTab::Plans, "Plans")
                        .on_hover_text("a trained policy's plan times and missed deadlines, live");
                });
                let time = self.time;
                let tab = self.plot_tab;
                if tab == PlotTab::Plans {
                    self.plans_plot_ui(ui);
                    return;
                }
                if tab == PlotTab::Training {
                    let scalars = self.training.lock().map(|s| s.clone()).unwrap_or_default();
                    if scalars.is_empty() {
                        ui.label("no training yet: train a world model in the runner");
                        return;
                    }
                    let series = |f: &dyn Fn(&p2pt_engine::model::train::Scalars) -> Option<f64>| -> Vec<[f64; 2]> {
                        scalars
                            .iter()
                            .filter_map(|s| f(s).map(|v| [s.step as f64, v.max(1e-12).log10()]))
                            .collect()
                    };
                    Plot::new("training")
                        .legend(egui_plot::Legend::default())
                        .allow_scroll(false)
                        .x_axis_label("step")
                        .y_axis_label("log10 loss")
                        .show(ui, |plot| {
                            plot.line(Line::new("loss", PlotPoints::from(series(&|s| Some(s.loss)))));
                            plot.line(Line::new("pose loss", PlotPoints::from(series(&|s| Some(s.pose_loss)))));
                            plot.line(Line::new(
                                "frame loss",
                                PlotPoints::from(series(&|s| Some(s.frame_loss))),
                            ));
                            plot.line(Line::new(
                                "validation pose loss",
                                PlotPoints::from(series(&|s| s.val_pose_loss)),
                            ));
                        });
                    return;
                }
                let dt = self.prediction_dt;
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
                    PlotTab::Prediction => {
                        let Some(horizon) = playback.predicted_at(time) else {
                            ui.label(
                                "no predicted poses here: Predict future poses in the runner's World model section",
                            );
                            return;
                        };
                        // Scored against the ground truth when the episode has it, else the tracked poses.
                        let has_truth = !playback.tool_ground_truth.is_empty();
                        let target = |t: f64| {
                            if has_truth {
                                playback.ground_truth_world_from_tool(t)
                            } else {
                                playback.world_from_tool(t).map(|(p, _)| p)
                            }
                        };
                        let now = playback.world_from_tool(time).map(|(p, _)| p);
                        let mut model = Vec::new();
                        let mut constant = Vec::new();
                        for (k, pose) in horizon.iter().enumerate() {
                            let ahead = (k + 1) as f64 * dt;
                            if let Some(t) = target(time + ahead) {
                                model.push([ahead, pose.translation_distance(&t) * 100.0]);
                                if let Some(n) = now {
                                    constant.push([ahead, n.translation_distance(&t) * 100.0]);
                                }
                            }
                        }
                        let against = if has_truth { "ground truth" } else { "tracked poses" };
                        lines.push((format!("world model: error (cm) vs {against}, s ahead"), model, None));
                        lines.push((
                            "constant pose (cm)".into(),
                            constant,
                            Some(Color32::from_rgb(150, 150, 150)),
                        ));
                    }
                    PlotTab::Training | PlotTab::Plans => {}
                }
                if lines.is_empty() {
                    ui.label("nothing recorded for this plot");
                    return;
                }
                let per_step = tab == PlotTab::Prediction;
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
                        if !per_step {
                            plot.vline(VLine::new("now", time).color(Color32::WHITE));
                        }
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
                    // A connected teleop session is the operator's focus: its panel comes first.
                    let teleop_first = self.teleop.as_ref().is_some_and(|t| t.ended.is_none());
                    if teleop_first {
                        self.teleop_ui(ui);
                        ui.separator();
                    }
                    self.episode_info_ui(ui);
                    ui.separator();
                    self.verification_ui(ui);
                    ui.separator();
                    self.runner_ui(ui);
                    ui.separator();
                    if !teleop_first {
                        self.teleop_ui(ui);
                        ui.separator();
                    }
                    self.jobs_ui(ui);
                });
            });
    }

    pub(super) fn episode_info_ui(&mut self, ui: &mut egui::Ui) {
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
            self.live_plans_ui(ui);
        }
    }

    /// Writes the episode (or dataset) on screen as `.rrd` next to it; with `open`, then
    /// starts Rerun's viewer on it.
    pub(super) fn save_rrd(&mut self, ctx: &egui::Context, open: bool) {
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
     rerun-cli --version 0.36.3`), then try again; File > Save as .rrd works without it";

use crate::cli::find_on_path;
