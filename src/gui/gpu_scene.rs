//! The 3D view drawn by the GPU through wgpu, in an egui paint callback: the
//! reconstruction's triangles, or its surfels as oriented discs, rendered with a depth
//! buffer into a texture of the view's size, which is then copied into the view's
//! rectangle of egui's frame. The pipelines are made once per window, the geometry's
//! buffers once per reconstruction; a frame sends only the camera, and a frame whose
//! camera and size did not change draws nothing again. Labels never come from here: the
//! CPU renderer ([`crate::geometry::render`]) stays what they are computed against.

use std::sync::{Arc, Weak};

use eframe::egui_wgpu::{self, wgpu};
use glam::{DAffine3, DMat4, DVec4};

use crate::model::{Intrinsics, Reconstruction, ReconstructionKind};

/// Surfaces nearer than this to the view's camera are clipped, metres.
const NEAR_M: f64 = 0.01;
/// Surfaces farther than this are clipped, metres.
const FAR_M: f64 = 1000.0;
/// Disc radius of points without one (point clouds), metres.
const POINT_RADIUS_M: f32 = 0.004;
/// Colour of geometry without colours (as the CPU view's).
const UNCOLOURED_RGB: [u8; 3] = [200, 200, 200];
/// The view's background (as the CPU view's).
const BACKGROUND_RGB: [u8; 3] = crate::gui::shading::BACKGROUND_RGB;
/// Format of the offscreen depth buffer.
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Format of the offscreen colour: the shaded colours as the CPU view writes them
/// (sRGB-encoded bytes), copied to egui's target with its own encoding.
const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

const SHADER: &str = r"
struct Camera {
    clip_from_world: mat4x4<f32>,
    forward_world: vec4<f32>,
};
@group(0) @binding(0) var<uniform> camera: Camera;

struct Shaded {
    @builtin(position) position: vec4<f32>,
    @location(0) color: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) disc: vec2<f32>,
};

@vertex
fn vs_mesh(
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
) -> Shaded {
    var out: Shaded;
    out.position = camera.clip_from_world * vec4<f32>(position, 1.0);
    out.color = color.rgb;
    out.normal = normal;
    out.disc = vec2<f32>(0.0, 0.0);
    return out;
}

@vertex
fn vs_surfel(
    @builtin(vertex_index) corner: u32,
    @location(0) centre: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) radius: f32,
    @location(3) color: vec4<f32>,
) -> Shaded {
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    let q = corners[corner];
    let helper = select(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), abs(normal.x) > 0.9);
    let tangent = normalize(cross(normal, helper));
    let bitangent = cross(normal, tangent);
    let world = centre + radius * (q.x * tangent + q.y * bitangent);
    var out: Shaded;
    out.position = camera.clip_from_world * vec4<f32>(world, 1.0);
    out.color = color.rgb;
    out.normal = normal;
    out.disc = q;
    return out;
}

@fragment
fn fs_shaded(in: Shaded) -> @location(0) vec4<f32> {
    if (dot(in.disc, in.disc) > 1.0) {
        discard;
    }
    let cosine = abs(dot(normalize(in.normal), camera.forward_world.xyz));
    return vec4<f32>(in.color * (0.3 + 0.7 * cosine), 1.0);
}

@group(0) @binding(0) var shaded: texture_2d<f32>;

struct Copied {
    @builtin(position) position: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_copy(@builtin(vertex_index) index: u32) -> Copied {
    let uv = vec2<f32>(f32((index << 1u) & 2u), f32(index & 2u));
    var out: Copied;
    out.position = vec4<f32>(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0, 0.0, 1.0);
    out.uv = uv;
    return out;
}

fn texel(uv: vec2<f32>) -> vec4<f32> {
    let size = vec2<f32>(textureDimensions(shaded));
    let pixel = min(vec2<i32>(uv * size), vec2<i32>(size) - vec2<i32>(1, 1));
    return textureLoad(shaded, pixel, 0);
}

@fragment
fn fs_copy_gamma(in: Copied) -> @location(0) vec4<f32> {
    return vec4<f32>(texel(in.uv).rgb, 1.0);
}

fn linear_from_srgb(c: vec3<f32>) -> vec3<f32> {
    let low = c / 12.92;
    let high = pow((c + 0.055) / 1.055, vec3<f32>(2.4));
    return select(high, low, c <= vec3<f32>(0.04045));
}

@fragment
fn fs_copy_linear(in: Copied) -> @location(0) vec4<f32> {
    return vec4<f32>(linear_from_srgb(texel(in.uv).rgb), 1.0);
}
";

/// The geometry's buffers on the GPU.
struct GeometryBuffers {
    /// The reconstruction they hold. Weak, so that a closed sequence's is freed; while
    /// this lives, no other reconstruction can take its address.
    source: Weak<Reconstruction>,
    /// Vertices (meshes) or one instance per surfel.
    vertices: wgpu::Buffer,
    /// Triangle indices (meshes).
    indices: Option<wgpu::Buffer>,
    /// Indices to draw, or surfel instances.
    count: u32,
}

/// The offscreen target, of the view's size.
struct Target {
    size_px: [u32; 2],
    color: wgpu::TextureView,
    depth: wgpu::TextureView,
    copy_bind_group: wgpu::BindGroup,
}

/// Everything the view keeps on the GPU, in egui's callback resources.
struct GpuSceneResources {
    mesh_pipeline: wgpu::RenderPipeline,
    surfel_pipeline: wgpu::RenderPipeline,
    copy_pipeline: wgpu::RenderPipeline,
    copy_layout: wgpu::BindGroupLayout,
    camera_buffer: wgpu::Buffer,
    camera_bind_group: wgpu::BindGroup,
    geometry: Option<GeometryBuffers>,
    target: Option<Target>,
    /// What the target holds: geometry key, camera and size (nothing is drawn again for
    /// the same).
    drawn: Option<(usize, [f32; 20], [u32; 2])>,
}

/// Makes the pipelines once for the window whose wgpu state is `render_state` (later
/// calls do nothing).
pub fn install(render_state: &egui_wgpu::RenderState) {
    let mut renderer = render_state.renderer.write();
    if renderer
        .callback_resources
        .get::<GpuSceneResources>()
        .is_some()
    {
        return;
    }
    let resources = GpuSceneResources::new(&render_state.device, render_state.target_format);
    renderer.callback_resources.insert(resources);
}

impl GpuSceneResources {
    fn new(device: &wgpu::Device, target_format: wgpu::TextureFormat) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("kpa 3D view"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let camera_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kpa 3D view camera"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let camera_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("kpa 3D view camera"),
            size: 80,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let camera_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("kpa 3D view camera"),
            layout: &camera_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: camera_buffer.as_entire_binding(),
            }],
        });
        let shaded_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("kpa 3D view shaded"),
            bind_group_layouts: &[Some(&camera_layout)],
            immediate_size: 0,
        });
        let mesh_attributes =
            wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Unorm8x4];
        let surfel_attributes = wgpu::vertex_attr_array![
            0 => Float32x3, 1 => Float32x3, 2 => Float32, 3 => Unorm8x4
        ];
        let shaded_pipeline = |entry: &str, layout: wgpu::VertexBufferLayout<'_>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry),
                layout: Some(&shaded_layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    buffers: &[Some(layout)],
                },
                primitive: wgpu::PrimitiveState::default(),
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: wgpu::StencilState::default(),
                    bias: wgpu::DepthBiasState::default(),
                }),
                multisample: wgpu::MultisampleState::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some("fs_shaded"),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: COLOR_FORMAT,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let mesh_pipeline = shaded_pipeline(
            "vs_mesh",
            wgpu::VertexBufferLayout {
                array_stride: MESH_VERTEX_BYTES as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &mesh_attributes,
            },
        );
        let surfel_pipeline = shaded_pipeline(
            "vs_surfel",
            wgpu::VertexBufferLayout {
                array_stride: SURFEL_BYTES as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &surfel_attributes,
            },
        );
        let copy_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kpa 3D view copy"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Float { filterable: false },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            }],
        });
        let copy_pipeline = copy_pipeline(device, &shader, &copy_layout, target_format);
        Self {
            mesh_pipeline,
            surfel_pipeline,
            copy_pipeline,
            copy_layout,
            camera_buffer,
            camera_bind_group,
            geometry: None,
            target: None,
            drawn: None,
        }
    }

    /// Uploads `reconstruction` unless its buffers are there.
    fn upload(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, scene: &GpuFrame) {
        if self
            .geometry
            .as_ref()
            .is_some_and(|g| std::ptr::eq(g.source.as_ptr(), Arc::as_ptr(&scene.reconstruction)))
        {
            return;
        }
        let reconstruction = &scene.reconstruction;
        // The old buffers go first: two big reconstructions need not fit at once.
        self.geometry = None;
        let buffer = |label: &str, bytes: &[u8], usage: wgpu::BufferUsages| {
            let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (bytes.len() as u64).max(4),
                usage: usage | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            queue.write_buffer(&buffer, 0, bytes);
            buffer
        };
        let geometry = if reconstruction.kind == ReconstructionKind::Mesh {
            let indices: Vec<u8> = reconstruction
                .triangles
                .iter()
                .flatten()
                .flat_map(|i| i.to_le_bytes())
                .collect();
            GeometryBuffers {
                source: Arc::downgrade(reconstruction),
                vertices: buffer(
                    "kpa mesh vertices",
                    &mesh_vertex_bytes(reconstruction),
                    wgpu::BufferUsages::VERTEX,
                ),
                indices: Some(buffer(
                    "kpa mesh indices",
                    &indices,
                    wgpu::BufferUsages::INDEX,
                )),
                count: u32::try_from(reconstruction.triangles.len() * 3).unwrap_or(u32::MAX),
            }
        } else {
            GeometryBuffers {
                source: Arc::downgrade(reconstruction),
                vertices: buffer(
                    "kpa surfels",
                    &surfel_bytes(reconstruction),
                    wgpu::BufferUsages::VERTEX,
                ),
                indices: None,
                count: u32::try_from(reconstruction.positions_m.len()).unwrap_or(u32::MAX),
            }
        };
        self.geometry = Some(geometry);
        self.drawn = None;
    }

    /// Makes the offscreen target `size_px` big unless it is.
    fn resize(&mut self, device: &wgpu::Device, size_px: [u32; 2]) {
        if self.target.as_ref().is_some_and(|t| t.size_px == size_px) {
            return;
        }
        let texture = |label: &str, format: wgpu::TextureFormat, usage: wgpu::TextureUsages| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width: size_px[0],
                        height: size_px[1],
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
                .create_view(&wgpu::TextureViewDescriptor::default())
        };
        let color = texture(
            "kpa 3D view colour",
            COLOR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
        );
        let depth = texture(
            "kpa 3D view depth",
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let copy_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("kpa 3D view copy"),
            layout: &self.copy_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::TextureView(&color),
            }],
        });
        self.target = Some(Target {
            size_px,
            color,
            depth,
            copy_bind_group,
        });
        self.drawn = None;
    }

    /// Draws the geometry into the target, unless it holds this very view.
    fn draw(&mut self, queue: &wgpu::Queue, encoder: &mut wgpu::CommandEncoder, scene: &GpuFrame) {
        let (Some(geometry), Some(target)) = (&self.geometry, &self.target) else {
            return;
        };
        let drawn = Some((scene.key, scene.camera, scene.size_px));
        if self.drawn == drawn {
            return;
        }
        let bytes: Vec<u8> = scene.camera.iter().flat_map(|v| v.to_le_bytes()).collect();
        queue.write_buffer(&self.camera_buffer, 0, &bytes);
        let [r, g, b] = BACKGROUND_RGB.map(|c| f64::from(c) / 255.0);
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("kpa 3D view"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &target.color,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a: 1.0 }),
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
        pass.set_bind_group(0, &self.camera_bind_group, &[]);
        pass.set_vertex_buffer(0, geometry.vertices.slice(..));
        if let Some(indices) = &geometry.indices {
            pass.set_pipeline(&self.mesh_pipeline);
            pass.set_index_buffer(indices.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..geometry.count, 0, 0..1);
        } else {
            pass.set_pipeline(&self.surfel_pipeline);
            pass.draw(0..6, 0..geometry.count);
        }
        drop(pass);
        self.drawn = drawn;
    }
}

/// The pipeline that copies the offscreen view into egui's frame, in its format.
fn copy_pipeline(
    device: &wgpu::Device,
    shader: &wgpu::ShaderModule,
    copy_layout: &wgpu::BindGroupLayout,
    target_format: wgpu::TextureFormat,
) -> wgpu::RenderPipeline {
    let copy_pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("kpa 3D view copy"),
        bind_group_layouts: &[Some(copy_layout)],
        immediate_size: 0,
    });
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("kpa 3D view copy"),
        layout: Some(&copy_pipeline_layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs_copy"),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            buffers: &[],
        },
        primitive: wgpu::PrimitiveState::default(),
        depth_stencil: None,
        multisample: wgpu::MultisampleState::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            // egui's target stores linear values where its format encodes sRGB.
            entry_point: Some(if target_format.is_srgb() {
                "fs_copy_linear"
            } else {
                "fs_copy_gamma"
            }),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: target_format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// Bytes of one mesh vertex: position, normal (f32 × 3 each), colour (RGBA bytes).
const MESH_VERTEX_BYTES: usize = 28;
/// Bytes of one surfel: centre, normal (f32 × 3 each), radius (f32), colour (RGBA).
const SURFEL_BYTES: usize = 32;

fn color_of(reconstruction: &Reconstruction, i: usize) -> [u8; 4] {
    let [r, g, b] = reconstruction
        .colors_rgb
        .as_ref()
        .and_then(|c| c.get(i).copied())
        .unwrap_or(UNCOLOURED_RGB);
    [r, g, b, 255]
}

fn mesh_vertex_bytes(reconstruction: &Reconstruction) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(reconstruction.positions_m.len() * MESH_VERTEX_BYTES);
    for (i, p) in reconstruction.positions_m.iter().enumerate() {
        let n = reconstruction
            .normals
            .get(i)
            .copied()
            .unwrap_or(glam::Vec3::Z);
        for v in p.to_array().into_iter().chain(n.to_array()) {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(&color_of(reconstruction, i));
    }
    bytes
}

fn surfel_bytes(reconstruction: &Reconstruction) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(reconstruction.positions_m.len() * SURFEL_BYTES);
    for (i, p) in reconstruction.positions_m.iter().enumerate() {
        let n = reconstruction
            .normals
            .get(i)
            .copied()
            .unwrap_or(glam::Vec3::Z);
        let radius_m = reconstruction
            .radii_m
            .as_ref()
            .and_then(|r| r.get(i).copied())
            .unwrap_or(POINT_RADIUS_M);
        for v in p
            .to_array()
            .into_iter()
            .chain(n.to_array())
            .chain([radius_m])
        {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.extend_from_slice(&color_of(reconstruction, i));
    }
    bytes
}

/// Clip coordinates (wgpu's: x right, y up, depth 0..1) from the world frame, for a
/// camera at `world_from_camera` (x right, y down, z forward) with intrinsics `k`: a
/// pixel centre lands where the CPU renderer puts it.
#[must_use]
pub fn clip_from_world(k: &Intrinsics, world_from_camera: &DAffine3) -> DMat4 {
    let (w, h) = (f64::from(k.width_px), f64::from(k.height_px));
    let depth_scale = FAR_M / (FAR_M - NEAR_M);
    // Rows: x_clip, y_clip, z_clip, w_clip as functions of camera (x, y, z, 1).
    let clip_from_camera = DMat4::from_cols(
        DVec4::new(2.0 * k.fx_px / w, 0.0, 0.0, 0.0),
        DVec4::new(0.0, -2.0 * k.fy_px / h, 0.0, 0.0),
        DVec4::new(
            2.0 * (k.cx_px + 0.5) / w - 1.0,
            1.0 - 2.0 * (k.cy_px + 0.5) / h,
            depth_scale,
            1.0,
        ),
        DVec4::new(0.0, 0.0, -depth_scale * NEAR_M, 0.0),
    );
    clip_from_camera * DMat4::from(world_from_camera.inverse())
}

/// One frame of the view: what to draw and from where.
pub struct GpuFrame {
    /// Which reconstruction (its address).
    key: usize,
    /// The reconstruction.
    reconstruction: Arc<Reconstruction>,
    /// Clip from world (column-major) and the camera's forward axis in the world frame.
    camera: [f32; 20],
    /// The view's size in pixels.
    size_px: [u32; 2],
}

impl GpuFrame {
    /// The frame of `reconstruction` seen from `world_from_camera` with intrinsics `k`
    /// (of the view's size in pixels).
    #[must_use]
    pub fn new(
        reconstruction: &Arc<Reconstruction>,
        k: &Intrinsics,
        world_from_camera: &DAffine3,
    ) -> Self {
        let clip = clip_from_world(k, world_from_camera)
            .as_mat4()
            .to_cols_array();
        let forward = (world_from_camera.matrix3 * glam::DVec3::Z).as_vec3();
        let mut camera = [0.0; 20];
        camera[..16].copy_from_slice(&clip);
        camera[16..19].copy_from_slice(&forward.to_array());
        Self {
            key: Arc::as_ptr(reconstruction) as usize,
            reconstruction: Arc::clone(reconstruction),
            camera,
            size_px: [k.width_px.max(1), k.height_px.max(1)],
        }
    }
}

impl egui_wgpu::CallbackTrait for GpuFrame {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen_descriptor: &egui_wgpu::ScreenDescriptor,
        egui_encoder: &mut wgpu::CommandEncoder,
        callback_resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(resources) = callback_resources.get_mut::<GpuSceneResources>() {
            resources.upload(device, queue, self);
            resources.resize(device, self.size_px);
            resources.draw(queue, egui_encoder, self);
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        render_pass: &mut wgpu::RenderPass<'static>,
        callback_resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(resources) = callback_resources.get::<GpuSceneResources>() else {
            return;
        };
        let Some(target) = &resources.target else {
            return;
        };
        render_pass.set_pipeline(&resources.copy_pipeline);
        render_pass.set_bind_group(0, &target.copy_bind_group, &[]);
        render_pass.draw(0..3, 0..1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_coordinates_put_a_point_at_the_pixel_the_intrinsics_project_it_to() {
        let k = crate::gui::orbit::OrbitCamera::intrinsics(640, 480);
        let world_from_camera = DAffine3::from_rotation_translation(
            glam::DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -0.2, 0.1),
            glam::DVec3::new(0.5, -0.2, 1.0),
        );
        let point = glam::DVec3::new(0.7, 0.1, 3.0);
        let in_camera = world_from_camera.inverse().transform_point3(point);
        let pixel = k.project(in_camera).unwrap();
        let clip = clip_from_world(&k, &world_from_camera) * point.extend(1.0);
        let ndc = clip / clip.w;
        // Pixel centre u lies at NDC x = (u + 0.5) / width × 2 − 1; v downwards.
        let u = (ndc.x + 1.0) * 0.5 * 640.0 - 0.5;
        let v = (1.0 - ndc.y) * 0.5 * 480.0 - 0.5;
        assert!(
            (u - pixel.x).abs() < 1e-9 && (v - pixel.y).abs() < 1e-9,
            "{u} {v} {pixel}"
        );
        assert!(ndc.z > 0.0 && ndc.z < 1.0);
        // Depth grows with distance and is 0 on the near plane.
        let near = clip_from_world(&k, &DAffine3::IDENTITY) * DVec4::new(0.0, 0.0, NEAR_M, 1.0);
        assert!((near.z / near.w).abs() < 1e-9);
    }
}
