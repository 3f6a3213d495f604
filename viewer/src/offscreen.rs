//! Headless rendering: a wgpu device of its own (any adapter, software ones included — Mesa's
//! lavapipe on Vulkan or llvmpipe on GL on a machine without a GPU), the [`SceneRenderer`],
//! and a read-back of the finished image.

use crate::render::{RenderTarget, SceneRenderer};
use crate::scene::{Scene, View};

/// Why headless rendering could not run.
#[derive(Debug, thiserror::Error)]
pub enum OffscreenError {
    /// No wgpu adapter on any enabled backend.
    #[error(
        "no graphics adapter found ({0}); on a machine without a GPU install Mesa's software renderers \
         (Debian: `apt-get install mesa-vulkan-drivers libvulkan1 libegl-mesa0 libgl1-mesa-dri`, as \
         scripts/setup.sh does) or pick a backend with WGPU_BACKEND=vulkan|gl"
    )]
    NoAdapter(String),
    /// The adapter refused a device.
    #[error("the graphics adapter '{adapter}' refused a device: {message}")]
    Device {
        /// Adapter name.
        adapter: String,
        /// wgpu's message.
        message: String,
    },
    /// Reading the image back failed.
    #[error("reading the rendered image back failed: {0}")]
    Readback(String),
    /// A size wgpu cannot render.
    #[error("image size {width}x{height} is outside 1..={max} pixels per side")]
    Size {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
        /// The device's limit.
        max: u32,
    },
}

/// A headless renderer.
#[derive(Debug)]
pub struct Offscreen {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    renderer: SceneRenderer,
    target: Option<RenderTarget>,
    readback: Option<(wgpu::Buffer, u32)>,
}

/// Bytes per row of a read-back buffer: wgpu wants multiples of 256.
fn padded_row(width: u32) -> u32 {
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    (4 * width).div_ceil(align) * align
}

impl Offscreen {
    /// A device on the first adapter wgpu offers (honouring `WGPU_BACKEND`,
    /// `WGPU_ADAPTER_NAME`), rendering with `samples` per pixel (1 or 4).
    pub fn new(samples: u32) -> Result<Self, OffscreenError> {
        // `WGPU_BACKEND` decides when set; otherwise Vulkan/Metal/DX12 first (lavapipe on a
        // GPU-less Linux), and GL only when none of those has an adapter — asking GL up front
        // makes EGL print driver errors on machines without a GL driver.
        let tries = match wgpu::Backends::from_env() {
            Some(backends) => vec![backends],
            None => vec![wgpu::Backends::PRIMARY, wgpu::Backends::GL],
        };
        let mut failures = Vec::new();
        let mut found = None;
        for backends in tries {
            let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
            descriptor.backends = backends;
            let instance = wgpu::Instance::new(descriptor);
            match pollster::block_on(wgpu::util::initialize_adapter_from_env_or_default(&instance, None)) {
                Ok(adapter) => {
                    found = Some(adapter);
                    break;
                }
                Err(e) => failures.push(format!("{backends:?}: {e}")),
            }
        }
        let adapter = found.ok_or_else(|| OffscreenError::NoAdapter(failures.join("; ")))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("p2pt offscreen"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| OffscreenError::Device {
            adapter: info.name.clone(),
            message: e.to_string(),
        })?;
        let samples = if samples > 1 { 4 } else { 1 };
        let renderer = SceneRenderer::new(&device, samples);
        Ok(Self {
            device,
            queue,
            info,
            renderer,
            target: None,
            readback: None,
        })
    }

    /// The adapter in use (name, backend, whether it is a CPU one).
    pub fn adapter(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// One line naming the adapter, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) on Vulkan (Cpu)`.
    pub fn describe(&self) -> String {
        format!(
            "{} on {:?} ({:?})",
            self.info.name, self.info.backend, self.info.device_type
        )
    }

    /// Renders `scene` from `view` at `width × height` and reads it back (sRGB RGBA8).
    pub fn render(
        &mut self,
        scene: &Scene,
        view: &View,
        width: u32,
        height: u32,
    ) -> Result<image::RgbaImage, OffscreenError> {
        self.render_frames(scene, view, width, height, 1)
    }

    /// Renders the same frame `frames` times (at least once) and reads back the last one:
    /// for measuring render throughput without the read-back in every frame.
    pub fn render_frames(
        &mut self,
        scene: &Scene,
        view: &View,
        width: u32,
        height: u32,
        frames: u32,
    ) -> Result<image::RgbaImage, OffscreenError> {
        let max = self.device.limits().max_texture_dimension_2d;
        if width == 0 || height == 0 || width > max || height > max {
            return Err(OffscreenError::Size { width, height, max });
        }
        if self.target.as_ref().is_none_or(|t| t.size != [width, height]) {
            self.target = Some(RenderTarget::new(
                &self.device,
                [width, height],
                self.renderer.samples(),
            ));
        }
        let row = padded_row(width);
        if self
            .readback
            .as_ref()
            .is_none_or(|(b, r)| *r != row || b.size() != u64::from(row) * u64::from(height))
        {
            self.readback = Some((
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("p2pt readback"),
                    size: u64::from(row) * u64::from(height),
                    usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                    mapped_at_creation: false,
                }),
                row,
            ));
        }
        let (Some(target), Some((buffer, _))) = (&self.target, &self.readback) else {
            return Err(OffscreenError::Readback("no target".into()));
        };
        self.renderer.prepare(&self.device, &self.queue, scene, view);
        for k in 0..frames.max(1) {
            let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("p2pt offscreen"),
            });
            self.renderer.render(&mut encoder, target);
            if k + 1 == frames.max(1) {
                encoder.copy_texture_to_buffer(
                    wgpu::TexelCopyTextureInfo {
                        texture: &target.resolved,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    wgpu::TexelCopyBufferInfo {
                        buffer,
                        layout: wgpu::TexelCopyBufferLayout {
                            offset: 0,
                            bytes_per_row: Some(row),
                            rows_per_image: Some(height),
                        },
                    },
                    wgpu::Extent3d {
                        width,
                        height,
                        depth_or_array_layers: 1,
                    },
                );
            }
            self.queue.submit([encoder.finish()]);
        }
        let slice = buffer.slice(..);
        let (sender, receiver) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |result| {
            let _ = sender.send(result);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| OffscreenError::Readback(e.to_string()))?;
        receiver
            .recv()
            .map_err(|e| OffscreenError::Readback(e.to_string()))?
            .map_err(|e| OffscreenError::Readback(e.to_string()))?;
        let mut pixels = Vec::with_capacity(4 * width as usize * height as usize);
        {
            let mapped = slice
                .get_mapped_range()
                .map_err(|e| OffscreenError::Readback(e.to_string()))?;
            for r in 0..height as usize {
                let start = r * row as usize;
                pixels.extend_from_slice(&mapped[start..start + 4 * width as usize]);
            }
        }
        buffer.unmap();
        image::RgbaImage::from_raw(width, height, pixels)
            .ok_or_else(|| OffscreenError::Readback("the read-back image has the wrong size".into()))
    }
}

/// How far apart two pictures of the same size are, for golden-image checks with a tolerance:
/// the mean absolute difference per colour channel (levels, 0–255) and the fraction of pixels with
/// a colour channel off by more than `tolerance` levels. `None` when the sizes differ.
pub fn image_difference(a: &image::RgbaImage, b: &image::RgbaImage, tolerance: u8) -> Option<(f64, f64)> {
    if a.dimensions() != b.dimensions() {
        return None;
    }
    let mut sum = 0u64;
    let mut off = 0usize;
    for (p, q) in a.pixels().zip(b.pixels()) {
        let d = [0, 1, 2].map(|c| p[c].abs_diff(q[c]));
        sum += d.iter().map(|&x| u64::from(x)).sum::<u64>();
        if d.iter().any(|&x| x > tolerance) {
            off += 1;
        }
    }
    let n = (a.width() as f64 * a.height() as f64).max(1.0);
    Some((sum as f64 / (3.0 * n), off as f64 / n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_difference_counts_levels_and_pixels_off() {
        let a = image::RgbaImage::from_pixel(4, 2, image::Rgba([100, 100, 100, 255]));
        let mut b = a.clone();
        b.put_pixel(0, 0, image::Rgba([130, 100, 100, 0]));
        b.put_pixel(1, 0, image::Rgba([110, 110, 110, 255]));
        let (mean, off) = image_difference(&a, &b, 24).unwrap();
        // (30 + 3 · 10) levels over 8 pixels · 3 channels; alpha is not compared.
        assert!((mean - 60.0 / 24.0).abs() < 1e-12, "{mean}");
        assert_eq!(off, 1.0 / 8.0);
        assert_eq!(image_difference(&a, &a, 0), Some((0.0, 0.0)));
        assert_eq!(image_difference(&a, &image::RgbaImage::new(2, 4), 24), None);
    }
}
