// Object pass: shaded colour, object-frame XYZ and instance id per pixel.
//
// Target 0 (Rgba8UnormSrgb): Lambert + ambient in linear RGB; the target encodes sRGB.
// Target 1 (Rgba32Uint): bitcast<u32> of the interpolated object-frame XYZ (metres) in r, g, b and
// the instance id in a. Float targets are not renderable on GL, so floats travel as their bits.
// The location field must be exact at pixel centres: no multisampling on this pass, ever.

struct Frame {
    // Camera coordinates (OpenCV axes, metres) to clip coordinates.
    clip_from_camera: mat4x4<f32>,
    // Unit vector from the surface towards the light, camera coordinates (w unused).
    light_direction_in_camera: vec4<f32>,
    // Light colour times intensity, linear RGB (w unused).
    light_radiance: vec4<f32>,
    // Ambient light, linear RGB (w unused).
    ambient: vec4<f32>,
};

struct Object {
    // Object coordinates to camera coordinates: the pose [R | t].
    camera_from_object: mat4x4<f32>,
    // 1-based instance id written to the id target.
    instance_id: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
};

struct Material {
    // Diffuse colour, linear RGB (w unused).
    base_color: vec4<f32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(1) @binding(0) var<uniform> object: Object;
@group(2) @binding(0) var<uniform> material: Material;

struct VertexOutput {
    @builtin(position) clip_position: vec4<f32>,
    @location(0) point_in_object: vec3<f32>,
    @location(1) normal_in_camera: vec3<f32>,
};

@vertex
fn vs_main(
    @location(0) position_in_object: vec3<f32>,
    @location(1) normal_in_object: vec3<f32>,
) -> VertexOutput {
    var out: VertexOutput;
    let point_in_camera = object.camera_from_object * vec4<f32>(position_in_object, 1.0);
    out.clip_position = frame.clip_from_camera * point_in_camera;
    out.point_in_object = position_in_object;
    out.normal_in_camera = (object.camera_from_object * vec4<f32>(normal_in_object, 0.0)).xyz;
    return out;
}

struct FragmentOutput {
    @location(0) color: vec4<f32>,
    @location(1) xyz_and_id: vec4<u32>,
};

@fragment
fn fs_main(in: VertexOutput, @builtin(front_facing) front_facing: bool) -> FragmentOutput {
    var out: FragmentOutput;
    // Two-sided lighting: real CAD files wind their faces either way.
    var normal = normalize(in.normal_in_camera);
    if (!front_facing) {
        normal = -normal;
    }
    let lambert = max(dot(normal, frame.light_direction_in_camera.xyz), 0.0);
    let shading = frame.ambient.rgb + frame.light_radiance.rgb * lambert;
    out.color = vec4<f32>(material.base_color.rgb * shading, 1.0);
    out.xyz_and_id = vec4<u32>(bitcast<vec3<u32>>(in.point_in_object), object.instance_id);
    return out;
}
