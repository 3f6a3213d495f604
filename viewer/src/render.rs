//! The scene renderer: one wgpu pipeline per primitive kind (lit meshes, translucent ghosts,
//! ribbons, point sprites, image planes), fed each frame by a [`Scene`] and drawn into a
//! [`RenderTarget`] — the same code path inside egui and offscreen.

use wgpu::util::DeviceExt;

use crate::gpu::{FrameUniforms, ImageVertex, LineVertex, MeshVertex, PointInstance};
use crate::scene::{Scene, View};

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

/// The pipelines and buffers drawing a [`Scene`].
#[derive(Debug)]
pub struct SceneRenderer {
    samples: u32,
    uniforms: wgpu::Buffer,
    frame_bind_group: wgpu::BindGroup,
    image_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    mesh: wgpu::RenderPipeline,
    ghost: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    points: wgpu::RenderPipeline,
    images: wgpu::RenderPipeline,
    mesh_buffer: GrowingBuffer,
    ghost_buffer: GrowingBuffer,
    line_buffer: GrowingBuffer,
    point_buffer: GrowingBuffer,
    image_slots: Vec<ImageSlot>,
    image_count: usize,
    background: wgpu::Color,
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
        let image_layout = image_bind_group_layout(device);
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("p2pt image sampler"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let frame_only = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("p2pt frame only"),
            bind_group_layouts: &[Some(&frame_layout)],
            immediate_size: 0,
        });
        let with_image = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("p2pt frame + image"),
            bind_group_layouts: &[Some(&frame_layout), Some(&image_layout)],
            immediate_size: 0,
        });
        let module = |label, source: &str| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            })
        };
        let mesh_module = module("mesh.wgsl", crate::gpu::MESH_WGSL);
        let lines_module = module("lines.wgsl", crate::gpu::LINES_WGSL);
        let points_module = module("points.wgsl", crate::gpu::POINTS_WGSL);
        let images_module = module("images.wgsl", crate::gpu::IMAGES_WGSL);

        let pipeline = |label: &str,
                        layout: &wgpu::PipelineLayout,
                        module: &wgpu::ShaderModule,
                        buffer: wgpu::VertexBufferLayout<'_>,
                        blending: Blending,
                        cull: bool| {
            let (blend, write) = match blending {
                Blending::Opaque => (None, true),
                Blending::Blended => (Some(wgpu::BlendState::ALPHA_BLENDING), true),
                Blending::Translucent => (Some(wgpu::BlendState::ALPHA_BLENDING), false),
            };
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(layout),
                vertex: wgpu::VertexState {
                    module,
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
                    count: samples,
                    ..Default::default()
                },
                fragment: Some(wgpu::FragmentState {
                    module,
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
        };
        let vertex_layout =
            |stride: usize, attributes: &'static [wgpu::VertexAttribute], step_mode| wgpu::VertexBufferLayout {
                array_stride: stride as u64,
                step_mode,
                attributes,
            };
        let mesh_layout = || {
            vertex_layout(
                std::mem::size_of::<MeshVertex>(),
                &MeshVertex::ATTRIBUTES,
                wgpu::VertexStepMode::Vertex,
            )
        };
        // Meshes from URDFs and files do not all wind consistently: draw both faces.
        let mesh = pipeline(
            "p2pt meshes",
            &frame_only,
            &mesh_module,
            mesh_layout(),
            Blending::Opaque,
            false,
        );
        let ghost = pipeline(
            "p2pt ghosts",
            &frame_only,
            &mesh_module,
            mesh_layout(),
            Blending::Translucent,
            true,
        );
        let lines = pipeline(
            "p2pt lines",
            &frame_only,
            &lines_module,
            vertex_layout(
                std::mem::size_of::<LineVertex>(),
                &LineVertex::ATTRIBUTES,
                wgpu::VertexStepMode::Vertex,
            ),
            Blending::Blended,
            false,
        );
        let points = pipeline(
            "p2pt points",
            &frame_only,
            &points_module,
            vertex_layout(
                std::mem::size_of::<PointInstance>(),
                &PointInstance::ATTRIBUTES,
                wgpu::VertexStepMode::Instance,
            ),
            Blending::Opaque,
            false,
        );
        let images = pipeline(
            "p2pt images",
            &with_image,
            &images_module,
            vertex_layout(
                std::mem::size_of::<ImageVertex>(),
                &ImageVertex::ATTRIBUTES,
                wgpu::VertexStepMode::Vertex,
            ),
            Blending::Blended,
            false,
        );
        Self {
            samples,
            uniforms,
            frame_bind_group,
            image_layout,
            sampler,
            mesh,
            ghost,
            lines,
            points,
            images,
            mesh_buffer: GrowingBuffer::new("p2pt mesh vertices"),
            ghost_buffer: GrowingBuffer::new("p2pt ghost vertices"),
            line_buffer: GrowingBuffer::new("p2pt line vertices"),
            point_buffer: GrowingBuffer::new("p2pt point instances"),
            image_slots: Vec::new(),
            image_count: 0,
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
        self.mesh_buffer.upload(device, queue, &scene.meshes.vertices);
        self.ghost_buffer.upload(device, queue, &scene.ghosts.vertices);
        self.line_buffer.upload(device, queue, &scene.lines.vertices);
        self.point_buffer.upload(device, queue, &scene.points);
        let images: Vec<_> = scene.images.iter().filter(|i| i.is_valid()).collect();
        for (k, image) in images.iter().enumerate() {
            let size = [image.width, image.height];
            if self.image_slots.get(k).is_none_or(|s| s.size != size) {
                let slot = self.image_slot(device, size);
                if k < self.image_slots.len() {
                    self.image_slots[k] = slot;
                } else {
                    self.image_slots.push(slot);
                }
            }
            let Some(slot) = self.image_slots.get(k) else {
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
        self.image_count = images.len();
        let [r, g, b, a] = scene.background.map(f64::from);
        self.background = wgpu::Color { r, g, b, a };
    }

    fn image_slot(&self, device: &wgpu::Device, size: [u32; 2]) -> ImageSlot {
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
            layout: &self.image_layout,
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

    /// What the last [`prepare`](Self::prepare) uploaded.
    pub fn counts(&self) -> DrawCounts {
        DrawCounts {
            mesh_triangles: self.mesh_buffer.count / 3,
            ghost_triangles: self.ghost_buffer.count / 3,
            line_triangles: self.line_buffer.count / 3,
            points: self.point_buffer.count,
            images: self.image_count as u32,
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
        let mut vertices = |pipeline: &wgpu::RenderPipeline, buffer: &GrowingBuffer| {
            if let Some((slice, count)) = buffer.slice() {
                pass.set_pipeline(pipeline);
                pass.set_vertex_buffer(0, slice);
                pass.draw(0..count, 0..1);
            }
        };
        vertices(&self.mesh, &self.mesh_buffer);
        if let Some((slice, count)) = self.point_buffer.slice() {
            pass.set_pipeline(&self.points);
            pass.set_vertex_buffer(0, slice);
            pass.draw(0..6, 0..count);
        }
        if self.image_count > 0 {
            pass.set_pipeline(&self.images);
            for slot in self.image_slots.iter().take(self.image_count) {
                pass.set_bind_group(1, &slot.bind_group, &[]);
                pass.set_vertex_buffer(0, slot.vertices.slice(..));
                pass.draw(0..6, 0..1);
            }
        }
        let mut vertices = |pipeline: &wgpu::RenderPipeline, buffer: &GrowingBuffer| {
            if let Some((slice, count)) = buffer.slice() {
                pass.set_pipeline(pipeline);
                pass.set_vertex_buffer(0, slice);
                pass.draw(0..count, 0..1);
            }
        };
        vertices(&self.lines, &self.line_buffer);
        vertices(&self.ghost, &self.ghost_buffer);
    }
}

fn image_bind_group_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("p2pt image plane"),
        entries: &[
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
        ],
    })
}
