//! The 3D view inside egui: an `egui_wgpu` paint callback that renders the [`Scene`] with the
//! same [`SceneRenderer`] as headless rendering into a target of the panel's pixel size (in
//! `prepare`, on egui's encoder), then copies it into egui's pass (in `paint`).

use std::sync::Arc;

use egui_wgpu::wgpu;

use crate::gpu::BlitUniforms;
use crate::render::{RenderTarget, SceneRenderer};
use crate::scene::{Scene, View};

/// GPU state of the 3D view, kept in egui-wgpu's callback resources.
struct ViewResources {
    renderer: SceneRenderer,
    target: Option<RenderTarget>,
    blit: wgpu::RenderPipeline,
    blit_layout: wgpu::BindGroupLayout,
    blit_bind_group: Option<wgpu::BindGroup>,
    blit_uniforms: wgpu::Buffer,
    sampler: wgpu::Sampler,
}

/// Installs the 3D view's pipelines in eframe's wgpu state (once, at start-up). `samples`: 1 or 4.
pub fn install(render_state: &egui_wgpu::RenderState, samples: u32) {
    let device = &render_state.device;
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("blit.wgsl"),
        source: wgpu::ShaderSource::Wgsl(crate::gpu::BLIT_WGSL.into()),
    });
    let [texture, sampler] = crate::render::texture_and_sampler_entries();
    let blit_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("p2pt blit"),
        entries: &[
            texture,
            sampler,
            wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            },
        ],
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("p2pt blit"),
        bind_group_layouts: &[Some(&blit_layout)],
        immediate_size: 0,
    });
    let blit = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("p2pt blit"),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[],
        },
        primitive: Default::default(),
        depth_stencil: None,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: render_state.target_format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    });
    let blit_uniforms = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("p2pt blit uniforms"),
        size: std::mem::size_of::<BlitUniforms>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let uniforms = BlitUniforms {
        encode: u32::from(!render_state.target_format.is_srgb()),
        pad: [0; 3],
    };
    render_state
        .queue
        .write_buffer(&blit_uniforms, 0, bytemuck::bytes_of(&uniforms));
    let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("p2pt blit"),
        ..Default::default()
    });
    let resources = ViewResources {
        renderer: SceneRenderer::new(device, if samples > 1 { 4 } else { 1 }),
        target: None,
        blit,
        blit_layout,
        blit_bind_group: None,
        blit_uniforms,
        sampler,
    };
    render_state.renderer.write().callback_resources.insert(resources);
}

/// One frame of the 3D view, for [`egui_wgpu::Callback::new_paint_callback`].
pub struct SceneCallback {
    /// What to draw.
    pub scene: Arc<Scene>,
    /// From where.
    pub view: View,
    /// The panel's size in physical pixels.
    pub size_px: [u32; 2],
}

impl SceneCallback {
    /// The egui shape painting `scene` from `view` into `rect` (`pixels_per_point` from the context).
    pub fn shape(scene: Arc<Scene>, view: View, rect: egui::Rect, pixels_per_point: f32) -> egui::Shape {
        let size_px = [
            (rect.width() * pixels_per_point).round().max(1.0) as u32,
            (rect.height() * pixels_per_point).round().max(1.0) as u32,
        ];
        egui::Shape::Callback(egui_wgpu::Callback::new_paint_callback(
            rect,
            Self { scene, view, size_px },
        ))
    }
}

impl egui_wgpu::CallbackTrait for SceneCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let Some(r) = resources.get_mut::<ViewResources>() else {
            return Vec::new();
        };
        if r.target.as_ref().is_none_or(|t| t.size != self.size_px) {
            let target = RenderTarget::new(device, self.size_px, r.renderer.samples());
            r.blit_bind_group = Some(device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("p2pt blit"),
                layout: &r.blit_layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::TextureView(target.view()),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: wgpu::BindingResource::Sampler(&r.sampler),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: r.blit_uniforms.as_entire_binding(),
                    },
                ],
            }));
            r.target = Some(target);
        }
        r.renderer.prepare(device, queue, &self.scene, &self.view);
        if let Some(target) = &r.target {
            r.renderer.render(encoder, target);
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(r) = resources.get::<ViewResources>() else {
            return;
        };
        let Some(bind_group) = &r.blit_bind_group else {
            return;
        };
        pass.set_pipeline(&r.blit);
        pass.set_bind_group(0, bind_group, &[]);
        pass.draw(0..3, 0..1);
    }
}
