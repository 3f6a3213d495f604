//! The 3D panel: the scene at the playhead through the shared renderer (egui paint callback),
//! orbit (left drag), pan (right or middle drag), zoom (wheel), reset (double click), and
//! picking: hovering near a pose of the tool's path or the predicted horizon shows its values;
//! clicking a path pose moves the playhead there.

use std::sync::Arc;

use nalgebra::Point3;
use p2pt_engine::pose::Pose;
use p2pt_viewer::camera::{OrbitCamera, pick};
use p2pt_viewer::egui_view::SceneCallback;
use p2pt_viewer::scene::View;

use super::Workstation;

/// Pick radius around a pose origin (m).
const PICK_RADIUS: f64 = 0.02;

/// One line describing a pose: position (m) and roll/pitch/yaw (deg).
pub fn describe_pose(pose: &Pose) -> String {
    let t = pose.translation();
    let (r, p, y) = pose.rotation().euler_angles();
    format!(
        "x {:.3} y {:.3} z {:.3} m · roll {:.1}° pitch {:.1}° yaw {:.1}°",
        t.x,
        t.y,
        t.z,
        r.to_degrees(),
        p.to_degrees(),
        y.to_degrees()
    )
}

impl Workstation {
    /// Draws the 3D panel into `rect`.
    pub(super) fn view3d_ui(&mut self, ui: &mut egui::Ui, rect: egui::Rect) {
        let response = ui.allocate_rect(rect, egui::Sense::click_and_drag());
        if response.dragged_by(egui::PointerButton::Primary) {
            let d = response.drag_delta();
            self.orbit.orbit(-d.x as f64 * 0.01, d.y as f64 * 0.01);
        }
        if response.dragged_by(egui::PointerButton::Secondary) || response.dragged_by(egui::PointerButton::Middle) {
            // `pan` takes fractions of the view's height: the grabbed point follows the pointer.
            let d = response.drag_delta();
            let height = rect.height().max(1.0) as f64;
            self.orbit.pan(-d.x as f64 / height, d.y as f64 / height);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.orbit.zoom((-scroll as f64 * 0.002).exp());
            }
        }
        if response.double_clicked() {
            self.orbit = OrbitCamera::default();
        }
        let ppp = ui.ctx().pixels_per_point();
        let size_px = [
            (rect.width() * ppp).round().max(1.0) as u32,
            (rect.height() * ppp).round().max(1.0) as u32,
        ];
        let view = View::orbit(&self.orbit, size_px[0], size_px[1]);
        let time = self.time;
        let layers = self.settings.layers;
        let has_wgpu = self.has_wgpu;
        let orbit = self.orbit;
        if self.live.is_none()
            && let Some(recording) = &self.recording
        {
            // A Rerun recording: its 3D content at the playhead, drawn by the same renderer.
            let options = p2pt_viewer::rrd::SceneOptions {
                viewport_height: size_px[1],
                ..Default::default()
            };
            let value = recording.value_at(time);
            match recording
                .file
                .scene_at_with(&recording.timeline.name, value, &view, &options)
            {
                Ok(scene) if has_wgpu => {
                    ui.painter().add(SceneCallback::shape(Arc::new(scene), view, rect, ppp));
                }
                Ok(_) => {}
                Err(e) => {
                    ui.painter().text(
                        rect.center(),
                        egui::Align2::CENTER_CENTER,
                        e.to_string(),
                        egui::FontId::proportional(14.0),
                        egui::Color32::LIGHT_RED,
                    );
                }
            }
            ui.painter().text(
                rect.left_top() + egui::vec2(8.0, 6.0),
                egui::Align2::LEFT_TOP,
                format!(
                    "{} · {} = {:.2}",
                    recording.file.path().display(),
                    recording.timeline.name,
                    value
                ),
                egui::FontId::proportional(13.0),
                egui::Color32::from_gray(220),
            );
            return;
        }
        let Some((playback, builder)) = self.shown() else {
            ui.painter().rect_filled(rect, 0.0, egui::Color32::from_gray(28));
            ui.painter().text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "Open an episode or a folder (File > Open, drop a file here, or `p2pt app --open PATH`)",
                egui::FontId::proportional(15.0),
                egui::Color32::from_gray(180),
            );
            return;
        };
        let scene = builder.scene(playback, time, &layers, &view);
        if has_wgpu {
            ui.painter().add(SceneCallback::shape(Arc::new(scene), view, rect, ppp));
        } else {
            ui.painter().text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "the 3D view needs the wgpu renderer",
                egui::FontId::proportional(15.0),
                egui::Color32::LIGHT_RED,
            );
        }
        // Picking, while the pointer is over the view.
        let mut jump = None;
        if let Some(pointer) = response.hover_pos() {
            let mut candidates: Vec<(String, f64, Pose)> = playback
                .tool_poses(f64::INFINITY)
                .into_iter()
                .map(|(t, p)| ("tool".to_owned(), t, p))
                .collect();
            if let Some(horizon) = playback.predicted_at(time) {
                candidates.extend(
                    horizon
                        .into_iter()
                        .enumerate()
                        .map(|(k, p)| (format!("predicted +{k}"), time, p)),
                );
            }
            let local = pointer - rect.min;
            let ray = orbit.ray(
                local.x as f64,
                local.y as f64,
                rect.width() as f64,
                rect.height() as f64,
            );
            let points: Vec<Point3<f64>> = candidates
                .iter()
                .map(|(_, _, p)| Point3::from(p.translation()))
                .collect();
            if let Some(i) = pick(&ray, &points, PICK_RADIUS) {
                let (what, t, pose) = &candidates[i];
                let text = format!("{what} at {t:.2} s\n{}", describe_pose(pose));
                response.clone().on_hover_text_at_pointer(text);
                if response.clicked() && what == "tool" {
                    jump = Some(*t);
                }
            }
        }
        ui.painter().text(
            rect.left_top() + egui::vec2(8.0, 6.0),
            egui::Align2::LEFT_TOP,
            format!("{} · t = {time:.2} s", playback.title()),
            egui::FontId::proportional(13.0),
            egui::Color32::from_gray(220),
        );
        if let Some(t) = jump {
            self.time = t;
            self.playing = false;
        }
    }
}
