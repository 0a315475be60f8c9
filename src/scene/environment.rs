//! The environment around a sample's objects (`[environment]`): a procedural room or street,
//! drawn per sample and rendered with the sample's camera, so that floor lines, wall edges and
//! the horizon carry the sample's true perspective.
//!
//! Frames. The *group frame* is the objects' frame (one object: its own frame; several: the
//! layout's, `crate::scene::layout`): +y up, the objects resting on the plane
//! `y = -group_dims.y / 2`. The *environment frame* stands on that plane: origin below the
//! group's centre, +y up, turned about +y by the drawn yaw. Walls, roads and sidewalks are
//! axis-aligned in it. The mesh is built in the group frame, so it renders with the
//! sample's `camera_from_group`.
//!
//! Guarantee: no part of the environment lies between the camera and an object. Both the
//! camera and every object's box stand inside the room's (convex) box at least
//! [`MIN_MARGIN_M`] from every wall, and nothing is mounted further than [`MAX_INSET_M`] in
//! front of a wall; streets are flat (road, sidewalks and verges in one plane). So the
//! renderer may draw the environment behind the objects in a pass of its own and the
//! location field, mask and depth stay the objects' alone.
//!
//! Draws: [`ENVIRONMENT_DRAWS`] values per sample, always, in the order of
//! [`Environment::sample`], after every other draw of the sample.

use std::sync::Arc;

use image::{Rgb, RgbImage, Rgba, RgbaImage};
use nalgebra::{Rotation3, Vector2, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::camera::{Intrinsics, Pose};
use crate::mesh::color::{srgb_decode_table, srgb_encode};
use crate::mesh::{Material, Mesh, Texture};
use crate::scene::distribution::unit;
use crate::scene::spec::{EnvironmentKind, EnvironmentSpec};

/// Values each sample draws for its environment, whatever the kind (none draws nothing).
pub const ENVIRONMENT_DRAWS: usize = 26;

/// The smallest `environment.margin_m` allowed: the camera and the objects keep at least this
/// much room to every wall, more than anything is mounted in front of one.
pub const MIN_MARGIN_M: f64 = 0.1;

/// The camera must stand at least this high above the floor or ground, metres; lower views are
/// drawn again.
pub const MIN_CAMERA_HEIGHT_M: f64 = 0.05;

/// The most anything (baseboard, window, door) stands in front of its wall, metres.
pub const MAX_INSET_M: f64 = 0.03;

/// Headroom kept between the camera or the objects and the room's wall tops, metres.
const HEADROOM_M: f64 = 0.3;

/// Half the side of the street's ground, metres: it ends there, below the horizon.
const GROUND_HALF_SIDE_M: f64 = 150.0;

/// Length of one dash period of the road's centre line, metres.
const DASH_PERIOD_M: f64 = 6.0;

/// Side of the generated textures, texels.
const TEXTURE_PX: u32 = 256;

/// What was drawn for a sample's environment, as its annotation records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvironmentRecord {
    /// `room` or `ground`.
    pub kind: EnvironmentKind,
    /// Size of the room, or width of the road, along the environment's x and z axes, metres
    /// (the road's z size is its whole length).
    pub size_m: [f64; 2],
    /// Height of the walls, metres; 0 for a street.
    pub wall_height_m: f64,
    /// Whether the room has a ceiling.
    pub ceiling: bool,
    /// Yaw of the environment against the objects' group, degrees.
    pub yaw_deg: f64,
    /// The floor's (or road verge's) material: `planks`, `tiles`, `carpet`, `concrete`, `grass`.
    pub floor: String,
    /// Windows in the room's walls.
    pub windows: u32,
    /// Whether a wall holds a door.
    pub door: bool,
    /// Height of the camera above the floor or ground, metres.
    pub camera_height_m: f64,
}

/// A sampled environment: its mesh (group frame) and, where the sky shows, the sky.
#[derive(Clone, Debug)]
pub struct Environment {
    /// Floor, walls, ... in the group frame, metres; triangles face the inside.
    pub mesh: Mesh,
    /// The sky behind it, where it has no ceiling.
    pub sky: Option<Sky>,
    /// What was drawn.
    pub record: EnvironmentRecord,
}

/// A sky gradient from the horizon to the zenith, sRGB 8-bit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sky {
    /// Colour at the horizon.
    pub horizon: [u8; 3],
    /// Colour straight up.
    pub zenith: [u8; 3],
}

/// The values drawn for one sample, in draw order.
struct Draws([f64; ENVIRONMENT_DRAWS]);

impl Draws {
    fn take(rng: &mut (impl Rng + ?Sized)) -> Self {
        Self(std::array::from_fn(|_| unit(rng)))
    }
}

// Indices into the draws.
const YAW: usize = 0;
const MARGINS: usize = 1; // 4: -x, +x, -z, +z
const WALL_HEIGHT: usize = 5;
const CEILING: usize = 6;
const FLOOR_KIND: usize = 7;
const FLOOR_TINT: usize = 8;
const FLOOR_SCALE: usize = 9;
const WALL_COLOUR: usize = 10; // 3: hue, saturation, value
const BASEBOARD: usize = 13;
const WINDOWS: usize = 14; // 4 coins
const WINDOW_PLACES: usize = 18; // 4 positions
const DOOR: usize = 22;
const DOOR_WALL: usize = 23;
const DOOR_PLACE: usize = 24;
const TEXTURE_SEED: usize = 25;

impl Environment {
    /// Whether a camera at `camera_from_group` stands high enough above the floor of a group of
    /// box `group_dims` for an environment of `spec` ([`MIN_CAMERA_HEIGHT_M`]); always true
    /// without one.
    pub fn camera_allowed(
        spec: &EnvironmentSpec,
        camera_from_group: &Pose,
        group_dims: &Vector3<f64>,
    ) -> bool {
        spec.kind == EnvironmentKind::None
            || camera_height_m(camera_from_group, group_dims) >= MIN_CAMERA_HEIGHT_M
    }

    /// Draws the environment of one sample: [`ENVIRONMENT_DRAWS`] values from `rng` unless the
    /// kind is `none`, which draws nothing and has none.
    pub fn sample(
        spec: &EnvironmentSpec,
        rng: &mut (impl Rng + ?Sized),
        camera_from_group: &Pose,
        group_dims: &Vector3<f64>,
    ) -> Option<Self> {
        Self::sample_around(spec, rng, camera_from_group, group_dims, &[])
    }

    /// [`Environment::sample`] for a room that also holds `also_inside` (group-frame points,
    /// e.g. the footprint corners of `[distractors]`): they join the group's footprint and the
    /// camera in the box the walls keep their margins from. The draws are the same.
    pub fn sample_around(
        spec: &EnvironmentSpec,
        rng: &mut (impl Rng + ?Sized),
        camera_from_group: &Pose,
        group_dims: &Vector3<f64>,
        also_inside: &[Vector3<f64>],
    ) -> Option<Self> {
        if spec.kind == EnvironmentKind::None {
            return None;
        }
        let d = Draws::take(rng);
        let yaw_deg = spec.yaw_deg.lerp(d.0[YAW]);
        let frame = EnvironmentFrame::new(yaw_deg.to_radians(), group_dims);
        let camera = frame.environment_from_group(&camera_centre(camera_from_group));
        let footprint: Vec<Vector2<f64>> = [(-1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (1.0, -1.0)]
            .iter()
            .map(|&(sx, sz)| {
                let corner = Vector3::new(
                    sx * group_dims.x / 2.0,
                    -group_dims.y / 2.0,
                    sz * group_dims.z / 2.0,
                );
                let p = frame.environment_from_group(&corner);
                Vector2::new(p.x, p.z)
            })
            .collect();
        let margins: [f64; 4] = std::array::from_fn(|k| spec.margin_m.lerp(d.0[MARGINS + k]));
        let mut builder = MeshBuilder::new(frame, d.0[TEXTURE_SEED]);
        let (record, sky) = match spec.kind {
            EnvironmentKind::Room => {
                let mut points = footprint.clone();
                points.push(Vector2::new(camera.x, camera.z));
                points.extend(also_inside.iter().map(|p| {
                    let q = frame.environment_from_group(p);
                    Vector2::new(q.x, q.z)
                }));
                let room = Bounds::of(&points).grown(margins);
                build_room(
                    &mut builder,
                    spec,
                    &d,
                    room,
                    camera.y,
                    group_dims.y,
                    yaw_deg,
                )
            }
            EnvironmentKind::Ground => {
                let road = Bounds::of(&footprint).grown(margins);
                build_street(&mut builder, &d, road, camera.y, yaw_deg)
            }
            EnvironmentKind::None => return None,
        };
        Some(Self {
            mesh: builder.mesh,
            sky,
            record,
        })
    }
}

/// The camera centre in the group frame, `-R^T t`.
fn camera_centre(camera_from_group: &Pose) -> Vector3<f64> {
    -(camera_from_group.rotation.inverse() * camera_from_group.translation)
}

/// Height of the camera above the group's floor plane.
fn camera_height_m(camera_from_group: &Pose, group_dims: &Vector3<f64>) -> f64 {
    camera_centre(camera_from_group).y + group_dims.y / 2.0
}

/// The environment frame: on the floor plane below the group's centre, turned by `yaw`.
#[derive(Clone, Copy)]
struct EnvironmentFrame {
    group_from_environment: Rotation3<f64>,
    floor_y: f64,
}

impl EnvironmentFrame {
    fn new(yaw_rad: f64, group_dims: &Vector3<f64>) -> Self {
        Self {
            group_from_environment: Rotation3::from_axis_angle(&Vector3::y_axis(), yaw_rad),
            floor_y: -group_dims.y / 2.0,
        }
    }

    /// A group-frame point in the environment frame.
    fn environment_from_group(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.group_from_environment.inverse() * Vector3::new(p.x, p.y - self.floor_y, p.z)
    }

    /// An environment-frame point in the group frame.
    fn group_from_environment_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let q = self.group_from_environment * p;
        Vector3::new(q.x, q.y + self.floor_y, q.z)
    }
}

/// An axis-aligned rectangle of the floor plane, environment frame: x and z bounds.
#[derive(Clone, Copy, Debug)]
struct Bounds {
    x: [f64; 2],
    z: [f64; 2],
}

impl Bounds {
    fn of(points: &[Vector2<f64>]) -> Self {
        let mut b = Self {
            x: [f64::INFINITY, f64::NEG_INFINITY],
            z: [f64::INFINITY, f64::NEG_INFINITY],
        };
        for p in points {
            b.x = [b.x[0].min(p.x), b.x[1].max(p.x)];
            b.z = [b.z[0].min(p.y), b.z[1].max(p.y)];
        }
        b
    }

    /// Grown by `[-x, +x, -z, +z]`.
    fn grown(self, by: [f64; 4]) -> Self {
        Self {
            x: [self.x[0] - by[0], self.x[1] + by[1]],
            z: [self.z[0] - by[2], self.z[1] + by[3]],
        }
    }
}

/// Builds the environment mesh in the group frame from quads given in the environment frame.
struct MeshBuilder {
    frame: EnvironmentFrame,
    mesh: Mesh,
    texture_seed: u64,
}

impl MeshBuilder {
    fn new(frame: EnvironmentFrame, seed_draw: f64) -> Self {
        Self {
            frame,
            mesh: Mesh::default(),
            texture_seed: (seed_draw * 2f64.powi(53)) as u64,
        }
    }

    fn material(&mut self, name: &str, base_color: [f32; 3], texture: Option<RgbaImage>) -> u32 {
        self.mesh.materials.push(Material {
            name: name.to_owned(),
            base_color,
            base_color_texture: texture.map(|image| Texture {
                name: format!("environment/{name}"),
                image: Arc::new(image),
            }),
            ..Default::default()
        });
        (self.mesh.materials.len() - 1) as u32
    }

    /// A quad `p0 p1 p2 p3` (environment frame) facing `(p1 - p0) x (p3 - p0)`, with the texture
    /// coordinates of the corners.
    fn quad(&mut self, corners: [Vector3<f64>; 4], uvs: [[f64; 2]; 4], material: u32) {
        let normal_env = (corners[1] - corners[0]).cross(&(corners[3] - corners[0]));
        let normal = (self.frame.group_from_environment * normal_env).normalize();
        let first = self.mesh.positions.len() as u32;
        for (corner, uv) in corners.iter().zip(uvs) {
            let p = self.frame.group_from_environment_point(corner);
            self.mesh
                .positions
                .push([p.x as f32, p.y as f32, p.z as f32]);
            self.mesh
                .normals
                .push([normal.x as f32, normal.y as f32, normal.z as f32]);
            self.mesh.uvs.push([uv[0] as f32, uv[1] as f32]);
        }
        self.mesh.triangles.push([first, first + 1, first + 2]);
        self.mesh.triangles.push([first, first + 2, first + 3]);
        self.mesh.triangle_materials.extend([material, material]);
    }

    /// A horizontal rectangle at height `y` facing up (or down), texture tiled every
    /// `tile_m` metres.
    fn horizontal(&mut self, b: Bounds, y: f64, up: bool, tile_m: [f64; 2], material: u32) {
        let p = |x: f64, z: f64| Vector3::new(x, y, z);
        let uv = |x: f64, z: f64| [x / tile_m[0], z / tile_m[1]];
        let ([x0, x1], [z0, z1]) = (b.x, b.z);
        if up {
            self.quad(
                [p(x0, z0), p(x0, z1), p(x1, z1), p(x1, z0)],
                [uv(x0, z0), uv(x0, z1), uv(x1, z1), uv(x1, z0)],
                material,
            );
        } else {
            self.quad(
                [p(x0, z0), p(x1, z0), p(x1, z1), p(x0, z1)],
                [uv(x0, z0), uv(x1, z0), uv(x1, z1), uv(x0, z1)],
                material,
            );
        }
    }

    /// A vertical rectangle over the floor segment `a -> b`, from height `y0` to `y1`, facing
    /// `(-dz, 0, dx)` of the segment's direction (the room's inside for walls listed
    /// counter-clockwise seen from below), moved `inset` along that normal.
    fn vertical(
        &mut self,
        a: Vector2<f64>,
        b: Vector2<f64>,
        y: [f64; 2],
        inset: f64,
        tile_m: f64,
        material: u32,
    ) {
        let direction = b - a;
        let length = direction.norm();
        let n = Vector2::new(-direction.y, direction.x) / length * inset;
        let (a, b) = (a + n, b + n);
        let p = |q: Vector2<f64>, h: f64| Vector3::new(q.x, h, q.y);
        self.quad(
            [p(a, y[0]), p(b, y[0]), p(b, y[1]), p(a, y[1])],
            [
                [0.0, -y[0] / tile_m],
                [length / tile_m, -y[0] / tile_m],
                [length / tile_m, -y[1] / tile_m],
                [0.0, -y[1] / tile_m],
            ],
            material,
        );
    }

    fn seed(&self, salt: u64) -> u64 {
        mix(self.texture_seed ^ mix(salt))
    }
}

/// Builds the room and returns its record; the sky shows where there is no ceiling.
fn build_room(
    builder: &mut MeshBuilder,
    spec: &EnvironmentSpec,
    d: &Draws,
    room: Bounds,
    camera_height_m: f64,
    group_height_m: f64,
    yaw_deg: f64,
) -> (EnvironmentRecord, Option<Sky>) {
    let d = &d.0;
    let drawn_height = spec.wall_height_m.lerp(d[WALL_HEIGHT]);
    let needed = camera_height_m.max(group_height_m) + HEADROOM_M;
    let ceiling = d[CEILING] < spec.ceiling_probability && drawn_height >= needed;
    let height = drawn_height.max(needed);

    let (floor_name, floor_texture, floor_tile_m) = floor_material(d, builder.seed(1));
    let floor = builder.material(floor_name, [1.0; 3], Some(floor_texture));
    builder.horizontal(room, 0.0, true, [floor_tile_m; 2], floor);

    let wall_colour = hsv_to_linear(
        d[WALL_COLOUR] * 360.0,
        0.04 + 0.22 * d[WALL_COLOUR + 1] * d[WALL_COLOUR + 1],
        0.62 + 0.33 * d[WALL_COLOUR + 2],
    );
    let wall_texture = plaster_texture(builder.seed(2));
    let wall = builder.material("wall", wall_colour, Some(wall_texture));
    let white = builder.material("trim", [0.8, 0.8, 0.78], None);
    let wood = builder.material(
        "wood trim",
        [1.0; 3],
        Some(planks_texture(builder.seed(3), 0.3, 6)),
    );
    let glass = builder.material("glass", [0.62, 0.74, 0.86], None);
    if ceiling {
        let ceiling_material = builder.material("ceiling", [0.82, 0.82, 0.8], None);
        builder.horizontal(room, height, false, [1.0, 1.0], ceiling_material);
    }
    let ([x0, x1], [z0, z1]) = (room.x, room.z);
    // Counter-clockwise seen from below, so that (-dz, dx) points inside.
    let walls = [
        (Vector2::new(x0, z1), Vector2::new(x0, z0)),
        (Vector2::new(x0, z0), Vector2::new(x1, z0)),
        (Vector2::new(x1, z0), Vector2::new(x1, z1)),
        (Vector2::new(x1, z1), Vector2::new(x0, z1)),
    ];
    let baseboard_material = if d[BASEBOARD] < 0.6 { white } else { wood };
    let baseboard_height = 0.07 + 0.05 * d[BASEBOARD];
    let door_wall = ((d[DOOR_WALL] * 4.0) as usize).min(3);
    let has_door = d[DOOR] < spec.door_probability && height >= 2.3;
    let mut windows = 0;
    for (k, &(a, b)) in walls.iter().enumerate() {
        builder.vertical(a, b, [0.0, height], 0.0, 1.0, wall);
        // The baseboard: its face and its top.
        let inset = MAX_INSET_M / 2.0;
        builder.vertical(
            a,
            b,
            [0.0, baseboard_height],
            inset,
            1.0,
            baseboard_material,
        );
        let along = (b - a).normalize();
        let inward = Vector2::new(-along.y, along.x);
        let top = |p: Vector2<f64>| Vector3::new(p.x, baseboard_height, p.y);
        builder.quad(
            [
                top(a),
                top(a + inward * inset),
                top(b + inward * inset),
                top(b),
            ],
            [[0.0, 0.0], [0.0, 0.1], [1.0, 0.1], [1.0, 0.0]],
            baseboard_material,
        );
        let length = (b - a).norm();
        if has_door && k == door_wall {
            let width = 0.9_f64.min(length - 0.4);
            if width > 0.5 {
                let start = 0.2 + (length - 0.4 - width) * d[DOOR_PLACE];
                let p0 = a + along * start;
                let p1 = p0 + along * width;
                let frame_m = 0.07;
                builder.vertical(
                    p0 - along * frame_m,
                    p1 + along * frame_m,
                    [0.0, 2.05 + frame_m],
                    MAX_INSET_M * 2.0 / 3.0,
                    1.0,
                    white,
                );
                let leaf = if d[BASEBOARD] < 0.6 { wood } else { white };
                builder.vertical(p0, p1, [0.0, 2.05], MAX_INSET_M, 2.0, leaf);
            }
            continue;
        }
        let window_height = 1.3_f64.min(height - 1.3);
        let width = 1.4_f64.min(0.6 * length);
        if d[WINDOWS + k] < spec.window_probability && window_height >= 0.6 && width >= 0.5 {
            windows += 1;
            let start = (length - width) * (0.15 + 0.7 * d[WINDOW_PLACES + k]);
            let p0 = a + along * start;
            let p1 = p0 + along * width;
            let sill = 0.9;
            builder.vertical(
                p0,
                p1,
                [sill, sill + window_height],
                MAX_INSET_M * 2.0 / 3.0,
                1.0,
                white,
            );
            let frame_m = 0.06;
            builder.vertical(
                p0 + along * frame_m,
                p1 - along * frame_m,
                [sill + frame_m, sill + window_height - frame_m],
                MAX_INSET_M,
                1.0,
                glass,
            );
        }
    }
    let record = EnvironmentRecord {
        kind: EnvironmentKind::Room,
        size_m: [x1 - x0, z1 - z0],
        wall_height_m: height,
        ceiling,
        yaw_deg,
        floor: floor_name.to_owned(),
        windows,
        door: has_door,
        camera_height_m,
    };
    let sky = (!ceiling).then(|| sky_of(d));
    (record, sky)
}

/// Builds the street: a road between sidewalks and verges, all in the ground plane.
fn build_street(
    builder: &mut MeshBuilder,
    d: &Draws,
    road: Bounds,
    camera_height_m: f64,
    yaw_deg: f64,
) -> (EnvironmentRecord, Option<Sky>) {
    let d = &d.0;
    let l = GROUND_HALF_SIDE_M;
    let ([x0, x1], _) = (road.x, road.z);
    let sidewalk_m = 1.5 + 2.5 * d[FLOOR_SCALE];
    let asphalt = builder.material(
        "asphalt",
        [1.0; 3],
        Some(road_texture(builder.seed(4), d[FLOOR_TINT])),
    );
    let slabs = builder.material("sidewalk", [1.0; 3], Some(slab_texture(builder.seed(5))));
    let verge_concrete = d[FLOOR_KIND] < 0.3;
    let verge_texture = if verge_concrete {
        concrete_texture(builder.seed(6), 0.55)
    } else {
        grass_texture(builder.seed(6))
    };
    let verge = builder.material("verge", [1.0; 3], Some(verge_texture));
    let strip = |x: [f64; 2]| Bounds { x, z: [-l, l] };
    builder.horizontal(strip([-l, x0 - sidewalk_m]), 0.0, true, [4.0, 4.0], verge);
    builder.horizontal(strip([x0 - sidewalk_m, x0]), 0.0, true, [1.5, 1.5], slabs);
    // The road's texture spans its width once (u) and repeats every dash period (v).
    let width = x1 - x0;
    let p = |x: f64, z: f64| Vector3::new(x, 0.0, z);
    let v = |z: f64| z / DASH_PERIOD_M;
    builder.quad(
        [p(x0, -l), p(x0, l), p(x1, l), p(x1, -l)],
        [[0.0, v(-l)], [0.0, v(l)], [1.0, v(l)], [1.0, v(-l)]],
        asphalt,
    );
    builder.horizontal(strip([x1, x1 + sidewalk_m]), 0.0, true, [1.5, 1.5], slabs);
    builder.horizontal(strip([x1 + sidewalk_m, l]), 0.0, true, [4.0, 4.0], verge);
    let record = EnvironmentRecord {
        kind: EnvironmentKind::Ground,
        size_m: [width, 2.0 * l],
        wall_height_m: 0.0,
        ceiling: false,
        yaw_deg,
        floor: if verge_concrete { "concrete" } else { "grass" }.to_owned(),
        windows: 0,
        door: false,
        camera_height_m,
    };
    (record, Some(sky_of(d)))
}

/// The sky's colours from the wall-colour draws (a street has no walls; a room without a
/// ceiling shows the same sky its walls would frame).
fn sky_of(d: &[f64; ENVIRONMENT_DRAWS]) -> Sky {
    let overcast = d[WALL_COLOUR + 1];
    let zenith = hsv_to_srgb8(
        205.0 + 20.0 * d[WALL_COLOUR],
        0.15 + 0.5 * (1.0 - overcast),
        0.65 + 0.3 * d[WALL_COLOUR + 2],
    );
    let horizon = std::array::from_fn(|c| {
        (f64::from(zenith[c]) + 0.65 * (235.0 - f64::from(zenith[c]))).round() as u8
    });
    Sky { horizon, zenith }
}

/// The sky seen by `intrinsics` at `camera_from_group`: per pixel the colour of its ray's
/// elevation above the horizon (group frame, +y up), the horizon's colour slightly darkened
/// below it.
pub fn sky_background(sky: &Sky, intrinsics: &Intrinsics, camera_from_group: &Pose) -> RgbImage {
    let group_from_camera = camera_from_group.rotation.inverse();
    let (width, height) = (intrinsics.width, intrinsics.height);
    let mut image = RgbImage::new(width, height);
    for (col, row, pixel) in image.enumerate_pixels_mut() {
        let ray = intrinsics.ray(f64::from(col) + 0.5, f64::from(row) + 0.5);
        let sin_elevation = (group_from_camera * ray).y;
        let colour: [u8; 3] = if sin_elevation >= 0.0 {
            let t = sin_elevation.sqrt();
            std::array::from_fn(|c| {
                let (h, z) = (f64::from(sky.horizon[c]), f64::from(sky.zenith[c]));
                (h + (z - h) * t).round() as u8
            })
        } else {
            sky.horizon.map(|h| (f64::from(h) * 0.85).round() as u8)
        };
        *pixel = Rgb(colour);
    }
    image
}

/// The floor's material: (name, texture, metres per texture repeat).
fn floor_material(d: &[f64; ENVIRONMENT_DRAWS], seed: u64) -> (&'static str, RgbaImage, f64) {
    let tint = d[FLOOR_TINT];
    let scale = d[FLOOR_SCALE];
    match ((d[FLOOR_KIND] * 4.0) as usize).min(3) {
        0 => {
            let planks = 6 + (scale * 8.0) as u32;
            (
                "planks",
                planks_texture(seed, tint, planks),
                0.16 * f64::from(planks),
            )
        }
        1 => ("tiles", tiles_texture(seed, tint), 0.3 + 0.3 * scale),
        2 => ("carpet", carpet_texture(seed, tint), 1.0),
        _ => ("concrete", concrete_texture(seed, 0.45 + 0.3 * tint), 2.0),
    }
}

/// Wooden planks along the texture's v axis: `planks` columns, each with one staggered joint,
/// a tint of its own and grain. The planks and joints wrap at the texture's edges; the grain's
/// noise does not, so a floor of repeats shows a faint seam in the grain every repeat.
fn planks_texture(seed: u64, tint: f64, planks: u32) -> RgbaImage {
    let base = hsv_to_linear(
        22.0 + 16.0 * tint,
        0.45 + 0.2 * tint,
        0.25 + 0.45 * (1.0 - tint),
    );
    let n = TEXTURE_PX;
    RgbaImage::from_fn(n, n, |x, y| {
        let column = x * planks / n;
        let local_x = f64::from(x * planks % n) / f64::from(n);
        let joint = hash01(seed, u64::from(column), 0) * f64::from(n);
        let v = (f64::from(y) - joint).rem_euclid(f64::from(n));
        let plank_tint = 0.8 + 0.4 * hash01(seed, u64::from(column), 1);
        let grain =
            0.9 + 0.1 * (local_x * 37.0 + 3.0 * value_noise(seed, local_x * 4.0, v / 40.0)).sin();
        let seam = if local_x < 0.03 || v < 1.5 { 0.55 } else { 1.0 };
        linear_texel(base.map(|c| f64::from(c) * plank_tint * grain * seam))
    })
}

/// Square tiles with grout lines at the texture's edges.
fn tiles_texture(seed: u64, tint: f64) -> RgbaImage {
    let light = tint < 0.5;
    let base = if light {
        hsv_to_linear(40.0, 0.05 + 0.1 * tint, 0.65 + 0.3 * tint)
    } else {
        hsv_to_linear(20.0 + 40.0 * tint, 0.2, 0.2 + 0.25 * tint)
    };
    let n = TEXTURE_PX;
    RgbaImage::from_fn(n, n, |x, y| {
        let grout = x < 3 || y < 3;
        let mottle = 0.92 + 0.08 * value_noise(seed, f64::from(x) / 24.0, f64::from(y) / 24.0);
        if grout {
            linear_texel([0.32, 0.31, 0.29])
        } else {
            linear_texel(base.map(|c| f64::from(c) * mottle))
        }
    })
}

/// Fine fibrous noise in one colour.
fn carpet_texture(seed: u64, tint: f64) -> RgbaImage {
    let base = hsv_to_linear(360.0 * tint, 0.15 + 0.35 * tint, 0.2 + 0.4 * (1.0 - tint));
    let n = TEXTURE_PX;
    RgbaImage::from_fn(n, n, |x, y| {
        let fibre = 0.85 + 0.3 * hash01(seed, u64::from(x), u64::from(y));
        let patch = 0.9 + 0.1 * value_noise(seed, f64::from(x) / 32.0, f64::from(y) / 32.0);
        linear_texel(base.map(|c| f64::from(c) * fibre * patch))
    })
}

/// Grey blotchy concrete of mean brightness `value`.
fn concrete_texture(seed: u64, value: f64) -> RgbaImage {
    let n = TEXTURE_PX;
    RgbaImage::from_fn(n, n, |x, y| {
        let (u, v) = (f64::from(x), f64::from(y));
        let blotch = 0.8 + 0.2 * value_noise(seed, u / 64.0, v / 64.0);
        let grit = 0.92 + 0.16 * hash01(seed, u64::from(x), u64::from(y));
        let g = value * blotch * grit;
        linear_texel([g * 0.98, g, g * 1.02])
    })
}

/// Paint on plaster: a faint mottle on white (the wall's colour is its base colour).
fn plaster_texture(seed: u64) -> RgbaImage {
    let n = TEXTURE_PX;
    RgbaImage::from_fn(n, n, |x, y| {
        let m = 0.94 + 0.06 * value_noise(seed, f64::from(x) / 20.0, f64::from(y) / 20.0);
        linear_texel([m; 3])
    })
}

/// Asphalt across the road (u: 0 at one edge, 1 at the other) with edge lines and a dashed
/// centre line, one dash period along v.
fn road_texture(seed: u64, wear: f64) -> RgbaImage {
    let n = TEXTURE_PX;
    let paint = 0.55 - 0.25 * wear;
    RgbaImage::from_fn(n, n, |x, y| {
        let (u, v) = (f64::from(x) / f64::from(n), f64::from(y) / f64::from(n));
        let g = (0.05 + 0.03 * value_noise(seed, u * 24.0, v * 24.0))
            * (0.8 + 0.4 * hash01(seed, u64::from(x), u64::from(y)));
        let edge_line = (0.02..0.04).contains(&u) || (0.96..0.98).contains(&u);
        let centre_line = (0.49..0.51).contains(&u) && v < 0.5;
        if edge_line || centre_line {
            linear_texel([paint; 3])
        } else {
            linear_texel([g; 3])
        }
    })
}

/// Concrete slabs with joints at the texture's edges.
fn slab_texture(seed: u64) -> RgbaImage {
    let slab = concrete_texture(seed, 0.5);
    RgbaImage::from_fn(TEXTURE_PX, TEXTURE_PX, |x, y| {
        if x < 2 || y < 2 {
            linear_texel([0.2; 3])
        } else {
            *slab.get_pixel(x, y)
        }
    })
}

/// Grass: green-brown noise.
fn grass_texture(seed: u64) -> RgbaImage {
    let n = TEXTURE_PX;
    RgbaImage::from_fn(n, n, |x, y| {
        let (u, v) = (f64::from(x), f64::from(y));
        let dry = value_noise(seed, u / 48.0, v / 48.0);
        let blade = 0.75 + 0.5 * hash01(seed, u64::from(x), u64::from(y));
        let green = [0.06 + 0.08 * dry, 0.12 + 0.04 * dry, 0.03];
        linear_texel(green.map(|c| c * blade))
    })
}

/// SplitMix64's finaliser.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A hash of `(seed, a, b)` in [0, 1).
fn hash01(seed: u64, a: u64, b: u64) -> f64 {
    (mix(seed ^ mix(a ^ mix(b))) >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1) on a unit lattice (smoothstep-interpolated hashes of the
/// lattice points). Not periodic: textures that repeat show a faint seam where it does not wrap.
fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (smooth(fx), smooth(fy));
    let lattice = |i: f64, j: f64| {
        hash01(
            seed,
            (i as i64).rem_euclid(1 << 16) as u64,
            (j as i64).rem_euclid(1 << 16) as u64,
        )
    };
    let a = lattice(x0, y0) + (lattice(x0 + 1.0, y0) - lattice(x0, y0)) * sx;
    let b = lattice(x0, y0 + 1.0) + (lattice(x0 + 1.0, y0 + 1.0) - lattice(x0, y0 + 1.0)) * sx;
    a + (b - a) * sy
}

/// A linear-RGB colour in [0, 1] as an sRGB8 texel.
fn linear_texel(linear: [f64; 3]) -> Rgba<u8> {
    let [r, g, b] = linear.map(|c| srgb_encode(c.clamp(0.0, 1.0) as f32));
    Rgba([r, g, b, 255])
}

/// HSV (hue in degrees, saturation and value in [0, 1], both read as sRGB) to linear RGB.
fn hsv_to_linear(hue_deg: f64, saturation: f64, value: f64) -> [f32; 3] {
    hsv_to_srgb8(hue_deg, saturation, value).map(|c| srgb_decode_table()[usize::from(c)])
}

/// HSV (hue in degrees, saturation and value in [0, 1]) to sRGB 8-bit.
fn hsv_to_srgb8(hue_deg: f64, saturation: f64, value: f64) -> [u8; 3] {
    let h = hue_deg.rem_euclid(360.0) / 60.0;
    let c = value * saturation;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = value - c;
    [r, g, b].map(|v| ((v + m).clamp(0.0, 1.0) * 255.0).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room_spec() -> EnvironmentSpec {
        EnvironmentSpec {
            kind: EnvironmentKind::Room,
            ..EnvironmentSpec::default()
        }
    }

    /// A camera `distance` from the group centre, `elevation` up, looking at it.
    fn camera(distance: f64, elevation_deg: f64, azimuth_deg: f64) -> Pose {
        let rotation = crate::scene::centred_rotation(
            azimuth_deg.to_radians(),
            elevation_deg.to_radians(),
            0.0,
        );
        Pose::new(rotation, Vector3::new(0.0, 0.0, distance))
    }

    #[test]
    fn the_camera_and_the_objects_stand_inside_the_room_with_their_margin() {
        let dims = Vector3::new(0.6, 0.9, 0.55);
        let mut rng = crate::seed::rng_from_seed(3);
        for k in 0..40 {
            let pose = camera(
                1.0 + 0.05 * f64::from(k),
                f64::from(k % 40),
                f64::from(k) * 7.0,
            );
            let env = Environment::sample(&room_spec(), &mut rng, &pose, &dims).expect("room");
            let frame = EnvironmentFrame::new(env.record.yaw_deg.to_radians(), &dims);
            // The floor is the group's bottom plane; every vertex is on or above it.
            let (mut lo, mut hi) = (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(-f64::INFINITY),
            );
            for p in &env.mesh.positions {
                let q = frame.environment_from_group(&Vector3::new(
                    f64::from(p[0]),
                    f64::from(p[1]),
                    f64::from(p[2]),
                ));
                lo = lo.inf(&q);
                hi = hi.sup(&q);
            }
            assert!(lo.y.abs() < 1e-5, "floor at {}", lo.y);
            let c = frame.environment_from_group(&camera_centre(&pose));
            let margin = MIN_MARGIN_M - 1e-4;
            assert!(
                c.x > lo.x + margin && c.x < hi.x - margin,
                "camera x {c} in {lo} {hi}"
            );
            assert!(c.z > lo.z + margin && c.z < hi.z - margin);
            assert!(c.y < hi.y, "camera below the wall tops");
            for (sx, sz) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (1.0, -1.0)] {
                let corner =
                    frame.environment_from_group(&Vector3::new(sx * 0.3, -0.45, sz * 0.275));
                assert!(corner.x > lo.x + margin && corner.x < hi.x - margin);
                assert!(corner.z > lo.z + margin && corner.z < hi.z - margin);
            }
            env.mesh.validate().expect("valid mesh");
        }
    }

    #[test]
    fn every_sample_draws_the_same_number_of_values() {
        use rand::RngExt as _;
        let dims = Vector3::new(1.8, 1.5, 4.2);
        for kind in [EnvironmentKind::Room, EnvironmentKind::Ground] {
            let spec = EnvironmentSpec {
                kind,
                ..EnvironmentSpec::default()
            };
            for k in 0..20u64 {
                let mut a = crate::seed::rng_from_seed(k);
                let mut b = crate::seed::rng_from_seed(k);
                Environment::sample(&spec, &mut a, &camera(6.0, 10.0, 30.0 * k as f64), &dims);
                for _ in 0..ENVIRONMENT_DRAWS {
                    let _: f64 = b.random();
                }
                assert_eq!(a.random::<u64>(), b.random::<u64>());
            }
        }
        let none = EnvironmentSpec::default();
        let mut a = crate::seed::rng_from_seed(1);
        assert!(Environment::sample(&none, &mut a, &camera(3.0, 5.0, 0.0), &dims).is_none());
        assert_eq!(
            a.random::<u64>(),
            crate::seed::rng_from_seed(1).random::<u64>()
        );
    }

    #[test]
    fn the_sky_meets_the_ground_at_the_horizon() {
        // A level camera at the group's centre height: the horizon is the image's middle row.
        let intrinsics = Intrinsics::from_f_mm(35.0, 64, 48);
        let pose = camera(5.0, 0.0, 0.0);
        let sky = Sky {
            horizon: [200, 210, 220],
            zenith: [60, 110, 200],
        };
        let image = sky_background(&sky, &intrinsics, &pose);
        let above = image.get_pixel(10, 23).0;
        let below = image.get_pixel(10, 24).0;
        assert_eq!(below, [170, 179, 187]);
        assert!(
            above[2] <= 220 && above[0] <= 200 && above[0] > 150,
            "{above:?}"
        );
        assert!(
            image.get_pixel(10, 0).0[0] < above[0],
            "darker towards the zenith"
        );
    }
}
