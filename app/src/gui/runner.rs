//! The simulator runner (collect, evaluate, watch a rollout live) and the jobs list.

use std::path::PathBuf;

use p2pt_engine::sim::TaskKind;
use p2pt_engine::sim::collect::{CollectConfig, RecordOptions};
use p2pt_engine::sim::eval::{EvalConfig, RolloutOptions};
use p2pt_engine::sim::policy::PolicySpec;
use p2pt_engine::sim::world::default_cameras;
use p2pt_engine::sim::{SimConfig, Thresholds};

use super::Workstation;
use super::jobs::{self, Job};
use super::live::LiveRollout;
use super::panels::Textures;

impl Workstation {
    pub(super) fn runner_ui(&mut self, ui: &mut egui::Ui) {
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
            let ended = self.live.as_ref().map(|l| l.ended);
            if ended == Some(false)
                && ui.button("Stop").clicked()
                && let Some(live) = &self.live
            {
                // The rollout ends at its next step; what it recorded stays to scrub.
                live.stop();
            }
            if ended == Some(true) && ui.button("Close live").clicked() {
                self.live = None;
                self.textures = Textures::default();
                self.time = 0.0;
            }
            if self.live.as_ref().is_none_or(|l| l.ended) && ui.button("Watch live").clicked() {
                match &spec {
                    Ok(spec) => self.watch_live(ui.ctx(), task, spec.clone()),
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
                                // A trained policy sees its cameras (as in `p2pt eval`).
                                cameras: if matches!(spec, PolicySpec::Learned(_)) {
                                    default_cameras(super::live::POLICY_CAMERA.0, super::live::POLICY_CAMERA.1)
                                } else {
                                    Vec::new()
                                },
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
        ui.separator();
        ui.heading("Pixels to poses");
        match self.dataset.as_ref().map(|d| d.dataset.root.clone()) {
            Some(root) => {
                let name = root
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let out = root.with_file_name(format!("{name}_tracked"));
                ui.label(format!("track the clips of {name} into {}", out.display()));
                if ui
                    .button("Track clips")
                    .on_hover_text("segment, track and check every clip; a rerun skips the finished ones")
                    .clicked()
                {
                    let job = Job::spawn(ui.ctx(), format!("track {name}"), jobs::track_clips(root, out));
                    self.jobs.push(job);
                }
            }
            None => {
                ui.label("open a folder of clips to track them");
            }
        }
        if let Some(report) = &self.last_report {
            ui.label(egui::RichText::new(report).monospace().size(10.0));
        }
        if let Some(table) = &self.success_table {
            let title = table.title.clone();
            ui.toggle_value(&mut self.show_success_table, "Success table")
                .on_hover_text(title);
        }
        ui.separator();
        self.world_model_ui(ui);
    }

    /// Stage 1: train the tiny world model on the open folder of tracked clips (live curves in
    /// the Training plot; Cancel stops it with its checkpoint saved, Train again resumes), and
    /// predict the open episode's future tool poses with it (drawn in the 3D view and camera
    /// panels, their error per step in the Prediction plot).
    fn world_model_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("World model");
        ui.horizontal(|ui| {
            ui.label("run folder");
            ui.text_edit_singleline(&mut self.settings.world_model_run);
        });
        let run = PathBuf::from(&self.settings.world_model_run);
        let has_checkpoint = p2pt_engine::model::train::checkpoint_path(&run).is_file();
        ui.horizontal(|ui| {
            ui.label("steps");
            ui.add(egui::DragValue::new(&mut self.settings.world_model_steps).range(1..=1_000_000));
            ui.checkbox(&mut self.settings.world_model_unreviewed, "use unreviewed clips");
        });
        let training = self.jobs.iter().any(|j| j.name.starts_with("train world model"));
        match self.dataset.as_ref().map(|d| d.dataset.root.clone()) {
            Some(root) if !training => {
                let label = if has_checkpoint {
                    "Resume training"
                } else {
                    "Train on this folder"
                };
                if ui
                    .button(label)
                    .on_hover_text("the tiny config on the tracked poses of the open folder (never the ground truth)")
                    .clicked()
                {
                    if let Ok(mut s) = self.training.lock() {
                        s.clear();
                    }
                    let job = jobs::train_world_model(
                        root,
                        run.clone(),
                        self.settings.world_model_steps,
                        self.settings.world_model_unreviewed,
                        self.training.clone(),
                        ui.ctx().clone(),
                    );
                    self.jobs.push(Job::spawn(ui.ctx(), "train world model".into(), job));
                    self.plot_tab = super::PlotTab::Training;
                }
            }
            Some(_) => {
                ui.label("training: Cancel in Jobs stops it and keeps its checkpoint");
            }
            None => {
                ui.label("open a folder of tracked clips to train on it");
            }
        }
        if let Ok(s) = self.training.lock()
            && let Some(last) = s.last()
        {
            ui.label(format!(
                "step {}  loss {:.4}  {:.0} samples/s",
                last.step, last.loss, last.samples_per_s
            ));
        }
        let episode = self.episode.as_ref().map(|e| e.playback.path.clone());
        match episode {
            Some(path) if p2pt_engine::model::train::model_path(&run).is_file() => {
                let clicked = ui
                    .button("Predict future poses")
                    .on_hover_text("the world model on every frame of this episode, from its tracked poses")
                    .clicked();
                if clicked {
                    let name = format!(
                        "predict {}",
                        path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default()
                    );
                    let job = jobs::predict_world_model(run, path);
                    self.jobs.push(Job::spawn(ui.ctx(), name, job));
                }
            }
            Some(_) => {
                ui.label("no trained model in the run folder yet");
            }
            None => {}
        }
    }

    /// Starts watching `spec` act on `task` live (seed: the runner's).
    pub(super) fn watch_live(&mut self, ctx: &egui::Context, task: TaskKind, spec: PolicySpec) {
        let name = format!("live {} seed {}", task.name(), self.live_seed);
        let work = LiveRollout::job(task, self.live_seed, spec, self.settings.speed, ctx.clone());
        self.jobs.push(Job::spawn(ctx, name, work));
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
                // Checked before the job starts: a collection never fails at its end on files
                // that were there before it began, and never replaces what an operator recorded.
                let existing = p2pt_engine::outputs::existing(&config.planned_files(&dir));
                if !existing.is_empty() {
                    let error = p2pt_engine::outputs::OutputError::WouldOverwrite { existing };
                    self.say(
                        format!("{error}: nothing was started; pick another seed or folder"),
                        true,
                    );
                    return;
                }
                let name = format!("collect {} × {}", self.settings.collect_episodes, task.name());
                self.jobs.push(Job::spawn(ctx, name, jobs::collect_demos(config, dir)));
            }
            Err(e) => self.say(e.to_string(), true),
        }
    }

    pub(super) fn jobs_ui(&mut self, ui: &mut egui::Ui) {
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
}
