// Object pass: shaded colour, object-frame XYZ and instance id per pixel.
//
// Target 0 (Rgba8UnormSrgb): the shaded colour in linear RGB, the target encodes sRGB. Lambert
// shading: Lambert + ambient on the material's colour (its base colour times its sRGB texture,
// sampled by UV). PBR shading: `shade_pbr`, the metallic-roughness BRDF of brdf.wgsl on the
// surface material.wgsl reads. With the light rig on (`rig.mode.x` 1, lighting.wgsl) the
// environment and up to three punctual lights replace the frame's ambient and single light,
// through the same BRDF (`rig_diffuse` for Lambert, `rig_pbr` for PBR).
// Target 1 (Rgba32Uint): bitcast<u32> of the object-frame XYZ (metres) of the surface point whose
// projection is the pixel centre, in r, g, b, and the instance id in a. Float targets are not
// renderable on GL, so floats travel as their bits.
//
// Shadows (when `frame.shadow.x` is 1): `vs_shadow` renders the objects' depth along the light
// into a shadow map first; shading multiplies the directional term by the light reaching the
// point (`light_reaching`). With shadows off that factor is exactly 1.
//
// Entry points: `fs_main` writes both targets in one single-sample pass (the default).
// With anti-aliasing on, `fs_ids` writes the XYZ + id target alone in the single-sample pass and
// `fs_color` writes target 0 alone in a separate multisampled pass, resolved to one colour
// per pixel; both shade exactly as `fs_main` does.
//
// The location field must be exact at pixel centres: no multisampling on this pass, ever. The
// rasteriser's interpolated position drifts from the pixel's ray by its sub-pixel snapping, and
// on faces seen at grazing angles by much more; so the fragment intersects the exact ray through
// its pixel centre with its triangle. Vertices are not shared between triangles, so every vertex
// carries its triangle's three corners, flat-interpolated: they are exact whichever vertex
// provokes them. The rasteriser snaps vertices to its sub-pixel grid, so a pixel centre can lie
// a fraction of a snapping step outside the triangle that covers it; on a face seen edge-on that
// step is long in 3D. There the location field takes the point of the ray nearest the
// triangle's edges: on the ray, and off the surface by no more than the snapping step.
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
    // Camera coordinates to the shadow map's clip coordinates (an orthographic view along the
    // light).
    light_clip_from_camera: mat4x4<f32>,
    // (on: 1 or 0, depth bias in shadow-map depth units, one texel in shadow-map UV, normal
    // offset in metres).
    shadow: vec4<f32>,
};

struct Object {
    // Object coordinates to camera coordinates: the pose [R | t].
    camera_from_object: mat4x4<f32>,
    // Camera coordinates to object coordinates, rotation only (R^T), as columns.
    object_from_camera_rotation: mat3x3<f32>,
    // The camera centre in object coordinates: -R^T t.
    camera_centre_in_object: vec4<f32>,
    // Per-channel factor on the material colours of this instance (colour jitter), linear RGB
    // (w unused).
    albedo_scale: vec4<f32>,
    // 1-based instance id written to the id target.
    instance_id: u32,
    // 1: the id target's r holds the triangle index (a visibility buffer for cameras with lens
    // distortion, see docs/cameras.md) instead of the X bits; 0: XYZ as above.
    triangle_ids: u32,
    _pad1: u32,
    _pad2: u32,
};

@group(0) @binding(0) var<uniform> frame: Frame;
// Depth of the objects seen along the light (1 x 1 and unused while shadows are off).
@group(0) @binding(1) var shadow_map: texture_depth_2d;
@group(0) @binding(2) var shadow_sampler: sampler_comparison;
@group(1) @binding(0) var<uniform> object: Object;
// Group 2, the material, is declared in material.wgsl.

struct VertexOutput {
    @builtin(position) clip_position: vec4<f32>,
    @location(0) point_in_object: vec3<f32>,
    @location(1) normal_in_camera: vec3<f32>,
    @location(2) uv: vec2<f32>,
    // The triangle's corners in object coordinates.
    @location(3) @interpolate(flat) corner_a: vec3<f32>,
    @location(4) @interpolate(flat) corner_b: vec3<f32>,
    @location(5) @interpolate(flat) corner_c: vec3<f32>,
    @location(6) point_in_camera: vec3<f32>,
    // The index of the triangle in its model's vertex buffer (three vertices per triangle).
    @location(7) @interpolate(flat) triangle: u32,
    // The triangle's tangent (direction of increasing u) in camera coordinates; w is the
    // bitangent's handedness (material.wgsl).
    @location(8) @interpolate(flat) tangent_in_camera: vec4<f32>,
};

@vertex
fn vs_main(
    @location(0) position_in_object: vec3<f32>,
    @location(1) normal_in_object: vec3<f32>,
    @location(2) uv: vec2<f32>,
    @location(3) corner_a: vec3<f32>,
    @location(4) corner_b: vec3<f32>,
    @location(5) corner_c: vec3<f32>,
    @builtin(vertex_index) vertex_index: u32,
    @location(6) tangent_in_object: vec4<f32>,
) -> VertexOutput {
    var out: VertexOutput;
    let point_in_camera = object.camera_from_object * vec4<f32>(position_in_object, 1.0);
    out.clip_position = frame.clip_from_camera * point_in_camera;
    out.point_in_object = position_in_object;
    out.normal_in_camera = (object.camera_from_object * vec4<f32>(normal_in_object, 0.0)).xyz;
    out.uv = uv;
    out.corner_a = corner_a;
    out.corner_b = corner_b;
    out.corner_c = corner_c;
    out.point_in_camera = point_in_camera.xyz;
    out.triangle = vertex_index / 3u;
    out.tangent_in_camera = vec4<f32>(
        (object.camera_from_object * vec4<f32>(tangent_in_object.xyz, 0.0)).xyz,
        tangent_in_object.w,
    );
    return out;
}

// The shadow pass: depth along the light only.
@vertex
fn vs_shadow(
    @location(0) position_in_object: vec3<f32>,
) -> @builtin(position) vec4<f32> {
    let point_in_camera = object.camera_from_object * vec4<f32>(position_in_object, 1.0);
    return frame.light_clip_from_camera * point_in_camera;
}

// Whether the renderer draws the directional light's shadows (`[render] shadows`); a frame
// may still have them off (`frame.shadow.x`). A pipeline constant for the reason of
// `rig_lighting` below: without it every fragment would pay for the 3 x 3 shadow-map lookups.
override shadows: bool = false;

// The fraction of the directional light reaching `point_in_camera` (camera coordinates, with
// the unit shading `normal`): 1 while shadows are off or outside the shadow map, else the mean
// of 3 x 3 filtered depth comparisons around it, from a point moved off the surface along the
// normal against self-shadowing.
fn light_reaching(point_in_camera: vec3<f32>, normal: vec3<f32>) -> f32 {
    if (!shadows || frame.shadow.x == 0.0) {
        return 1.0;
    }
    let p = point_in_camera + normal * frame.shadow.w;
    let clip = frame.light_clip_from_camera * vec4<f32>(p, 1.0);
    let ndc = clip.xyz / clip.w;
    let uv = vec2<f32>(ndc.x * 0.5 + 0.5, 0.5 - ndc.y * 0.5);
    if (any(uv < vec2<f32>(0.0)) || any(uv > vec2<f32>(1.0)) || ndc.z < 0.0 || ndc.z > 1.0) {
        return 1.0;
    }
    var lit = 0.0;
    for (var dy = -1; dy <= 1; dy++) {
        for (var dx = -1; dx <= 1; dx++) {
            let offset = vec2<f32>(f32(dx), f32(dy)) * frame.shadow.z;
            lit += textureSampleCompareLevel(
                shadow_map,
                shadow_sampler,
                uv + offset,
                ndc.z - frame.shadow.y,
            );
        }
    }
    return lit / 9.0;
}

// Whether the pipeline can shade through the light rig. The renderer builds its colour
// pipelines with this off and, once a frame uses the rig, again with it on: a software
// rasteriser runs both sides of a branch on a uniform (llvmpipe masks the lanes), so a frame
// without the rig would otherwise pay for the rig's environment, lights and occlusion.
override rig_lighting: bool = false;

struct FragmentOutput {
    @location(0) color: vec4<f32>,
    @location(1) xyz_and_id: vec4<u32>,
};

// The shaded colour, linear RGB, alpha 1: `shade_pbr` under PBR shading, else Lambert + ambient
// on the material's colour.
fn shade(in: VertexOutput, front_facing: bool) -> vec4<f32> {
    // Two-sided lighting: real CAD files wind their faces either way.
    var normal = normalize(in.normal_in_camera);
    if (!front_facing) {
        normal = -normal;
    }
    if (pbr_shading) {
        if (rig_lighting && rig.mode.x != 0.0) {
            return shade_pbr_rig(in, normal);
        }
        return shade_pbr(in, normal);
    }
    let texel = textureSample(base_color_texture, base_color_sampler, in.uv).rgb;
    let albedo = material.base_color.rgb * texel * object.albedo_scale.rgb;
    if (rig_lighting && rig.mode.x != 0.0) {
        // The light rig of lighting.wgsl: environment, punctual lights, ambient occlusion.
        let light = rig_diffuse(in.point_in_camera, normal, in.clip_position.xy, frame.intrinsics);
        return vec4<f32>(albedo * light, 1.0);
    }
    let lambert = max(dot(normal, frame.light_direction_in_camera.xyz), 0.0)
        * light_reaching(in.point_in_camera, normal);
    let shading = frame.ambient.rgb + frame.light_radiance.rgb * lambert;
    return vec4<f32>(albedo * shading, 1.0);
}

// Metallic-roughness shading (brdf.wgsl) of the material's surface (material.wgsl): the
// directional light through `brdf_punctual`, whose irradiance is pi times `light_radiance`
// (so that a white Lambertian facing the light renders at `light_radiance`, as Lambert shading
// does), and the uniform ambient radiance through `brdf_uniform_ambient`, times occlusion.
fn shade_pbr(in: VertexOutput, normal: vec3<f32>) -> vec4<f32> {
    let surface = material_surface(in.uv, in.point_in_object, normal, in.tangent_in_camera);
    let base_colour = surface.base_colour * object.albedo_scale.rgb;
    // The camera centre is the origin of camera coordinates.
    let v = normalize(-in.point_in_camera);
    let l = frame.light_direction_in_camera.xyz;
    let direct = brdf_punctual(surface.normal, v, l, base_colour, surface.metallic,
        surface.roughness) * (PI * light_reaching(in.point_in_camera, normal));
    let ambient = brdf_uniform_ambient(surface.normal, v, base_colour, surface.metallic,
        surface.roughness) * surface.occlusion;
    return vec4<f32>(frame.light_radiance.rgb * direct + frame.ambient.rgb * ambient, 1.0);
}

// Metallic-roughness shading (brdf.wgsl) of the material's surface (material.wgsl) under the
// light rig (lighting.wgsl's `rig_pbr`): the environment's diffuse and specular split-sum
// terms and the rig's punctual lights.
fn shade_pbr_rig(in: VertexOutput, normal: vec3<f32>) -> vec4<f32> {
    let surface = material_surface(in.uv, in.point_in_object, normal, in.tangent_in_camera);
    let base_colour = surface.base_colour * object.albedo_scale.rgb;
    let v = normalize(-in.point_in_camera);
    let radiance = rig_pbr(in.point_in_camera, normal, surface.normal, v, base_colour,
        surface.metallic, surface.roughness, surface.occlusion, in.clip_position.xy,
        frame.intrinsics);
    return vec4<f32>(radiance, 1.0);
}

// The object-frame point seen at the pixel centre, as bits, and the instance id.
fn location(in: VertexOutput) -> vec4<u32> {
    if (object.triangle_ids != 0u) {
        return vec4<u32>(in.triangle, 0u, 0u, object.instance_id);
    }
    return vec4<u32>(
        bitcast<vec3<u32>>(
            point_on_pixel_ray(in.corner_a, in.corner_b, in.corner_c, in.clip_position.xy),
        ),
        object.instance_id,
    );
}

@fragment
fn fs_main(in: VertexOutput, @builtin(front_facing) front_facing: bool) -> FragmentOutput {
    var out: FragmentOutput;
    out.color = shade(in, front_facing);
    out.xyz_and_id = location(in);
    return out;
}

// The XYZ + id target is attachment 0 of the anti-aliased frame's single-sample pass (a pass
// whose attachment 0 is absent does not clear attachment 1 on every backend).
@fragment
fn fs_ids(in: VertexOutput) -> @location(0) vec4<u32> {
    return location(in);
}

@fragment
fn fs_color(in: VertexOutput, @builtin(front_facing) front_facing: bool) -> @location(0) vec4<f32> {
    return shade(in, front_facing);
}

// A ray/plane hit counts as inside the triangle down to this barycentric coordinate: rounding,
// not snapping.
const INSIDE_BARYCENTRIC: f32 = -1e-4;

// The surface point on the ray through the pixel centre `pixel` (framebuffer coordinates,
// already at the centre) for the triangle (a, b, c): the ray's hit with the triangle where it
// hits it, else the point of the ray nearest the triangle's edges. Either lies on the ray, so it
// projects onto the pixel centre. Computed relative to the camera centre, where f32 keeps the
// most precision.
fn point_on_pixel_ray(a: vec3<f32>, b: vec3<f32>, c: vec3<f32>, pixel: vec2<f32>) -> vec3<f32> {
    let k = frame.intrinsics;
    let ray_in_camera = vec3<f32>((pixel.x - k.y) / k.x, (pixel.y - k.z) / k.x, 1.0);
    let ray = object.object_from_camera_rotation * ray_in_camera;
    let origin = object.camera_centre_in_object.xyz;
    let pa = a - origin;
    let pb = b - origin;
    let pc = c - origin;
    let normal = cross(pb - pa, pc - pa);
    let area2 = dot(normal, normal);
    let scale = dot(normal, pa) / dot(normal, ray);
    let hit = scale * ray;
    // Barycentric coordinates of the hit (NaN or infinite for a degenerate case, which fails
    // every comparison below and falls through).
    let wa = dot(cross(pc - pb, hit - pb), normal) / area2;
    let wb = dot(cross(pa - pc, hit - pc), normal) / area2;
    let wc = 1.0 - wa - wb;
    if (scale > 0.0 && wa >= INSIDE_BARYCENTRIC && wb >= INSIDE_BARYCENTRIC
        && wc >= INSIDE_BARYCENTRIC) {
        return origin + hit;
    }
    var best = nearest_on_ray_to_segment(ray, pa, pb);
    let from_bc = nearest_on_ray_to_segment(ray, pb, pc);
    if (from_bc.y < best.y) {
        best = from_bc;
    }
    let from_ca = nearest_on_ray_to_segment(ray, pc, pa);
    if (from_ca.y < best.y) {
        best = from_ca;
    }
    return origin + best.x * ray;
}

// For the ray s * ray (s >= 0, from the origin) and the segment p..q: the ray parameter s of the
// ray's point nearest the segment, and that point's squared distance from the segment.
fn nearest_on_ray_to_segment(ray: vec3<f32>, p: vec3<f32>, q: vec3<f32>) -> vec2<f32> {
    let e = q - p;
    let rr = dot(ray, ray);
    let re = dot(ray, e);
    let ee = dot(e, e);
    let rp = dot(ray, p);
    let ep = dot(e, p);
    let denominator = rr * ee - re * re;
    var t = 0.0;
    if (denominator > 1e-12 * rr * ee) {
        t = clamp((re * rp - rr * ep) / denominator, 0.0, 1.0);
    }
    let on_segment = p + t * e;
    let s = max(dot(on_segment, ray) / rr, 0.0);
    // The segment point nearest the chosen ray point, for the distance.
    let t_back = clamp(dot(s * ray - p, e) / max(ee, 1e-30), 0.0, 1.0);
    let d = s * ray - (p + t_back * e);
    return vec2<f32>(s, dot(d, d));
}
