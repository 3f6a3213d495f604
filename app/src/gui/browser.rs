//! The dataset browser: every episode of the open folder with filters and sort.

use egui::Color32;
use p2pt_engine::episode::{Source, Verification};

use super::Workstation;
use super::jobs::{self};

use super::panels::{status_colour, status_label};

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

impl Workstation {
    /// The browser's rows (indices into the dataset's entries) after filter and sort.
    pub(super) fn browser_rows(&self) -> Vec<usize> {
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

    pub(super) fn browser_ui(&mut self, ui: &mut egui::Ui) {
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
}
