//! A camera panel: the recorded picture at the playhead with overlays drawn from the camera's
//! own pose and intrinsics (tool silhouette, axes, predicted poses, mask, QC values).

use egui::{Color32, Pos2, Rect, Stroke, Vec2};
use nalgebra::Point3;
use p2pt_viewer::scene::View;

use super::Workstation;
use crate::scene3d::{colours, pinhole};

use super::panels::srgb;

impl Workstation {
    /// One camera: its picture at the playhead with the overlays.
    pub(super) fn camera_ui(&mut self, ui: &mut egui::Ui, camera: &str, cell: Rect) {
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
        let view = View::pinhole(&world_from_camera.0, pinhole(&k, [1.0, 1.0]), k.width, k.height);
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
}
