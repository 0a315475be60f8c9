// Object pass: shaded colour, object-frame XYZ and instance id per pixel.
//
// Target 0 (Rgba8UnormSrgb): Lambert + ambient in linear RGB; the target encodes sRGB.
// Target 1 (Rgba32Uint): bitcast<u32> of the object-frame XYZ (metres) of the surface point whose
// projection is the pixel centre, in r, g, b, and the instance id in a. Float targets are not
// renderable on GL, so floats travel as their bits.
//
// The location field must be exact at pixel centres: no multisampling on this pass, ever. The
// rasteriser's interpolated position drifts from the pixel's ray by its sub-pixel snapping, and
// on faces seen at grazing angles by much more; so the fragment intersects the exact ray through
// its pixel centre with the triangle's plane (spanned by the screen derivatives of the position)
// and keeps the interpolated point only where that intersection is ill-conditioned.

struct Frame {
    // Camera coordinates (OpenCV axes, metres) to clip coordinates.
    clip_from_camera: mat4x4<f32>,
    // Unit vector from the surface towards the light, camera coordinates (w unused).
    light_direction_in_camera: vec4<f32>,
    // Light colour times intensity, linear RGB (w unused).
    light_radiance: vec4<f32>,
    // Ambient light, linear RGB (w unused).
    ambient: vec4<f32>,
    // (f_px, cx, cy, unused): the pinhole intrinsics.
    intrinsics: vec4<f32>,
};

struct Object {
    // Object coordinates to camera coordinates: the pose [R | t].
    camera_from_object: mat4x4<f32>,
    // Camera coordinates to object coordinates, rotation only (R^T), as columns.
    object_from_camera_rotation: mat3x3<f32>,
    // The camera centre in object coordinates: -R^T t.
    camera_centre_in_object: vec4<f32>,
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
    out.xyz_and_id = vec4<u32>(
        bitcast<vec3<u32>>(point_on_pixel_ray(in.point_in_object, in.clip_position.xy)),
        object.instance_id,
    );
    return out;
}

// The largest move from the interpolated point to the ray/plane hit, as a fraction of the
// point's distance from the camera, that is trusted.
const MAX_HIT_MOVE_OVER_DISTANCE: f32 = 1e-3;

// The point of the fragment's triangle plane on the ray through the pixel centre `pixel`
// (framebuffer coordinates, already at the centre), given the interpolated point.
fn point_on_pixel_ray(interpolated: vec3<f32>, pixel: vec2<f32>) -> vec3<f32> {
    let du = dpdxFine(interpolated);
    let dv = dpdyFine(interpolated);
    let plane_normal = cross(du, dv);
    let k = frame.intrinsics;
    let ray_in_camera = vec3<f32>((pixel.x - k.y) / k.x, (pixel.y - k.z) / k.x, 1.0);
    let ray = object.object_from_camera_rotation * ray_in_camera;
    let origin = object.camera_centre_in_object.xyz;
    let denominator = dot(plane_normal, ray);
    let scale = dot(plane_normal, interpolated - origin) / denominator;
    let hit = origin + scale * ray;
    // Ill-conditioned (degenerate triangle, a ray within the plane, derivatives of a face seen
    // edge-on at a silhouette): keep the interpolated point. A sound hit moves the point by a
    // sub-pixel step, far below 0.1% of its distance from the camera.
    let moved = length(hit - interpolated);
    let distance = length(interpolated - origin);
    if (!(moved <= MAX_HIT_MOVE_OVER_DISTANCE * distance)) {
        return interpolated;
    }
    return hit;
}
