//! Sofas of one to four seats: an upholstered base and back frame, one seat cushion per seat,
//! back cushions, optional arms and throw pillows, on short legs or a plinth. The seat front
//! faces +z and the back is at -z.
//!
//! Variant: `sofa/{1|2|3|4}-seat/{arms|no-arms}/{legs|plinth}`.

use nalgebra::{Rotation3, Vector3};

use super::FamilyOutput;
use super::palette;
use super::params::{DimsRange, ParamRange, Sampler};
use super::parts::{ModelBuilder, Vec3, cuboid_between, frustum_between, hexahedron, rounded_box};

/// Limits of the 3D box `(dx, dy, dz)` of every sofa, metres.
pub const DIMS_RANGE: DimsRange = DimsRange {
    min_m: [0.58, 0.68, 0.79],
    max_m: [3.30, 1.02, 1.03],
};

/// Number of seats.
pub const SEATS: [usize; 2] = [1, 4];
/// Width of one seat cushion, metres.
pub const SEAT_WIDTH_M: ParamRange = ParamRange::new(0.52, 0.70);
/// Overall depth (z) of the frame, metres.
pub const DEPTH_M: ParamRange = ParamRange::new(0.78, 1.00);
/// Height of the sitting surface above the floor, metres.
pub const SEAT_HEIGHT_M: ParamRange = ParamRange::new(0.40, 0.48);
/// Thickness of the seat cushions, metres.
pub const SEAT_CUSHION_THICKNESS_M: ParamRange = ParamRange::new(0.10, 0.18);
/// Height of the back frame above the floor, metres.
pub const BACK_HEIGHT_M: ParamRange = ParamRange::new(0.68, 0.92);
/// Thickness (z) of the back frame, metres.
pub const BACK_THICKNESS_M: ParamRange = ParamRange::new(0.12, 0.22);
/// Thickness of the back cushions, metres.
pub const BACK_CUSHION_THICKNESS_M: ParamRange = ParamRange::new(0.12, 0.20);
/// Width (x) of each arm, metres.
pub const ARM_WIDTH_M: ParamRange = ParamRange::new(0.08, 0.25);
/// Height of the arms above the floor, metres.
pub const ARM_HEIGHT_M: ParamRange = ParamRange::new(0.52, 0.68);
/// Height of the legs, metres.
pub const LEG_HEIGHT_M: ParamRange = ParamRange::new(0.04, 0.14);
/// Height of a plinth, metres.
pub const PLINTH_HEIGHT_M: ParamRange = ParamRange::new(0.02, 0.05);
/// Corner radius of the upholstery, metres.
pub const UPHOLSTERY_RADIUS_M: ParamRange = ParamRange::new(0.01, 0.05);

/// Radius (half width) of the legs, metres.
pub const LEG_RADIUS_M: ParamRange = ParamRange::new(0.015, 0.03);
/// Backward lean of the back cushions, radians.
pub const BACK_CUSHION_LEAN_RAD: ParamRange = ParamRange::new(0.08, 0.25);
/// Side length of the square throw pillows, metres.
pub const PILLOW_SIZE_M: ParamRange = ParamRange::new(0.35, 0.48);

/// Probability of arms.
const ARMS_PROBABILITY: f64 = 0.8;
/// Probability of legs (otherwise a plinth).
const LEGS_PROBABILITY: f64 = 0.7;
/// Probability of back cushions.
const BACK_CUSHION_PROBABILITY: f64 = 0.8;
/// Probability of two throw pillows.
const PILLOW_PROBABILITY: f64 = 0.35;
/// Width of the side panels of a sofa without arms, metres.
const ARMLESS_SIDE_M: f64 = 0.03;
/// Gap between neighbouring cushions, metres.
const CUSHION_GAP_M: f64 = 0.006;
/// Cushions sink this far into the frame they rest on, metres.
const CUSHION_SINK_M: f64 = 0.01;
/// Seat cushions overhang the front of the base by this much, metres.
const CUSHION_OVERHANG_M: f64 = 0.015;

const SEAT_WEIGHTS: [(usize, f64); 4] = [(1, 0.2), (2, 0.3), (3, 0.35), (4, 0.15)];

/// The choices that name the variant, drawn first from the seed.
#[derive(Clone, Copy, Debug)]
struct Choices {
    seats: usize,
    arms: bool,
    has_legs: bool,
}

impl Choices {
    fn draw(s: &mut Sampler) -> Self {
        let seats = s.pick(&SEAT_WEIGHTS);
        s.record("seats", seats as f64);
        Self {
            seats,
            arms: s.chance(ARMS_PROBABILITY),
            has_legs: s.chance(LEGS_PROBABILITY),
        }
    }

    fn variant(&self) -> String {
        let Self {
            seats,
            arms,
            has_legs,
        } = self;
        format!(
            "sofa/{seats}-seat/{}/{}",
            if *arms { "arms" } else { "no-arms" },
            if *has_legs { "legs" } else { "plinth" }
        )
    }
}

/// The variant of the model for `seed`, without building it.
pub(crate) fn variant(seed: u64) -> String {
    Choices::draw(&mut Sampler::new(seed)).variant()
}

/// Generates the sofa for `seed`.
pub(crate) fn generate(seed: u64) -> FamilyOutput {
    let mut s = Sampler::new(seed);
    let mut b = ModelBuilder::new();
    let choices = Choices::draw(&mut s);
    let Choices {
        seats,
        arms,
        has_legs,
    } = choices;

    let fabric = palette::draw(&mut s, &palette::FABRICS);
    let cushion_colour = if s.chance(0.8) {
        fabric
    } else {
        palette::draw(&mut s, &palette::FABRICS)
    };
    let leg_colour = if s.chance(0.6) {
        palette::draw(&mut s, &palette::WOODS)
    } else {
        palette::draw(&mut s, &palette::METALS)
    };
    let pillow_colour = palette::draw(&mut s, &palette::FABRICS);

    let seat_w = s.uniform("seat_width_m", SEAT_WIDTH_M);
    let depth = s.uniform("depth_m", DEPTH_M);
    let seat_h = s.uniform("seat_height_m", SEAT_HEIGHT_M);
    let cushion_t = s.uniform("seat_cushion_thickness_m", SEAT_CUSHION_THICKNESS_M);
    let back_h = s.uniform("back_height_m", BACK_HEIGHT_M);
    let back_t = s.uniform("back_thickness_m", BACK_THICKNESS_M);
    let radius = s.uniform("upholstery_radius_m", UPHOLSTERY_RADIUS_M);
    let arm_w = if arms {
        s.uniform("arm_width_m", ARM_WIDTH_M)
    } else {
        ARMLESS_SIDE_M
    };
    let arm_h = if arms {
        s.uniform("arm_height_m", ARM_HEIGHT_M)
            .min(back_h - 0.05)
            .max(seat_h + 0.08)
    } else {
        seat_h - cushion_t + 0.02
    };
    let (lift, leg_h) = if has_legs {
        let h = s.uniform("leg_height_m", LEG_HEIGHT_M);
        (h, h)
    } else {
        (s.uniform("plinth_height_m", PLINTH_HEIGHT_M), 0.0)
    };

    let inner_half_w = seats as f64 * seat_w / 2.0;
    let half_w = inner_half_w + arm_w;
    let half_d = depth / 2.0;
    let base_top = seat_h - cushion_t + CUSHION_SINK_M;
    let front_z = half_d;
    let back_front_z = -half_d + back_t;

    // Base, back frame and arms.
    b.add_part(
        "frame",
        &rounded_box(
            Vec3::new(inner_half_w, (base_top - lift) / 2.0, half_d - 0.005),
            radius.min(0.03),
            2,
        )
        .translated(Vec3::new(0.0, (base_top + lift) / 2.0, -0.005)),
        fabric,
    );
    b.add_part(
        "frame",
        &rounded_box(
            Vec3::new(half_w, (back_h - lift) / 2.0, back_t / 2.0),
            radius,
            3,
        )
        .translated(Vec3::new(
            0.0,
            (back_h + lift) / 2.0,
            -half_d + back_t / 2.0,
        )),
        fabric,
    );
    for sx in [-1.0, 1.0] {
        let arm = rounded_box(
            Vec3::new(arm_w / 2.0, (arm_h - lift) / 2.0, half_d),
            if arms { radius * 1.5 } else { 0.01 },
            3,
        )
        .translated(Vec3::new(
            sx * (inner_half_w + arm_w / 2.0),
            (arm_h + lift) / 2.0,
            0.0,
        ));
        b.add_part("arm", &arm, fabric);
    }

    // Feet or plinth.
    if has_legs {
        let leg_r = s.uniform("leg_radius_m", LEG_RADIUS_M);
        let tapered = s.chance(0.5);
        let block = s.chance(0.3);
        let inset = 0.04 + leg_r;
        let mut xs = vec![-(half_w - inset), half_w - inset];
        if seats >= 3 {
            xs.push(0.0);
        }
        for &x in &xs {
            for z in [-(half_d - inset), half_d - inset] {
                let foot = Vec3::new(x, 0.0, z);
                let top = Vec3::new(x, leg_h + CUSHION_SINK_M, z);
                let leg = if block {
                    cuboid_between(
                        foot - Vec3::new(leg_r, 0.0, leg_r),
                        top + Vec3::new(leg_r, 0.0, leg_r),
                    )
                } else if tapered {
                    hexahedron(std::array::from_fn(|k| {
                        let sign = |bit: usize| if k & bit != 0 { 1.0 } else { -1.0 };
                        let (centre, r) = if k & 2 != 0 {
                            (top, leg_r)
                        } else {
                            (foot, leg_r * 0.6)
                        };
                        centre + Vec3::new(sign(1) * r, 0.0, sign(4) * r)
                    }))
                } else {
                    frustum_between(foot, top, leg_r * 0.75, leg_r, 16)
                };
                b.add_part("leg", &leg, leg_colour);
            }
        }
    } else {
        let recess = 0.02;
        b.add_part(
            "plinth",
            &cuboid_between(
                Vec3::new(-(half_w - recess), 0.0, -(half_d - recess)),
                Vec3::new(half_w - recess, lift + CUSHION_SINK_M, half_d - recess),
            ),
            leg_colour,
        );
    }

    // Seat cushions, one per seat, from the back frame to just past the front.
    let cushion_half_d = (front_z + CUSHION_OVERHANG_M - back_front_z) / 2.0;
    let cushion_z = (front_z + CUSHION_OVERHANG_M + back_front_z) / 2.0;
    let cushion_half_t = (cushion_t + CUSHION_SINK_M) / 2.0;
    for k in 0..seats {
        let x = -inner_half_w + seat_w * (k as f64 + 0.5);
        b.add_part(
            "seat_cushion",
            &rounded_box(
                Vec3::new(seat_w / 2.0 - CUSHION_GAP_M, cushion_half_t, cushion_half_d),
                cushion_t * 0.35,
                3,
            )
            .translated(Vec3::new(x, seat_h - cushion_half_t, cushion_z)),
            cushion_colour,
        );
    }

    // Back cushions, leaning back against the frame.
    if s.chance(BACK_CUSHION_PROBABILITY) {
        let t = s.uniform("back_cushion_thickness_m", BACK_CUSHION_THICKNESS_M);
        let lean = s.uniform("back_cushion_lean_rad", BACK_CUSHION_LEAN_RAD);
        let bottom = seat_h - 0.02;
        let top = back_h + s.between(-0.06, 0.04);
        let rotation = Rotation3::from_axis_angle(&Vector3::x_axis(), -lean);
        let pivot = Vec3::new(0.0, bottom, back_front_z);
        // Upright, the cushion's back face would stand on the back frame's front face; leaning
        // back about its bottom edge, it rests against the frame.
        let half_h = (top - bottom) / 2.0 / lean.cos();
        let one_piece = seats >= 3 && s.chance(0.25);
        let (count, width) = if one_piece {
            (1, inner_half_w * 2.0)
        } else {
            (seats, seat_w)
        };
        for k in 0..count {
            let x = -inner_half_w + width * (k as f64 + 0.5);
            let cushion = rounded_box(
                Vec3::new(width / 2.0 - CUSHION_GAP_M, half_h, t / 2.0),
                t * 0.4,
                3,
            )
            .translated(Vec3::new(x, bottom + half_h, back_front_z + t / 2.0));
            b.add_part(
                "back_cushion",
                &cushion.rotated_about(&rotation, pivot),
                cushion_colour,
            );
        }
    }

    // Throw pillows in the corners.
    if s.chance(PILLOW_PROBABILITY) {
        let size = s.uniform("pillow_size_m", PILLOW_SIZE_M);
        let half = Vec3::new(size / 2.0, size / 2.0, 0.07);
        for sx in [-1.0, 1.0] {
            let tilt = Rotation3::from_euler_angles(-0.35, 0.0, sx * 0.15);
            let centre = Vec3::new(
                sx * (inner_half_w - size / 2.0 - 0.02),
                seat_h + size / 2.0 - 0.03,
                back_front_z + 0.2,
            );
            let pillow = rounded_box(half, 0.06, 3).rotated(&tilt).translated(centre);
            b.add_part("pillow", &pillow, pillow_colour);
        }
    }

    let (mesh, parts) = b.finish();
    FamilyOutput {
        mesh,
        parts,
        variant: choices.variant(),
        parameters: s.into_parameters(),
    }
}
