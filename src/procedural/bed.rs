//! Beds from single to king size: a frame on legs or a divan base, a mattress, pillows at the
//! head, an optional duvet, with or without a headboard and a footboard. The foot of the bed
//! faces +z and the headboard is at -z; the width runs along x.
//!
//! Variant: `bed/{single|double|queen|king}/{headboard|no-headboard}/{footboard|no-footboard}`.

use nalgebra::Rotation3;

use super::FamilyOutput;
use super::palette;
use super::params::{DimsRange, ParamRange, Sampler};
use super::parts::{ModelBuilder, Vec3, cuboid, cuboid_between, frustum_between, rounded_box};

/// Limits of the 3D box `(dx, dy, dz)` of every bed, metres.
pub const DIMS_RANGE: DimsRange = DimsRange {
    min_m: [0.96, 0.45, 1.95],
    max_m: [2.37, 1.40, 2.41],
};

/// Mattress width of single beds, metres.
pub const SINGLE_WIDTH_M: ParamRange = ParamRange::new(0.90, 1.00);
/// Mattress width of double beds, metres.
pub const DOUBLE_WIDTH_M: ParamRange = ParamRange::new(1.35, 1.40);
/// Mattress width of queen beds, metres.
pub const QUEEN_WIDTH_M: ParamRange = ParamRange::new(1.50, 1.60);
/// Mattress width of king beds, metres.
pub const KING_WIDTH_M: ParamRange = ParamRange::new(1.80, 2.00);
/// Mattress length, metres.
pub const MATTRESS_LENGTH_M: ParamRange = ParamRange::new(1.90, 2.10);
/// Mattress thickness, metres.
pub const MATTRESS_THICKNESS_M: ParamRange = ParamRange::new(0.15, 0.30);
/// Height of the mattress top above the floor, metres.
pub const MATTRESS_TOP_HEIGHT_M: ParamRange = ParamRange::new(0.42, 0.65);
/// Height of the headboard above the floor, metres.
pub const HEADBOARD_HEIGHT_M: ParamRange = ParamRange::new(0.90, 1.40);
/// Height of the footboard above the floor, metres.
pub const FOOTBOARD_HEIGHT_M: ParamRange = ParamRange::new(0.45, 0.80);
/// Thickness of head- and footboards, metres.
pub const BOARD_THICKNESS_M: ParamRange = ParamRange::new(0.04, 0.10);
/// Height of the side and end rails of a frame on legs, metres.
pub const RAIL_HEIGHT_M: ParamRange = ParamRange::new(0.12, 0.25);
/// Thickness of the rails, metres.
pub const RAIL_THICKNESS_M: ParamRange = ParamRange::new(0.025, 0.05);
/// Height of the feet of a divan base, metres.
pub const DIVAN_FOOT_HEIGHT_M: ParamRange = ParamRange::new(0.0, 0.08);
/// Pillow size along x, metres.
pub const PILLOW_WIDTH_M: ParamRange = ParamRange::new(0.50, 0.75);
/// Pillow size along z, metres.
pub const PILLOW_DEPTH_M: ParamRange = ParamRange::new(0.35, 0.50);
/// Pillow thickness, metres.
pub const PILLOW_THICKNESS_M: ParamRange = ParamRange::new(0.10, 0.17);
/// Duvet thickness, metres.
pub const DUVET_THICKNESS_M: ParamRange = ParamRange::new(0.03, 0.08);

/// Radius (half width) of the legs of a frame on legs, metres.
pub const LEG_RADIUS_M: ParamRange = ParamRange::new(0.02, 0.04);

/// Probability of a headboard.
const HEADBOARD_PROBABILITY: f64 = 0.75;
/// Probability of a footboard.
const FOOTBOARD_PROBABILITY: f64 = 0.35;
/// Probability of a divan base (otherwise a frame on legs).
const DIVAN_PROBABILITY: f64 = 0.4;
/// Probability of a duvet.
const DUVET_PROBABILITY: f64 = 0.6;
/// Clearance between mattress and frame on each side, metres.
const FRAME_CLEARANCE_M: f64 = 0.01;
/// How far the mattress sinks into what it rests on, metres.
const SINK_M: f64 = 0.01;
/// Sides of round legs.
const ROUND_SEGMENTS: usize = 16;

/// Mattress sizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Size {
    Single,
    Double,
    Queen,
    King,
}

impl Size {
    fn name(self) -> &'static str {
        match self {
            Size::Single => "single",
            Size::Double => "double",
            Size::Queen => "queen",
            Size::King => "king",
        }
    }

    fn width(self) -> ParamRange {
        match self {
            Size::Single => SINGLE_WIDTH_M,
            Size::Double => DOUBLE_WIDTH_M,
            Size::Queen => QUEEN_WIDTH_M,
            Size::King => KING_WIDTH_M,
        }
    }
}

const SIZES: [(Size, f64); 4] = [
    (Size::Single, 0.25),
    (Size::Double, 0.3),
    (Size::Queen, 0.25),
    (Size::King, 0.2),
];

/// The choices that name the variant, drawn first from the seed.
#[derive(Clone, Copy, Debug)]
struct Choices {
    size: Size,
    headboard: bool,
    footboard: bool,
}

impl Choices {
    fn draw(s: &mut Sampler) -> Self {
        Self {
            size: s.pick(&SIZES),
            headboard: s.chance(HEADBOARD_PROBABILITY),
            footboard: s.chance(FOOTBOARD_PROBABILITY),
        }
    }

    fn variant(&self) -> String {
        let Self {
            size,
            headboard,
            footboard,
        } = self;
        format!(
            "bed/{}/{}/{}",
            size.name(),
            if *headboard {
                "headboard"
            } else {
                "no-headboard"
            },
            if *footboard {
                "footboard"
            } else {
                "no-footboard"
            }
        )
    }
}

/// The variant of the model for `seed`, without building it.
pub(crate) fn variant(seed: u64) -> String {
    Choices::draw(&mut Sampler::new(seed)).variant()
}

/// Generates the bed for `seed`.
pub(crate) fn generate(seed: u64) -> FamilyOutput {
    let mut s = Sampler::new(seed);
    let mut b = ModelBuilder::new();
    let choices = Choices::draw(&mut s);
    let Choices {
        size,
        headboard,
        footboard,
    } = choices;
    let divan = s.chance(DIVAN_PROBABILITY);
    let duvet = s.chance(DUVET_PROBABILITY);

    let wood = palette::draw(&mut s, &palette::WOODS);
    let fabric = palette::draw(&mut s, &palette::FABRICS);
    let upholstered = s.chance(0.4);
    let board_colour = if upholstered { fabric } else { wood };
    let frame_colour = if divan { fabric } else { wood };
    let sheet = palette::draw(&mut s, &palette::BEDDING);
    let duvet_colour = palette::draw(&mut s, &palette::BEDDING);
    let mattress_colour = palette::jitter(&mut s, palette::MATTRESS);

    let width = s.uniform("mattress_width_m", size.width());
    let length = s.uniform("mattress_length_m", MATTRESS_LENGTH_M);
    let thickness = s.uniform("mattress_thickness_m", MATTRESS_THICKNESS_M);
    let top = s.uniform("mattress_top_height_m", MATTRESS_TOP_HEIGHT_M);
    let board_t = s.uniform("board_thickness_m", BOARD_THICKNESS_M);
    let rail_t = s.uniform("rail_thickness_m", RAIL_THICKNESS_M);
    let mattress_bottom = top - thickness;

    let half_w = width / 2.0;
    let half_l = length / 2.0;
    let frame_half_w = half_w + FRAME_CLEARANCE_M + rail_t;
    let frame_half_l = half_l + FRAME_CLEARANCE_M + rail_t;

    b.add_part(
        "mattress",
        &rounded_box(
            Vec3::new(half_w, thickness / 2.0, half_l),
            s.between(0.02, 0.05),
            3,
        )
        .translated(Vec3::new(0.0, top - thickness / 2.0, 0.0)),
        mattress_colour,
    );

    if divan {
        let foot_h = s.uniform("divan_foot_height_m", DIVAN_FOOT_HEIGHT_M);
        let base_bottom = foot_h;
        b.add_part(
            "base",
            &rounded_box(
                Vec3::new(
                    frame_half_w,
                    (mattress_bottom + SINK_M - base_bottom) / 2.0,
                    frame_half_l,
                ),
                0.015,
                2,
            )
            .translated(Vec3::new(
                0.0,
                (mattress_bottom + SINK_M + base_bottom) / 2.0,
                0.0,
            )),
            frame_colour,
        );
        if foot_h > 0.005 {
            for x in [-(frame_half_w - 0.06), frame_half_w - 0.06] {
                for z in [-(frame_half_l - 0.06), frame_half_l - 0.06] {
                    b.add_part(
                        "leg",
                        &cuboid(Vec3::new(0.025, (foot_h + SINK_M) / 2.0, 0.025))
                            .translated(Vec3::new(x, (foot_h + SINK_M) / 2.0, z)),
                        wood,
                    );
                }
            }
        }
    } else {
        let rail_h = s.uniform("rail_height_m", RAIL_HEIGHT_M);
        // The mattress sits on slats inside the rails, whose top stands a little above its
        // underside.
        let rail_top = mattress_bottom + rail_h * 0.4;
        let rail_bottom = rail_top - rail_h;
        for sx in [-1.0, 1.0] {
            b.add_part(
                "rail",
                &cuboid_between(
                    Vec3::new(sx * (frame_half_w - rail_t), rail_bottom, -frame_half_l),
                    Vec3::new(sx * frame_half_w, rail_top, frame_half_l),
                ),
                frame_colour,
            );
        }
        for sz in [-1.0, 1.0] {
            b.add_part(
                "rail",
                &cuboid_between(
                    Vec3::new(-frame_half_w, rail_bottom, sz * (frame_half_l - rail_t)),
                    Vec3::new(frame_half_w, rail_top, sz * frame_half_l),
                ),
                frame_colour,
            );
        }
        b.add_part(
            "slats",
            &cuboid_between(
                Vec3::new(-half_w, mattress_bottom - 0.02, -half_l),
                Vec3::new(half_w, mattress_bottom + SINK_M, half_l),
            ),
            frame_colour,
        );
        let leg_r = s.uniform("leg_radius_m", LEG_RADIUS_M);
        let round = s.chance(0.5);
        let mut xs = vec![-(frame_half_w - leg_r), frame_half_w - leg_r];
        if width > 1.2 {
            xs.push(0.0);
        }
        for &x in &xs {
            for z in [-(frame_half_l - leg_r), frame_half_l - leg_r] {
                let foot = Vec3::new(x, 0.0, z);
                let leg_top = Vec3::new(x, rail_bottom + SINK_M * 2.0, z);
                let leg = if round {
                    frustum_between(foot, leg_top, leg_r * 0.8, leg_r, ROUND_SEGMENTS)
                } else {
                    cuboid_between(
                        foot - Vec3::new(leg_r, 0.0, leg_r),
                        leg_top + Vec3::new(leg_r, 0.0, leg_r),
                    )
                };
                b.add_part("leg", &leg, wood);
            }
        }
    }

    let board_half_w = frame_half_w
        + if upholstered {
            s.between(0.0, 0.12)
        } else {
            0.0
        };
    let board_radius = if upholstered { 0.04 } else { 0.008 };
    if headboard {
        let h = s.uniform("headboard_height_m", HEADBOARD_HEIGHT_M);
        let z = -frame_half_l - board_t / 2.0 + SINK_M;
        b.add_part(
            "headboard",
            &rounded_box(
                Vec3::new(board_half_w, h / 2.0, board_t / 2.0),
                board_radius,
                3,
            )
            .translated(Vec3::new(0.0, h / 2.0, z)),
            board_colour,
        );
    }
    if footboard {
        let h = s
            .uniform("footboard_height_m", FOOTBOARD_HEIGHT_M)
            .max(top + 0.05);
        let z = frame_half_l + board_t / 2.0 - SINK_M;
        b.add_part(
            "footboard",
            &rounded_box(
                Vec3::new(board_half_w, h / 2.0, board_t / 2.0),
                board_radius,
                3,
            )
            .translated(Vec3::new(0.0, h / 2.0, z)),
            board_colour,
        );
    }

    // Pillows at the head, one on narrow beds and two on wide ones, leaning on the head end.
    let pillow_w = s
        .uniform("pillow_width_m", PILLOW_WIDTH_M)
        .min(if size == Size::Single {
            width - 0.1
        } else {
            width / 2.0 - 0.06
        });
    let pillow_d = s.uniform("pillow_depth_m", PILLOW_DEPTH_M);
    let pillow_t = s.uniform("pillow_thickness_m", PILLOW_THICKNESS_M);
    let pillow_xs: Vec<f64> = if size == Size::Single {
        vec![0.0]
    } else {
        let x = width / 4.0 + s.between(-0.03, 0.03);
        vec![-x, x]
    };
    let lean = s.between(0.0, 0.35);
    for &x in &pillow_xs {
        let yaw = s.between(-0.06, 0.06);
        let rotation = Rotation3::from_euler_angles(-lean, yaw, 0.0);
        let centre = Vec3::new(
            x,
            top + pillow_t / 2.0 - 0.02 + lean * pillow_d * 0.3,
            -half_l + pillow_d / 2.0 + 0.04,
        );
        let pillow = rounded_box(
            Vec3::new(pillow_w / 2.0, pillow_t / 2.0, pillow_d / 2.0),
            pillow_t * 0.45,
            3,
        )
        .rotated(&rotation)
        .translated(centre);
        b.add_part("pillow", &pillow, sheet);
    }

    if duvet {
        let t = s.uniform("duvet_thickness_m", DUVET_THICKNESS_M);
        let drop = (thickness * 0.8).min(top - 0.1);
        let start_z = -half_l + pillow_d + s.between(0.05, 0.25);
        let end_z = half_l + if footboard { 0.0 } else { 0.03 };
        let side = half_w + 0.025;
        let duvet = rounded_box(
            Vec3::new(side, (drop + t) / 2.0, (end_z - start_z) / 2.0),
            t * 0.8,
            3,
        )
        .translated(Vec3::new(
            0.0,
            top + t - (drop + t) / 2.0,
            (start_z + end_z) / 2.0,
        ));
        b.add_part("duvet", &duvet, duvet_colour);
    }

    let (mesh, parts) = b.finish();
    FamilyOutput {
        mesh,
        parts,
        variant: choices.variant(),
        parameters: s.into_parameters(),
    }
}
