//! The scene renderer: one renderer per primitive kind ([`MeshRenderer`] for lit meshes and
//! translucent ghosts, [`LineRenderer`] for ribbons, [`PointRenderer`] for point sprites,
//! [`ImageRenderer`] for image planes), each with its pipeline and buffers, fed each frame by a
//! [`Scene`] and drawn into a [`RenderTarget`] by [`SceneRenderer`] — the same code path inside
//! egui and offscreen.

use wgpu::util::DeviceExt;

use crate::draw::{LineBatch, MeshBatch};
use crate::gpu::{FrameUniforms, ImageVertex, LineVertex, MeshVertex, PointInstance};
use crate::scene::{ImagePlane, Scene, View};

/// Depth buffer format of every target.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Colour format of render targets (sRGB: shaders write linear colour).
pub const COLOUR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
/// Direction towards the light (world, normalised in the shader) and the ambient fraction.
const LIGHT: [f32; 4] = [0.35, 0.55, 1.0, 0.35];

/// Colour (multisampled when asked), its single-sample resolve and depth, at one size.
#[derive(Debug)]
pub struct RenderTarget {
    /// Size in pixels.
    pub size: [u32; 2],
    /// Samples per pixel.
    pub samples: u32,
    msaa: Option<wgpu::TextureView>,
    /// The finished image (single sample, [`COLOUR_FORMAT`], usable as a texture and copy source).
    pub resolved: wgpu::Texture,
    resolved_view: wgpu::TextureView,
    depth: wgpu::TextureView,
}

impl RenderTarget {
    /// A target of `size` pixels (at least 1×1) with `samples` per pixel (1 or 4).
    pub fn new(device: &wgpu::Device, size: [u32; 2], samples: u32) -> Self {
        let size = [size[0].max(1), size[1].max(1)];
        let extent = wgpu::Extent3d {
            width: size[0],
            height: size[1],
            depth_or_array_layers: 1,
        };
        let texture = |label, format, samples, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: extent,
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let resolved = texture(
            "p2pt scene colour",
            COLOUR_FORMAT,
            1,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
        );
        let msaa = (samples > 1).then(|| {
            texture(
                "p2pt scene msaa",
                COLOUR_FORMAT,
                samples,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            )
            .create_view(&Default::default())
        });
        let depth = texture(
            "p2pt scene depth",
            DEPTH_FORMAT,
            samples,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        )
        .create_view(&Default::default());
        Self {
            size,
            samples,
            msaa,
            resolved_view: resolved.create_view(&Default::default()),
            resolved,
            depth,
        }
    }

    /// The resolved colour as a texture view (to sample, e.g. in egui).
    pub fn view(&self) -> &wgpu::TextureView {
        &self.resolved_view
    }
}

/// A vertex buffer that grows as needed.
#[derive(Debug)]
struct GrowingBuffer {
    label: &'static str,
    buffer: Option<wgpu::Buffer>,
    count: u32,
}

impl GrowingBuffer {
    fn new(label: &'static str) -> Self {
        Self {
            label,
            buffer: None,
            count: 0,
        }
    }

    fn upload<T: bytemuck::Pod>(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, data: &[T]) {
        self.count = data.len() as u32;
        if data.is_empty() {
            return;
        }
        let bytes: &[u8] = bytemuck::cast_slice(data);
        match &self.buffer {
            Some(buffer) if buffer.size() >= bytes.len() as u64 => queue.write_buffer(buffer, 0, bytes),
            _ => {
                self.buffer = Some(device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(self.label),
                    contents: bytes,
                    usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                }))
            }
        }
    }

    fn slice(&self) -> Option<(wgpu::BufferSlice<'_>, u32)> {
        let buffer = self.buffer.as_ref()?;
        (self.count > 0).then(|| (buffer.slice(..), self.count))
    }
}

/// One image plane's texture, kept while its size stays the same.
#[derive(Debug)]
struct ImageSlot {
    size: [u32; 2],
    texture: wgpu::Texture,
    bind_group: wgpu::BindGroup,
    vertices: wgpu::Buffer,
}

/// What the last [`SceneRenderer::prepare`] uploaded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DrawCounts {
    /// Opaque mesh triangles.
    pub mesh_triangles: u32,
    /// Ghost mesh triangles.
    pub ghost_triangles: u32,
    /// Ribbon triangles.
    pub line_triangles: u32,
    /// Point sprites.
    pub points: u32,
    /// Image planes.
    pub images: u32,
}

/// How a pipeline blends and writes depth.
#[derive(Clone, Copy)]
enum Blending {
    Opaque,
    /// Alpha-blended, depth tested, depth written.
    Blended,
    /// Alpha-blended, depth tested, depth not written.
    Translucent,
}

/// What every primitive pipeline shares: the device's frame-uniform layout and the sample count.
struct PipelineSetup<'a> {
    device: &'a wgpu::Device,
    frame_layout: &'a wgpu::BindGroupLayout,
    samples: u32,
}

impl PipelineSetup<'_> {
    /// A triangle-list pipeline drawing into [`COLOUR_FORMAT`] + [`DEPTH_FORMAT`] targets.
    fn pipeline(
        &self,
        label: &str,
        source: &str,
        extra_layout: Option<&wgpu::BindGroupLayout>,
        buffer: wgpu::VertexBufferLayout<'_>,
        blending: Blending,
        cull: bool,
    ) -> wgpu::RenderPipeline {
        let device = self.device;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(label),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let layouts: Vec<Option<&wgpu::BindGroupLayout>> = std::iter::once(Some(self.frame_layout))
            .chain(extra_layout.map(Some))
            .collect();
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(label),
            bind_group_layouts: &layouts,
            immediate_size: 0,
        });
        let (blend, write) = match blending {
            Blending::Opaque => (None, true),
            Blending::Blended => (Some(wgpu::BlendState::ALPHA_BLENDING), true),
            Blending::Translucent => (Some(wgpu::BlendState::ALPHA_BLENDING), false),
        };
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(label),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(buffer)],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                front_face: wgpu::FrontFace::Ccw,
                cull_mode: cull.then_some(wgpu::Face::Back),
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(write),
                depth_compare: Some(wgpu::CompareFunction::LessEqual),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: wgpu::MultisampleState {
                count: self.samples,
                ..Default::default()
            },
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: COLOUR_FORMAT,
                    blend,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        })
    }
}

fn vertex_layout<T>(
    attributes: &'static [wgpu::VertexAttribute],
    step_mode: wgpu::VertexStepMode,
) -> wgpu::VertexBufferLayout<'static> {
    wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<T>() as u64,
        step_mode,
        attributes,
    }
}

/// A pipeline drawing a triangle list from one growing vertex buffer: the body of the mesh and
/// line renderers.
#[derive(Debug)]
struct TrianglePass {
    pipeline: wgpu::RenderPipeline,
    vertices: GrowingBuffer,
}

impl TrianglePass {
    fn upload<T: bytemuck::Pod>(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, vertices: &[T]) {
        self.vertices.upload(device, queue, vertices);
    }

    fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        if let Some((slice, count)) = self.vertices.slice() {
            pass.set_pipeline(&self.pipeline);
            pass.set_vertex_buffer(0, slice);
            pass.draw(0..count, 0..1);
        }
    }

    fn triangles(&self) -> u32 {
        self.vertices.count / 3
    }
}

/// Lit meshes ([`MeshBatch`]): opaque, or translucent without depth writes (ghosts).
#[derive(Debug)]
pub struct MeshRenderer(TrianglePass);

impl MeshRenderer {
    fn new(setup: &PipelineSetup<'_>, translucent: bool) -> Self {
        let layout = vertex_layout::<MeshVertex>(&MeshVertex::ATTRIBUTES, wgpu::VertexStepMode::Vertex);
        // Meshes from URDFs and files do not all wind consistently: opaque ones draw both faces;
        // ghosts cull back faces so that a translucent arm does not double its own alpha.
        let (label, blending, cull) = if translucent {
            ("p2pt ghosts", Blending::Translucent, true)
        } else {
            ("p2pt meshes", Blending::Opaque, false)
        };
        Self(TrianglePass {
            pipeline: setup.pipeline(label, crate::gpu::MESH_WGSL, None, layout, blending, cull),
            vertices: GrowingBuffer::new(label),
        })
    }

    /// Uploads the batch.
    pub fn prepare(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, batch: &MeshBatch) {
        self.0.upload(device, queue, &batch.vertices);
    }

    /// Draws it (the frame uniforms bound at group 0).
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        self.0.draw(pass);
    }

    /// Triangles uploaded.
    pub fn triangles(&self) -> u32 {
        self.0.triangles()
    }
}

/// Ribbons ([`LineBatch`]: trajectories, horizons, axes, grid, frustums), alpha-blended.
#[derive(Debug)]
pub struct LineRenderer(TrianglePass);

impl LineRenderer {
    fn new(setup: &PipelineSetup<'_>) -> Self {
        let layout = vertex_layout::<LineVertex>(&LineVertex::ATTRIBUTES, wgpu::VertexStepMode::Vertex);
        Self(TrianglePass {
            pipeline: setup.pipeline(
                "p2pt lines",
                crate::gpu::LINES_WGSL,
                None,
                layout,
                Blending::Blended,
                false,
            ),
            vertices: GrowingBuffer::new("p2pt line vertices"),
        })
    }

    /// Uploads the batch.
    pub fn prepare(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, batch: &LineBatch) {
        self.0.upload(device, queue, &batch.vertices);
    }

    /// Draws it.
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        self.0.draw(pass);
    }

    /// Triangles uploaded.
    pub fn triangles(&self) -> u32 {
        self.0.triangles()
    }
}

/// Round point sprites (point clouds), one instance per point.
#[derive(Debug)]
pub struct PointRenderer {
    pipeline: wgpu::RenderPipeline,
    instances: GrowingBuffer,
}

impl PointRenderer {
    fn new(setup: &PipelineSetup<'_>) -> Self {
        let layout = vertex_layout::<PointInstance>(&PointInstance::ATTRIBUTES, wgpu::VertexStepMode::Instance);
        Self {
            pipeline: setup.pipeline(
                "p2pt points",
                crate::gpu::POINTS_WGSL,
                None,
                layout,
                Blending::Opaque,
                false,
            ),
            instances: GrowingBuffer::new("p2pt point instances"),
        }
    }

    /// Uploads the points.
    pub fn prepare(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, points: &[PointInstance]) {
        self.instances.upload(device, queue, points);
    }

    /// Draws them.
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        if let Some((slice, count)) = self.instances.slice() {
            pass.set_pipeline(&self.pipeline);
            pass.set_vertex_buffer(0, slice);
            pass.draw(0..6, 0..count);
        }
    }

    /// Points uploaded.
    pub fn points(&self) -> u32 {
        self.instances.count
    }
}

/// Textured quads ([`ImagePlane`]: camera pictures on their frustums), one texture each.
#[derive(Debug)]
pub struct ImageRenderer {
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    slots: Vec<ImageSlot>,
    count: usize,
}

impl ImageRenderer {
    fn new(setup: &PipelineSetup<'_>) -> Self {
        let layout = image_bind_group_layout(setup.device);
        let vertices = vertex_layout::<ImageVertex>(&ImageVertex::ATTRIBUTES, wgpu::VertexStepMode::Vertex);
        let pipeline = setup.pipeline(
            "p2pt images",
            crate::gpu::IMAGES_WGSL,
            Some(&layout),
            vertices,
            Blending::Blended,
            false,
        );
        let sampler = setup.device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("p2pt image sampler"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        Self {
            pipeline,
            layout,
            sampler,
            slots: Vec::new(),
            count: 0,
        }
    }

    /// Uploads the planes whose pixels match their size and fit the device's texture limit
    /// (others are skipped with a warning).
    pub fn prepare(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, planes: &[ImagePlane]) {
        let max = device.limits().max_texture_dimension_2d;
        let planes: Vec<&ImagePlane> = planes
            .iter()
            .filter(|p| {
                let ok = p.is_valid() && p.width <= max && p.height <= max;
                if !ok {
                    tracing::warn!(
                        "image plane {}x{} skipped (invalid or over {max} pixels a side)",
                        p.width,
                        p.height
                    );
                }
                ok
            })
            .collect();
        for (k, image) in planes.iter().enumerate() {
            let size = [image.width, image.height];
            if self.slots.get(k).is_none_or(|s| s.size != size) {
                let slot = self.slot(device, size);
                if k < self.slots.len() {
                    self.slots[k] = slot;
                } else {
                    self.slots.push(slot);
                }
            }
            let Some(slot) = self.slots.get(k) else {
                continue;
            };
            queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &slot.texture,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                &image.rgba,
                wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(4 * image.width),
                    rows_per_image: Some(image.height),
                },
                wgpu::Extent3d {
                    width: image.width,
                    height: image.height,
                    depth_or_array_layers: 1,
                },
            );
            let [tl, tr, br, bl] = image.corners.map(|p| [p.x as f32, p.y as f32, p.z as f32]);
            let v = |position, uv| ImageVertex {
                position,
                uv,
                opacity: image.opacity,
            };
            let quad = [
                v(tl, [0.0, 0.0]),
                v(bl, [0.0, 1.0]),
                v(br, [1.0, 1.0]),
                v(tl, [0.0, 0.0]),
                v(br, [1.0, 1.0]),
                v(tr, [1.0, 0.0]),
            ];
            queue.write_buffer(&slot.vertices, 0, bytemuck::cast_slice(&quad));
        }
        // Keep a few spare slots for reuse; drop the rest.
        self.slots.truncate(planes.len().max(4));
        self.count = planes.len();
    }

    fn slot(&self, device: &wgpu::Device, size: [u32; 2]) -> ImageSlot {
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("p2pt image plane"),
            size: wgpu::Extent3d {
                width: size[0],
                height: size[1],
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8UnormSrgb,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        let view = texture.create_view(&Default::default());
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("p2pt image plane"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        });
        let vertices = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("p2pt image plane quad"),
            size: (6 * std::mem::size_of::<ImageVertex>()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        ImageSlot {
            size,
            texture,
            bind_group,
            vertices,
        }
    }

    /// Draws the planes.
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        if self.count == 0 {
            return;
        }
        pass.set_pipeline(&self.pipeline);
        for slot in self.slots.iter().take(self.count) {
            pass.set_bind_group(1, &slot.bind_group, &[]);
            pass.set_vertex_buffer(0, slot.vertices.slice(..));
            pass.draw(0..6, 0..1);
        }
    }

    /// Planes uploaded.
    pub fn images(&self) -> u32 {
        self.count as u32
    }
}

/// The per-primitive renderers drawing a [`Scene`], in order: opaque meshes, point sprites,
/// image planes, ribbons, ghosts.
#[derive(Debug)]
pub struct SceneRenderer {
    samples: u32,
    uniforms: wgpu::Buffer,
    frame_bind_group: wgpu::BindGroup,
    /// Opaque meshes.
    pub meshes: MeshRenderer,
    /// Translucent ghosts.
    pub ghosts: MeshRenderer,
    /// Ribbons.
    pub lines: LineRenderer,
    /// Point sprites.
    pub points: PointRenderer,
    /// Image planes.
    pub images: ImageRenderer,
    background: wgpu::Color,
}

impl SceneRenderer {
    /// Pipelines for [`COLOUR_FORMAT`] targets with `samples` per pixel (1 or 4; the target
    /// must match).
    pub fn new(device: &wgpu::Device, samples: u32) -> Self {
        let frame_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("p2pt frame uniforms"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let uniforms = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("p2pt frame uniforms"),
            size: std::mem::size_of::<FrameUniforms>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let frame_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("p2pt frame uniforms"),
            layout: &frame_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniforms.as_entire_binding(),
            }],
        });
        let setup = PipelineSetup {
            device,
            frame_layout: &frame_layout,
            samples,
        };
        Self {
            samples,
            uniforms,
            frame_bind_group,
            meshes: MeshRenderer::new(&setup, false),
            ghosts: MeshRenderer::new(&setup, true),
            lines: LineRenderer::new(&setup),
            points: PointRenderer::new(&setup),
            images: ImageRenderer::new(&setup),
            background: wgpu::Color::BLACK,
        }
    }

    /// Samples per pixel the pipelines were made for.
    pub fn samples(&self) -> u32 {
        self.samples
    }

    /// Uploads a frame's draw data and view.
    pub fn prepare(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, scene: &Scene, view: &View) {
        let uniforms = FrameUniforms {
            view_from_world: view.view_from_world.cast::<f32>().into(),
            clip_from_view: view.clip_from_view.cast::<f32>().into(),
            light_dir_world: LIGHT,
        };
        queue.write_buffer(&self.uniforms, 0, bytemuck::bytes_of(&uniforms));
        self.meshes.prepare(device, queue, &scene.meshes);
        self.ghosts.prepare(device, queue, &scene.ghosts);
        self.lines.prepare(device, queue, &scene.lines);
        self.points.prepare(device, queue, &scene.points);
        self.images.prepare(device, queue, &scene.images);
        let [r, g, b, a] = scene.background.map(f64::from);
        self.background = wgpu::Color { r, g, b, a };
    }

    /// What the last [`prepare`](Self::prepare) uploaded.
    pub fn counts(&self) -> DrawCounts {
        DrawCounts {
            mesh_triangles: self.meshes.triangles(),
            ghost_triangles: self.ghosts.triangles(),
            line_triangles: self.lines.triangles(),
            points: self.points.points(),
            images: self.images.images(),
        }
    }

    /// Records the pass drawing the prepared frame into `target` (cleared first). Panics in
    /// wgpu's validation if `target.samples` differs from [`samples`](Self::samples).
    pub fn render(&self, encoder: &mut wgpu::CommandEncoder, target: &RenderTarget) {
        let (view, resolve) = match &target.msaa {
            Some(msaa) => (msaa, Some(&target.resolved_view)),
            None => (&target.resolved_view, None),
        };
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("p2pt scene"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: resolve,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(self.background),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &target.depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        self.draw(&mut pass);
    }

    /// Draws the prepared frame into an open pass (whose attachments match the pipelines).
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        pass.set_bind_group(0, &self.frame_bind_group, &[]);
        self.meshes.draw(pass);
        self.points.draw(pass);
        self.images.draw(pass);
        self.lines.draw(pass);
        self.ghosts.draw(pass);
    }
}

fn image_bind_group_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("p2pt image plane"),
        entries: &texture_and_sampler_entries(),
    })
}

/// Bindings 0 and 1 of a group that samples one picture: the 2D texture and its filtering sampler
/// (image planes; the egui view's blit adds its uniforms after them).
pub(crate) fn texture_and_sampler_entries() -> [wgpu::BindGroupLayoutEntry; 2] {
    [
        wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Float { filterable: true },
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        },
        wgpu::BindGroupLayoutEntry {
            binding: 1,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
            count: None,
        },
    ]
}
