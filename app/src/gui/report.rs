//! Success tables in the app: an evaluation (`p2pt eval`, or the runner's Evaluate) as the
//! paper's Table I, and an ablation run (`p2pt paper ablation`) as its Table II, with the
//! success per task plotted with 95 % intervals and the world model's error over the horizon.

use std::path::Path;

use egui::Color32;
use egui_plot::{Bar, BarChart, Legend, Line, Plot, PlotPoints};
use p2pt_engine::sim::eval::EvalReport;
use serde::Deserialize;

/// One task of one policy: successes of trials with the 95 % Wilson interval.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Successes.
    pub successes: usize,
    /// Trials.
    pub trials: usize,
    /// 95 % interval of the rate.
    pub ci95: (f64, f64),
    /// Median tracked-pose error against the simulator's (cm), when the policy tracked.
    pub pose_error_cm: Option<f64>,
}

impl Cell {
    fn new(successes: usize, trials: usize, ci95: (f64, f64), pose_error_cm: Option<f64>) -> Self {
        Self {
            successes,
            trials,
            ci95,
            pose_error_cm,
        }
    }

    /// The success rate.
    pub fn rate(&self) -> f64 {
        self.successes as f64 / self.trials.max(1) as f64
    }
}

/// A policy (or an ablation's variant): a column of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// Its name.
    pub name: String,
    /// Per task, in [`SuccessTable::tasks`] order (`None`: not evaluated on it).
    pub cells: Vec<Option<Cell>>,
    /// Mean of the per-task rates (the paper's average).
    pub average: f64,
    /// Control steps per second in evaluation.
    pub hz: f64,
    /// A line under the column (parameters, training budget).
    pub note: String,
}

/// A success table: tasks down, policies across.
#[derive(Debug, Clone, PartialEq)]
pub struct SuccessTable {
    /// What it is.
    pub title: String,
    /// Task names (rows).
    pub tasks: Vec<String>,
    /// Policies (columns).
    pub columns: Vec<Column>,
    /// Lines under the table (seed, trials, tracking, stages).
    pub notes: Vec<String>,
    /// The world model's pose-prediction error over the horizon (ablation runs):
    /// `[ahead s, model cm, constant pose cm, constant velocity cm]`.
    pub horizon: Vec<[f64; 4]>,
    /// What the horizon's error is measured against.
    pub horizon_against: String,
}

#[derive(Deserialize)]
struct EvalFile {
    policy: String,
    seed: u64,
    trials_per_task: usize,
    tasks: Vec<EvalTask>,
    average: f64,
    execution_rate_hz: f64,
}

#[derive(Deserialize)]
struct EvalTask {
    task: String,
    trials: usize,
    successes: usize,
    ci95: (f64, f64),
    pose_error_cm: Option<f64>,
}

impl SuccessTable {
    fn eval(policy: String, seed: u64, trials: usize, tasks: Vec<(String, Cell)>, average: f64, hz: f64) -> Self {
        Self {
            title: format!("Evaluation of {policy}"),
            tasks: tasks.iter().map(|(t, _)| t.clone()).collect(),
            columns: vec![Column {
                name: policy,
                cells: tasks.into_iter().map(|(_, c)| Some(c)).collect(),
                average,
                hz,
                note: String::new(),
            }],
            notes: vec![format!("{trials} trials per task, evaluation seed {seed}")],
            horizon: Vec::new(),
            horizon_against: String::new(),
        }
    }

    /// The table of an evaluation just run.
    pub fn from_eval(report: &EvalReport) -> Self {
        let tasks = report
            .tasks
            .iter()
            .map(|t| {
                let cell = Cell::new(t.successes, t.trials, t.ci95, t.pose_error_cm);
                (t.task.name().to_owned(), cell)
            })
            .collect();
        Self::eval(
            report.policy.clone(),
            report.seed,
            report.trials_per_task,
            tasks,
            report.average,
            report.execution_rate_hz,
        )
    }

    /// The table of an evaluation folder's `eval.json`.
    pub fn read_eval(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let file: EvalFile =
            serde_json::from_str(&text).map_err(|e| format!("{}: not an evaluation report: {e}", path.display()))?;
        let tasks = file
            .tasks
            .into_iter()
            .map(|t| {
                let cell = Cell::new(t.successes, t.trials, t.ci95, t.pose_error_cm);
                (t.task, cell)
            })
            .collect();
        Ok(Self::eval(
            file.policy,
            file.seed,
            file.trials_per_task,
            tasks,
            file.average,
            file.execution_rate_hz,
        ))
    }

    /// The table of an ablation run folder (its `report.json`).
    pub fn read_ablation(dir: &Path) -> Result<Self, String> {
        let state = crate::cli::paper::read_report(dir).map_err(|e| e.to_string())?;
        let mut tasks: Vec<String> = Vec::new();
        for v in state.variants.values() {
            for row in &v.tasks {
                if !tasks.contains(&row.task) {
                    tasks.push(row.task.clone());
                }
            }
        }
        // P2P-T first, as in the paper's table.
        let mut variants: Vec<_> = state.variants.values().collect();
        variants.sort_by_key(|v| (v.variant != "p2pt", v.variant.clone()));
        let columns = variants
            .into_iter()
            .map(|v| Column {
                name: v.variant.clone(),
                cells: tasks
                    .iter()
                    .map(|task| {
                        v.tasks
                            .iter()
                            .find(|r| &r.task == task)
                            .map(|r| Cell::new(r.successes, r.trials, r.ci95, r.pose_error_cm))
                    })
                    .collect(),
                average: v.average,
                hz: v.execution_rate_hz,
                note: format!(
                    "{} parameters, {} steps in {:.0} s on {} episodes; pooled {}/{} (95 % {:.0}–{:.0} %)",
                    v.parameters,
                    v.train_steps,
                    v.train_wall_s,
                    v.train_episodes,
                    v.successes,
                    v.trials,
                    v.pooled_ci95.0 * 100.0,
                    v.pooled_ci95.1 * 100.0
                ),
            })
            .collect();
        let s = &state.settings;
        let mut notes = vec![format!(
            "seed {}: {} demonstrations per task, {} human clips, world model {} steps, policies {} steps, \
             {} trials per task of at most {} s",
            s.seed, s.demos, s.clips, s.wm_steps, s.policy_steps, s.trials, s.max_seconds
        )];
        if let Some(auc) = state.robot_tracking_add_s_auc {
            notes.push(format!(
                "{} robot demonstrations tracked at ADD-S AUC {auc:.3}",
                state.robot_demos
            ));
        }
        if let Some(auc) = state.human_tracking_add_s_auc {
            notes.push(format!(
                "{} human clips tracked at ADD-S AUC {auc:.3}",
                state.human_clips
            ));
        }
        let wall: f64 = state.stages.values().sum();
        notes.push(format!(
            "{} stages finished, {:.1} min of stage wall time",
            state.stages.len(),
            wall / 60.0
        ));
        if let Some(why) = &state.horizon_skipped {
            notes.push(format!("world model not evaluated: {why}"));
        }
        Ok(Self {
            title: format!("Ablation {}", dir.display()),
            tasks,
            columns,
            notes,
            horizon: state
                .horizon
                .iter()
                .map(|h| [h.ahead_s, h.model_cm, h.constant_pose_cm, h.constant_velocity_cm])
                .collect(),
            horizon_against: state.horizon_against.clone(),
        })
    }

    /// The table, the success plot and (for an ablation) the horizon plot.
    pub fn ui(&self, ui: &mut egui::Ui) {
        egui::Grid::new(("success table", &self.title))
            .striped(true)
            .num_columns(self.columns.len() + 1)
            .show(ui, |ui| {
                ui.strong("task");
                for c in &self.columns {
                    ui.strong(&c.name).on_hover_text(&c.note);
                }
                ui.end_row();
                for (i, task) in self.tasks.iter().enumerate() {
                    ui.label(task);
                    for c in &self.columns {
                        match c.cells.get(i).and_then(Option::as_ref) {
                            Some(cell) => {
                                let text = format!(
                                    "{}/{} · {:.0} % ({:.0}–{:.0})",
                                    cell.successes,
                                    cell.trials,
                                    cell.rate() * 100.0,
                                    cell.ci95.0 * 100.0,
                                    cell.ci95.1 * 100.0
                                );
                                let r = ui.label(text);
                                if let Some(e) = cell.pose_error_cm {
                                    r.on_hover_text(format!("tracked pose {e:.1} cm from the simulator's (median)"));
                                }
                            }
                            None => {
                                ui.label("–");
                            }
                        }
                    }
                    ui.end_row();
                }
                ui.strong("average");
                for c in &self.columns {
                    ui.strong(format!("{:.1} %", c.average * 100.0));
                }
                ui.end_row();
                ui.label("Hz");
                for c in &self.columns {
                    ui.label(format!("{:.0}", c.hz));
                }
                ui.end_row();
            });
        for c in self.columns.iter().filter(|c| !c.note.is_empty()) {
            ui.label(egui::RichText::new(format!("{}: {}", c.name, c.note)).small());
        }
        for n in &self.notes {
            ui.label(egui::RichText::new(n).small());
        }
        ui.separator();
        self.success_plot(ui);
        if !self.horizon.is_empty() {
            ui.label(format!(
                "world model: pose error (ADD-S, cm) against {}, by time ahead (s)",
                self.horizon_against
            ));
            let series = |k: usize| -> PlotPoints<'static> { self.horizon.iter().map(|h| [h[0], h[k]]).collect() };
            Plot::new(("horizon", &self.title))
                .legend(Legend::default())
                .height(160.0)
                .allow_scroll(false)
                .show(ui, |plot| {
                    plot.line(Line::new("world model", series(1)));
                    plot.line(Line::new("constant pose", series(2)).color(Color32::GRAY));
                    plot.line(Line::new("constant velocity", series(3)).color(Color32::DARK_GRAY));
                });
        }
    }

    /// Success per task, a bar per policy, with its 95 % interval as a whisker.
    fn success_plot(&self, ui: &mut egui::Ui) {
        let n = self.columns.len().max(1) as f64;
        let width = 0.8 / n;
        let palette = [
            Color32::from_rgb(170, 120, 255),
            Color32::from_rgb(60, 200, 255),
            Color32::from_rgb(255, 150, 40),
            Color32::from_rgb(150, 150, 150),
        ];
        let tasks = self.tasks.clone();
        Plot::new(("success", &self.title))
            .legend(Legend::default())
            .height(180.0)
            .allow_scroll(false)
            .include_y(0.0)
            .include_y(1.0)
            .x_axis_formatter(move |mark, _| {
                let i = mark.value.round();
                if (mark.value - i).abs() < 1e-6 && i >= 0.0 {
                    tasks.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .show(ui, |plot| {
                for (k, c) in self.columns.iter().enumerate() {
                    let colour = palette[k % palette.len()];
                    let offset = (k as f64 - (n - 1.0) / 2.0) * width;
                    let bars = c
                        .cells
                        .iter()
                        .enumerate()
                        .filter_map(|(i, cell)| cell.as_ref().map(|cell| (i, cell)))
                        .map(|(i, cell)| Bar::new(i as f64 + offset, cell.rate()).width(width * 0.9))
                        .collect();
                    plot.bar_chart(BarChart::new(c.name.clone(), bars).color(colour));
                    for (i, cell) in c.cells.iter().enumerate() {
                        if let Some(cell) = cell {
                            let x = i as f64 + offset;
                            // Named and coloured as the bars: one legend entry per policy.
                            plot.line(
                                Line::new(
                                    c.name.clone(),
                                    PlotPoints::from(vec![[x, cell.ci95.0], [x, cell.ci95.1]]),
                                )
                                .color(colour),
                            );
                        }
                    }
                }
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_evaluation_file_reads_into_a_table_and_bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("eval.json");
        std::fs::write(
            &path,
            r#"{"policy": "expert", "seed": 1, "trials_per_task": 4, "average": 0.625, "execution_rate_hz": 400.0,
                "tasks": [
                  {"task": "hammer", "trials": 4, "successes": 3, "ci95": [0.3, 0.95], "pose_error_cm": null, "mean_seconds": 9.0},
                  {"task": "cup", "trials": 4, "successes": 2, "ci95": [0.15, 0.85], "pose_error_cm": 0.4}
                ], "trials": []}"#,
        )
        .unwrap();
        let table = SuccessTable::read_eval(&path).unwrap();
        assert_eq!(table.tasks, ["hammer", "cup"]);
        assert_eq!(table.columns.len(), 1);
        let cells = &table.columns[0].cells;
        assert_eq!(cells[0].as_ref().unwrap().rate(), 0.75);
        assert_eq!(cells[1].as_ref().unwrap().pose_error_cm, Some(0.4));
        assert_eq!(table.columns[0].average, 0.625);
        std::fs::write(&path, "{\"policy\": 3}").unwrap();
        let e = SuccessTable::read_eval(&path).unwrap_err();
        assert!(e.contains("eval.json") && e.contains("not an evaluation report"), "{e}");
        let e = SuccessTable::read_ablation(dir.path()).unwrap_err();
        assert!(e.contains("report.json"), "{e}");
    }

    #[test]
    fn an_ablation_record_reads_with_p2pt_first_and_every_task_of_any_variant() {
        use crate::cli::paper::{HorizonRow, Settings, State, TaskRow, VariantResult};
        let row = |task: &str, successes| TaskRow {
            task: task.into(),
            successes,
            trials: 4,
            ci95: p2pt_engine::sim::eval::wilson_interval(successes, 4),
            pose_error_cm: Some(0.2),
        };
        let variant = |name: &str, tasks: Vec<TaskRow>| VariantResult {
            variant: name.into(),
            policy: format!("{name}-tiny"),
            parameters: 1000,
            train_steps: 600,
            train_wall_s: 120.0,
            train_episodes: 24,
            successes: tasks.iter().map(|t| t.successes).sum(),
            trials: 4 * tasks.len(),
            average: tasks.iter().map(|t| t.successes as f64 / 4.0).sum::<f64>() / tasks.len() as f64,
            tasks,
            pooled_ci95: (0.1, 0.6),
            execution_rate_hz: 100.0,
            policy_latency_p50_ms: 50.0,
            eval_wall_s: 60.0,
        };
        let state = State {
            settings: Settings {
                seed: 0,
                demos: 4,
                clips: 12,
                wm_steps: 300,
                policy_steps: 600,
                trials: 4,
                max_seconds: 30.0,
            },
            stages: [("collect".to_owned(), 60.0), ("train_p2pt".to_owned(), 120.0)].into(),
            robot_demos: 24,
            robot_tracking_add_s_auc: Some(0.977),
            human_clips: 12,
            human_tracking_add_s_auc: None,
            world_model_steps: 300,
            world_model_clips: 12,
            horizon: vec![HorizonRow {
                ahead_s: 0.1,
                model_cm: 1.0,
                constant_pose_cm: 2.0,
                constant_velocity_cm: 3.0,
            }],
            horizon_against: "tracked poses".into(),
            horizon_skipped: None,
            variants: [
                ("dp".to_owned(), variant("dp", vec![row("hammer", 1), row("cup", 0)])),
                ("p2pt".to_owned(), variant("p2pt", vec![row("hammer", 3)])),
            ]
            .into(),
            threads: 2,
        };
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("report.json"), serde_json::to_string(&state).unwrap()).unwrap();
        let table = SuccessTable::read_ablation(dir.path()).unwrap();
        assert_eq!(table.tasks, ["hammer", "cup"]);
        let names: Vec<&str> = table.columns.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["p2pt", "dp"], "P2P-T first, as in the paper");
        assert_eq!(table.columns[0].cells[0].as_ref().unwrap().successes, 3);
        assert!(table.columns[0].cells[1].is_none(), "p2pt was not evaluated on the cup");
        assert_eq!(table.columns[1].cells[1].as_ref().unwrap().rate(), 0.0);
        assert_eq!(table.horizon, [[0.1, 1.0, 2.0, 3.0]]);
        assert!(table.notes.iter().any(|n| n.contains("0.977")), "{:?}", table.notes);
        assert!(table.notes.iter().any(|n| n.contains("3.0 min")), "{:?}", table.notes);
    }
}
