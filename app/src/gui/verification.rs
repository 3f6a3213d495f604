//! Verification: accept / reject / needs review with a note (the folder's sidecar), next
//! unreviewed, and the per-category discard table.

use std::path::PathBuf;

use p2pt_engine::episode::Verification;
use p2pt_engine::episode::dataset::set_verification;

use super::Workstation;

use super::panels::{status_colour, status_label};

impl Workstation {
    /// The file and folder of the episode on screen (not for live rollouts).
    pub(super) fn episode_file(&self) -> Option<(PathBuf, String)> {
        if self.live.is_some() {
            return None;
        }
        let path = &self.episode.as_ref()?.playback.path;
        let file = path.file_name()?.to_string_lossy().into_owned();
        let root = path.parent().map(|p| p.to_owned()).unwrap_or_default();
        Some((root, file))
    }

    pub(super) fn current_status(&self) -> Option<Verification> {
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
    pub(super) fn verify(&mut self, status: Verification) {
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
    pub(super) fn next_unreviewed(&mut self, ctx: &egui::Context) {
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

    pub(super) fn verification_ui(&mut self, ui: &mut egui::Ui) {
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
}
