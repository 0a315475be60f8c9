//! Chairs: four-legged (wooden side and arm chairs), sled-based (tubular steel) and pedestal
//! (office chairs on a five-star base with casters); solid or slatted backs; with or without
//! arms. The seat front faces +z and the backrest is at -z.
//!
//! Variant: `chair/{four-legs|sled|pedestal}/{solid|slatted}/{arms|no-arms}`.

use std::f64::consts::TAU;

use nalgebra::{Rotation3, Vector3};

use super::FamilyOutput;
use super::palette;
use super::params::{DimsRange, ParamRange, Sampler};
use super::parts::{
    ModelBuilder, Vec3, cuboid, cuboid_between, frustum_between, hexahedron, rounded_box, tube,
};

/// Limits of the 3D box `(dx, dy, dz)` of every chair, metres.
pub const DIMS_RANGE: DimsRange = DimsRange {
    min_m: [0.40, 0.70, 0.38],
    max_m: [0.82, 1.10, 0.86],
};

/// Seat width (x), metres.
pub const SEAT_WIDTH_M: ParamRange = ParamRange::new(0.40, 0.56);
/// Seat depth (z), metres.
pub const SEAT_DEPTH_M: ParamRange = ParamRange::new(0.38, 0.52);
/// Height of the sitting surface above the floor, four-leg and sled chairs, metres.
pub const SEAT_HEIGHT_M: ParamRange = ParamRange::new(0.42, 0.50);
/// Height of the sitting surface above the floor, office (pedestal) chairs, metres.
pub const OFFICE_SEAT_HEIGHT_M: ParamRange = ParamRange::new(0.44, 0.54);
/// Thickness of the seat board or shell, metres.
pub const SEAT_THICKNESS_M: ParamRange = ParamRange::new(0.025, 0.06);
/// Thickness of a seat cushion (always on office chairs, sometimes on others), metres.
pub const CUSHION_THICKNESS_M: ParamRange = ParamRange::new(0.03, 0.07);
/// Height of the back above the sitting surface, metres.
pub const BACK_HEIGHT_M: ParamRange = ParamRange::new(0.30, 0.55);
/// Gap between the sitting surface and the bottom of the back panel or lower rail, metres.
pub const BACK_GAP_M: ParamRange = ParamRange::new(0.04, 0.16);
/// Backward lean of the back from vertical, radians (0 to 15 degrees).
pub const BACK_TILT_RAD: ParamRange = ParamRange::new(0.0, 0.26);
/// Thickness of legs, stiles and rails, metres.
pub const LEG_THICKNESS_M: ParamRange = ParamRange::new(0.025, 0.05);
/// Inset of the legs from the seat edges, metres.
pub const LEG_INSET_M: ParamRange = ParamRange::new(0.0, 0.03);
/// Outward splay of splayed legs, radians.
pub const LEG_SPLAY_RAD: ParamRange = ParamRange::new(0.02, 0.10);
/// Foot-to-top radius ratio of tapered legs.
pub const LEG_TAPER_RATIO: ParamRange = ParamRange::new(0.55, 0.8);
/// Height of leg stretchers above the floor, metres.
pub const STRETCHER_HEIGHT_M: ParamRange = ParamRange::new(0.10, 0.25);
/// Height of the apron rails under the seat, metres.
pub const APRON_HEIGHT_M: ParamRange = ParamRange::new(0.04, 0.08);
/// Radius of the steel tube of sled frames, metres.
pub const SLED_TUBE_RADIUS_M: ParamRange = ParamRange::new(0.009, 0.014);
/// Radius of the five-star base of office chairs (centre to caster), metres.
pub const STAR_BASE_RADIUS_M: ParamRange = ParamRange::new(0.29, 0.34);
/// Radius of the caster wheels, metres.
pub const CASTER_RADIUS_M: ParamRange = ParamRange::new(0.022, 0.03);
/// Height of the tilt mechanism under an office seat, metres.
pub const MECHANISM_HEIGHT_M: ParamRange = ParamRange::new(0.04, 0.07);
/// Height of the armrests above the sitting surface, metres.
pub const ARM_HEIGHT_ABOVE_SEAT_M: ParamRange = ParamRange::new(0.17, 0.25);
/// Width of the armrest pads, metres.
pub const ARM_WIDTH_M: ParamRange = ParamRange::new(0.04, 0.08);
/// Thickness of the armrest pads, metres.
pub const ARM_THICKNESS_M: ParamRange = ParamRange::new(0.02, 0.04);
/// Thickness of a solid wooden back panel, metres.
pub const BACK_PANEL_THICKNESS_M: ParamRange = ParamRange::new(0.015, 0.035);
/// Thickness of an upholstered office back, metres.
pub const UPHOLSTERED_BACK_THICKNESS_M: ParamRange = ParamRange::new(0.04, 0.07);
/// Height of the top rail of a slatted back, metres.
pub const TOP_RAIL_HEIGHT_M: ParamRange = ParamRange::new(0.04, 0.09);
/// Width of vertical slats (capped so that slats never touch), metres.
pub const VERTICAL_SLAT_WIDTH_M: ParamRange = ParamRange::new(0.015, 0.04);
/// Height of horizontal slats (capped so that slats never touch), metres.
pub const HORIZONTAL_SLAT_WIDTH_M: ParamRange = ParamRange::new(0.03, 0.06);
/// Number of vertical slats of a slatted back.
pub const VERTICAL_SLATS: [usize; 2] = [3, 6];
/// Number of horizontal slats of a slatted back.
pub const HORIZONTAL_SLATS: [usize; 2] = [2, 4];

/// Probability that a chair has arms.
const ARMS_PROBABILITY: f64 = 0.4;
/// Probability of a loose seat cushion on four-leg and sled chairs.
const CUSHION_PROBABILITY: f64 = 0.3;
/// Probability of splayed legs on four-leg chairs.
const SPLAY_PROBABILITY: f64 = 0.4;
/// How far a cushion sinks into the seat board, metres.
const CUSHION_SINK_M: f64 = 0.005;
/// Legs reach this far into the seat board, metres.
const JOINT_OVERLAP_M: f64 = 0.005;
/// Office seat shells are this much thinner than seat boards.
const OFFICE_SHELL_THICKNESS_RATIO: f64 = 0.6;
/// Number of arms of an office chair's star base.
const STAR_SPOKES: usize = 5;
/// Sides of round legs and tubes.
const ROUND_SEGMENTS: usize = 16;

/// How the seat is carried.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Base {
    FourLegs,
    Sled,
    Pedestal,
}

impl Base {
    fn name(self) -> &'static str {
        match self {
            Base::FourLegs => "four-legs",
            Base::Sled => "sled",
            Base::Pedestal => "pedestal",
        }
    }
}

/// The backrest construction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Back {
    Solid,
    Slatted,
}

impl Back {
    fn name(self) -> &'static str {
        match self {
            Back::Solid => "solid",
            Back::Slatted => "slatted",
        }
    }
}

/// Section of four-leg chair legs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LegStyle {
    Square,
    SquareTapered,
    Round,
    RoundTapered,
}

const BASES: [(Base, f64); 3] = [
    (Base::FourLegs, 0.5),
    (Base::Sled, 0.2),
    (Base::Pedestal, 0.3),
];
const BACKS: [(Back, f64); 2] = [(Back::Solid, 0.55), (Back::Slatted, 0.45)];
const LEG_STYLES: [(LegStyle, f64); 4] = [
    (LegStyle::Square, 0.3),
    (LegStyle::SquareTapered, 0.25),
    (LegStyle::Round, 0.25),
    (LegStyle::RoundTapered, 0.2),
];

/// The dimensions every sub-assembly is placed against (floor at y = 0, seat centred on x, z).
struct Layout {
    base: Base,
    seat_width_m: f64,
    seat_depth_m: f64,
    /// Top of the sitting surface (cushion included).
    seat_height_m: f64,
    board_top_m: f64,
    board_bottom_m: f64,
    back_top_m: f64,
    back_panel_bottom_m: f64,
    /// x of the two back uprights.
    stile_x_m: f64,
    /// z of the back plane where it meets the seat.
    back_z_m: f64,
    /// Thickness of legs, stiles and rails.
    member_m: f64,
    /// Tube radius of sled frames.
    tube_radius_m: f64,
    /// Whether uprights are round.
    round_members: bool,
    frame_colour: [f32; 3],
}

/// The choices that name the variant, drawn first from the seed.
#[derive(Clone, Copy, Debug)]
struct Choices {
    base: Base,
    back: Back,
    arms: bool,
}

impl Choices {
    fn draw(s: &mut Sampler) -> Self {
        Self {
            base: s.pick(&BASES),
            back: s.pick(&BACKS),
            arms: s.chance(ARMS_PROBABILITY),
        }
    }

    fn variant(&self) -> String {
        let Self { base, back, arms } = self;
        format!(
            "chair/{}/{}/{}",
            base.name(),
            back.name(),
            if *arms { "arms" } else { "no-arms" }
        )
    }
}

/// The variant of the model for `seed`, without building it.
pub(crate) fn variant(seed: u64) -> String {
    Choices::draw(&mut Sampler::new(seed)).variant()
}

/// Generates the chair for `seed`.
pub(crate) fn generate(seed: u64) -> FamilyOutput {
    let mut s = Sampler::new(seed);
    let mut b = ModelBuilder::new();
    let choices = Choices::draw(&mut s);
    let Choices { base, back, arms } = choices;

    let wood = palette::draw(&mut s, &palette::WOODS);
    let metal = palette::draw(&mut s, &palette::METALS);
    let fabric = palette::draw(&mut s, &palette::FABRICS);
    let plastic = palette::jitter(&mut s, palette::BLACK_PLASTIC);

    let seat_width_m = s.uniform("seat_width_m", SEAT_WIDTH_M);
    let seat_depth_m = s.uniform("seat_depth_m", SEAT_DEPTH_M);
    let seat_height_m = s.uniform(
        "seat_height_m",
        if base == Base::Pedestal {
            OFFICE_SEAT_HEIGHT_M
        } else {
            SEAT_HEIGHT_M
        },
    );
    let board_m = s.uniform("seat_thickness_m", SEAT_THICKNESS_M)
        * if base == Base::Pedestal {
            OFFICE_SHELL_THICKNESS_RATIO
        } else {
            1.0
        };
    let cushion_m = if base == Base::Pedestal || s.chance(CUSHION_PROBABILITY) {
        s.uniform("cushion_thickness_m", CUSHION_THICKNESS_M)
    } else {
        0.0
    };
    let back_height_m = s.uniform("back_height_m", BACK_HEIGHT_M);
    let back_gap_m = s.uniform("back_gap_m", BACK_GAP_M);
    let tilt_rad = s.uniform("back_tilt_rad", BACK_TILT_RAD);
    let member_m = s.uniform("leg_thickness_m", LEG_THICKNESS_M);
    let leg_style = s.pick(&LEG_STYLES);
    // Drawn for every base so that the draws after them do not depend on it; recorded only
    // where they shape the chair.
    let leg_inset_m = LEG_INSET_M.lerp(s.unit());
    let tube_radius_m = SLED_TUBE_RADIUS_M.lerp(s.unit());
    match base {
        Base::FourLegs => s.record("leg_inset_m", leg_inset_m),
        Base::Sled => s.record("tube_radius_m", tube_radius_m),
        Base::Pedestal => {}
    }

    let board_top_m = seat_height_m - cushion_m;
    let stile_x_m = match base {
        Base::FourLegs => seat_width_m / 2.0 - leg_inset_m - member_m / 2.0,
        Base::Sled => seat_width_m / 2.0 - 0.02 - tube_radius_m,
        Base::Pedestal => seat_width_m / 2.0 - member_m / 2.0,
    };
    let back_z_m = match base {
        Base::Pedestal => -seat_depth_m / 2.0 - 0.02,
        Base::FourLegs => -seat_depth_m / 2.0 + leg_inset_m + member_m / 2.0,
        Base::Sled => -seat_depth_m / 2.0 + tube_radius_m,
    };
    let layout = Layout {
        base,
        seat_width_m,
        seat_depth_m,
        seat_height_m,
        board_top_m,
        board_bottom_m: board_top_m - board_m,
        back_top_m: seat_height_m + back_height_m,
        back_panel_bottom_m: seat_height_m + back_gap_m,
        stile_x_m,
        back_z_m,
        member_m,
        tube_radius_m,
        round_members: matches!(leg_style, LegStyle::Round | LegStyle::RoundTapered),
        frame_colour: if base == Base::FourLegs { wood } else { metal },
    };

    // Seat board (or shell) and cushion.
    let seat_colour = match base {
        Base::Pedestal => plastic,
        _ => wood,
    };
    b.add_part(
        "seat",
        &rounded_box(
            Vec3::new(seat_width_m / 2.0, board_m / 2.0, seat_depth_m / 2.0),
            (board_m * 0.3).min(0.012),
            2,
        )
        .translated(Vec3::new(0.0, board_top_m - board_m / 2.0, 0.0)),
        seat_colour,
    );
    if cushion_m > 0.0 {
        let half_y = (cushion_m + CUSHION_SINK_M) / 2.0;
        b.add_part(
            "cushion",
            &rounded_box(
                Vec3::new(seat_width_m / 2.0 - 0.01, half_y, seat_depth_m / 2.0 - 0.01),
                cushion_m * 0.5,
                3,
            )
            .translated(Vec3::new(0.0, seat_height_m - half_y, 0.0)),
            fabric,
        );
    }

    match base {
        Base::FourLegs => four_legs(&mut s, &mut b, &layout, leg_style, leg_inset_m),
        Base::Sled => sled(&mut s, &mut b, &layout),
        Base::Pedestal => pedestal(&mut s, &mut b, &layout, plastic, metal),
    }
    let back_colour = if base == Base::Pedestal || s.chance(0.25) {
        fabric
    } else {
        wood
    };
    backrest(&mut s, &mut b, &layout, back, tilt_rad, back_colour);
    if arms {
        armrests(&mut s, &mut b, &layout, plastic);
    }

    let (mesh, parts) = b.finish();
    FamilyOutput {
        mesh,
        parts,
        variant: choices.variant(),
        parameters: s.into_parameters(),
    }
}

/// A straight member of square or round section between two points.
fn member(from: Vec3, to: Vec3, thickness_m: f64, round: bool) -> super::parts::Shape {
    if round {
        frustum_between(
            from,
            to,
            thickness_m / 2.0,
            thickness_m / 2.0,
            ROUND_SEGMENTS,
        )
    } else {
        let axis = to - from;
        let length = axis.norm();
        let rotation =
            Rotation3::rotation_between(&Vector3::y(), &axis).unwrap_or_else(Rotation3::identity);
        cuboid(Vec3::new(
            thickness_m / 2.0,
            length / 2.0,
            thickness_m / 2.0,
        ))
        .rotated(&rotation)
        .translated((from + to) / 2.0)
    }
}

/// Four legs, optionally splayed and tapered, with optional stretchers and apron.
fn four_legs(s: &mut Sampler, b: &mut ModelBuilder, l: &Layout, style: LegStyle, inset_m: f64) {
    let splay_rad = if s.chance(SPLAY_PROBABILITY) {
        s.uniform("leg_splay_rad", LEG_SPLAY_RAD)
    } else {
        0.0
    };
    let taper = match style {
        LegStyle::SquareTapered | LegStyle::RoundTapered => {
            s.uniform("leg_taper_ratio", LEG_TAPER_RATIO)
        }
        _ => 1.0,
    };
    let half_m = l.member_m / 2.0;
    let leg_x = l.seat_width_m / 2.0 - inset_m - half_m;
    let leg_z = l.seat_depth_m / 2.0 - inset_m - half_m;
    let top_y = l.board_bottom_m + JOINT_OVERLAP_M;
    let spread = top_y * splay_rad.tan();
    let leg_axis = |sx: f64, sz: f64| {
        let top = Vec3::new(sx * leg_x, top_y, sz * leg_z);
        let foot = Vec3::new(sx * (leg_x + spread), 0.0, sz * (leg_z + spread));
        (foot, top)
    };
    for sx in [-1.0, 1.0] {
        for sz in [-1.0, 1.0] {
            let (foot, top) = leg_axis(sx, sz);
            let shape = if l.round_members {
                frustum_between(foot, top, half_m * taper, half_m, ROUND_SEGMENTS)
            } else {
                hexahedron(std::array::from_fn(|k| {
                    let sign = |bit: usize| if k & bit != 0 { 1.0 } else { -1.0 };
                    let (centre, half) = if k & 2 != 0 {
                        (top, half_m)
                    } else {
                        (foot, half_m * taper)
                    };
                    centre + Vec3::new(sign(1) * half, 0.0, sign(4) * half)
                }))
            };
            b.add_part("leg", &shape, l.frame_colour);
        }
    }
    let at_height = |sx: f64, sz: f64, y: f64| {
        let (foot, top) = leg_axis(sx, sz);
        foot + (top - foot) * (y / top_y)
    };
    if s.chance(0.35) {
        let y = s.uniform("stretcher_height_m", STRETCHER_HEIGHT_M);
        let r = l.member_m * 0.3;
        for sx in [-1.0, 1.0] {
            let shape = frustum_between(
                at_height(sx, -1.0, y),
                at_height(sx, 1.0, y),
                r,
                r,
                ROUND_SEGMENTS,
            );
            b.add_part("stretcher", &shape, l.frame_colour);
        }
        for sz in [-1.0, 1.0] {
            let shape = frustum_between(
                at_height(-1.0, sz, y + 0.05),
                at_height(1.0, sz, y + 0.05),
                r,
                r,
                ROUND_SEGMENTS,
            );
            b.add_part("stretcher", &shape, l.frame_colour);
        }
    }
    if s.chance(0.5) {
        let height_m = s.uniform("apron_height_m", APRON_HEIGHT_M);
        let y0 = l.board_bottom_m - height_m;
        let y1 = l.board_bottom_m + JOINT_OVERLAP_M;
        let t = 0.009;
        for sz in [-1.0, 1.0] {
            let z = sz * leg_z;
            let shape = cuboid_between(Vec3::new(-leg_x, y0, z - t), Vec3::new(leg_x, y1, z + t));
            b.add_part("apron", &shape, l.frame_colour);
        }
        for sx in [-1.0, 1.0] {
            let x = sx * leg_x;
            let shape = cuboid_between(Vec3::new(x - t, y0, -leg_z), Vec3::new(x + t, y1, leg_z));
            b.add_part("apron", &shape, l.frame_colour);
        }
    }
}

/// Two tubular sled runners joined under the seat.
fn sled(s: &mut Sampler, b: &mut ModelBuilder, l: &Layout) {
    let r = l.tube_radius_m;
    let x = l.stile_x_m;
    let z_front_foot = l.seat_depth_m / 2.0 + s.between(0.0, 0.04);
    let z_back_foot = -l.seat_depth_m / 2.0 - s.between(0.0, 0.03);
    let top_y = l.board_bottom_m - r;
    let z_front_top = l.seat_depth_m / 2.0 - 0.04;
    let z_back_top = -l.seat_depth_m / 2.0 + 0.04;
    for sx in [-1.0, 1.0] {
        let xs = sx * x;
        b.add_part(
            "runner",
            &tube(
                Vec3::new(xs, r, z_back_foot),
                Vec3::new(xs, r, z_front_foot),
                r,
                ROUND_SEGMENTS,
            ),
            l.frame_colour,
        );
        for (foot_z, top_z) in [(z_front_foot, z_front_top), (z_back_foot, z_back_top)] {
            b.add_part(
                "frame",
                &tube(
                    Vec3::new(xs, r, foot_z),
                    Vec3::new(xs, top_y, top_z),
                    r,
                    ROUND_SEGMENTS,
                ),
                l.frame_colour,
            );
        }
        b.add_part(
            "frame",
            &tube(
                Vec3::new(xs, top_y, z_back_top),
                Vec3::new(xs, top_y, z_front_top),
                r,
                ROUND_SEGMENTS,
            ),
            l.frame_colour,
        );
    }
    for z in [z_front_top, z_back_top] {
        b.add_part(
            "frame",
            &tube(
                Vec3::new(-x, top_y, z),
                Vec3::new(x, top_y, z),
                r,
                ROUND_SEGMENTS,
            ),
            l.frame_colour,
        );
    }
}

/// An office chair's gas column, tilt mechanism and five-star base with casters.
fn pedestal(
    s: &mut Sampler,
    b: &mut ModelBuilder,
    l: &Layout,
    plastic: [f32; 3],
    chrome: [f32; 3],
) {
    let star_r = s.uniform("star_base_radius_m", STAR_BASE_RADIUS_M);
    let caster_r = s.uniform("caster_radius_m", CASTER_RADIUS_M);
    let mechanism_m = s.uniform("mechanism_height_m", MECHANISM_HEIGHT_M);
    let yaw0 = s.between(0.0, TAU / STAR_SPOKES as f64);
    let tip_y = 2.0 * caster_r + 0.015;

    b.add_part(
        "mechanism",
        &cuboid(Vec3::new(0.1, mechanism_m / 2.0, 0.1)).translated(Vec3::new(
            0.0,
            l.board_bottom_m - mechanism_m / 2.0 + JOINT_OVERLAP_M,
            -0.02,
        )),
        plastic,
    );
    let column_bottom = tip_y + 0.04;
    let mechanism_bottom = l.board_bottom_m - mechanism_m;
    let column_top = column_bottom + (mechanism_bottom - column_bottom) * 0.55;
    b.add_part(
        "column",
        &frustum_between(
            Vec3::new(0.0, column_bottom - 0.01, 0.0),
            Vec3::new(0.0, column_top, 0.0),
            0.03,
            0.03,
            20,
        ),
        plastic,
    );
    b.add_part(
        "piston",
        &frustum_between(
            Vec3::new(0.0, column_top - 0.02, 0.0),
            Vec3::new(0.0, mechanism_bottom + 0.01, 0.0),
            0.014,
            0.014,
            ROUND_SEGMENTS,
        ),
        chrome,
    );
    b.add_part(
        "hub",
        &frustum_between(
            Vec3::new(0.0, tip_y - 0.015, 0.0),
            Vec3::new(0.0, tip_y + 0.05, 0.0),
            0.055,
            0.045,
            20,
        ),
        plastic,
    );
    for k in 0..STAR_SPOKES {
        let yaw = Rotation3::from_axis_angle(
            &Vector3::y_axis(),
            yaw0 + TAU * k as f64 / STAR_SPOKES as f64,
        );
        let spoke = hexahedron(std::array::from_fn(|c| {
            let tip = c & 1 != 0;
            let top = c & 2 != 0;
            let side = if c & 4 != 0 { 1.0 } else { -1.0 };
            let (x, y, half_z) = match (tip, top) {
                (false, false) => (0.0, tip_y - 0.015, 0.025),
                (false, true) => (0.0, tip_y + 0.03, 0.025),
                (true, false) => (star_r, tip_y - 0.012, 0.016),
                (true, true) => (star_r, tip_y + 0.012, 0.016),
            };
            Vec3::new(x, y, side * half_z)
        }));
        b.add_part("spoke", &spoke.rotated(&yaw), plastic);
        let wheel = frustum_between(
            Vec3::new(star_r, caster_r, -0.011),
            Vec3::new(star_r, caster_r, 0.011),
            caster_r,
            caster_r,
            12,
        );
        b.add_part("caster", &wheel.rotated(&yaw), plastic);
        let stem = frustum_between(
            Vec3::new(star_r, caster_r, 0.0),
            Vec3::new(star_r, tip_y, 0.0),
            0.007,
            0.007,
            8,
        );
        b.add_part("caster", &stem.rotated(&yaw), plastic);
    }
}

/// The backrest: uprights plus a panel or slats, leaned back by `tilt_rad` about the back edge
/// of the seat.
fn backrest(
    s: &mut Sampler,
    b: &mut ModelBuilder,
    l: &Layout,
    back: Back,
    tilt_rad: f64,
    panel_colour: [f32; 3],
) {
    let lean = Rotation3::from_axis_angle(&Vector3::x_axis(), -tilt_rad);
    let pivot = Vec3::new(0.0, l.board_top_m, l.back_z_m);
    let z = l.back_z_m;
    let add = |b: &mut ModelBuilder, name: &str, shape: super::parts::Shape, colour| {
        b.add_part(name, &shape.rotated_about(&lean, pivot), colour);
    };

    // Uprights: from under the seat (or, on office chairs with slats, from the panel bottom).
    let stile_bottom = match (l.base, back) {
        (Base::Pedestal, Back::Slatted) => l.back_panel_bottom_m,
        _ => l.board_bottom_m,
    };
    let has_stiles = !(l.base == Base::Pedestal && back == Back::Solid);
    if has_stiles {
        for sx in [-1.0, 1.0] {
            let from = Vec3::new(sx * l.stile_x_m, stile_bottom, z);
            let to = Vec3::new(sx * l.stile_x_m, l.back_top_m, z);
            let shape = if l.base == Base::Sled {
                tube(from, to, l.tube_radius_m, ROUND_SEGMENTS)
            } else {
                member(from, to, l.member_m * 0.9, l.round_members)
            };
            add(b, "stile", shape, l.frame_colour);
        }
    }
    if l.base == Base::Pedestal {
        // The spine that carries an office back from the mechanism.
        let spine_z = z - 0.045;
        let spine_top = l.back_panel_bottom_m + (l.back_top_m - l.back_panel_bottom_m) * 0.4;
        add(
            b,
            "spine",
            cuboid_between(
                Vec3::new(-0.03, l.board_bottom_m - 0.05, spine_z - 0.01),
                Vec3::new(0.03, spine_top, spine_z + 0.01),
            ),
            l.frame_colour,
        );
        b.add_part(
            "spine",
            &cuboid_between(
                Vec3::new(-0.03, l.board_bottom_m - 0.05, spine_z - 0.01),
                Vec3::new(0.03, l.board_bottom_m - 0.01, -l.seat_depth_m * 0.25),
            ),
            l.frame_colour,
        );
    }

    let span_x = l.stile_x_m;
    match back {
        Back::Solid => {
            let upholstered = l.base == Base::Pedestal;
            let (thickness_m, radius_m) = if upholstered {
                (
                    s.uniform("back_panel_thickness_m", UPHOLSTERED_BACK_THICKNESS_M),
                    0.02,
                )
            } else {
                (
                    s.uniform("back_panel_thickness_m", BACK_PANEL_THICKNESS_M),
                    0.005,
                )
            };
            let half = Vec3::new(
                span_x,
                (l.back_top_m - l.back_panel_bottom_m) / 2.0,
                thickness_m / 2.0,
            );
            let centre = Vec3::new(0.0, (l.back_top_m + l.back_panel_bottom_m) / 2.0, z);
            add(
                b,
                "back",
                rounded_box(half, radius_m, 2).translated(centre),
                panel_colour,
            );
        }
        Back::Slatted => {
            let rail_m = s.uniform("top_rail_height_m", TOP_RAIL_HEIGHT_M);
            let rail_t = l.member_m * 0.7;
            add(
                b,
                "rail",
                cuboid_between(
                    Vec3::new(-span_x, l.back_top_m - rail_m, z - rail_t / 2.0),
                    Vec3::new(span_x, l.back_top_m, z + rail_t / 2.0),
                ),
                l.frame_colour,
            );
            let lower_rail = l.base == Base::Pedestal || s.chance(0.6);
            let slat_bottom = if lower_rail {
                let top = l.back_panel_bottom_m + rail_m * 0.7;
                add(
                    b,
                    "rail",
                    cuboid_between(
                        Vec3::new(-span_x, l.back_panel_bottom_m, z - rail_t / 2.0),
                        Vec3::new(span_x, top, z + rail_t / 2.0),
                    ),
                    l.frame_colour,
                );
                top
            } else {
                l.board_top_m
            };
            let slat_top = l.back_top_m - rail_m;
            let slat_t = l.member_m * 0.5;
            if s.chance(0.6) {
                let n = s.count("slat_count", VERTICAL_SLATS[0], VERTICAL_SLATS[1]);
                let spacing = 2.0 * span_x / (n + 1) as f64;
                let width = s
                    .uniform("slat_width_m", VERTICAL_SLAT_WIDTH_M)
                    .min(spacing * 0.6);
                for i in 0..n {
                    let x = -span_x + spacing * (i + 1) as f64;
                    add(
                        b,
                        "slat",
                        cuboid_between(
                            Vec3::new(
                                x - width / 2.0,
                                slat_bottom - JOINT_OVERLAP_M,
                                z - slat_t / 2.0,
                            ),
                            Vec3::new(
                                x + width / 2.0,
                                slat_top + JOINT_OVERLAP_M,
                                z + slat_t / 2.0,
                            ),
                        ),
                        l.frame_colour,
                    );
                }
            } else {
                let n = s.count("slat_count", HORIZONTAL_SLATS[0], HORIZONTAL_SLATS[1]);
                let region = slat_top - slat_bottom;
                let spacing = region / (n + 1) as f64;
                let height = s
                    .uniform("slat_width_m", HORIZONTAL_SLAT_WIDTH_M)
                    .min(spacing * 0.6);
                for i in 0..n {
                    let y = slat_bottom + spacing * (i + 1) as f64;
                    add(
                        b,
                        "slat",
                        cuboid_between(
                            Vec3::new(-span_x, y - height / 2.0, z - slat_t / 2.0),
                            Vec3::new(span_x, y + height / 2.0, z + slat_t / 2.0),
                        ),
                        l.frame_colour,
                    );
                }
            }
        }
    }
}

/// Armrest pads on posts (two per side on four-leg and sled chairs, one on an office chair).
fn armrests(s: &mut Sampler, b: &mut ModelBuilder, l: &Layout, plastic: [f32; 3]) {
    let height_m = s.uniform("arm_height_above_seat_m", ARM_HEIGHT_ABOVE_SEAT_M);
    let width_m = s.uniform("arm_width_m", ARM_WIDTH_M);
    let thickness_m = s.uniform("arm_thickness_m", ARM_THICKNESS_M);
    let arm_top = l.seat_height_m + height_m;
    let office = l.base == Base::Pedestal;
    let x = if office {
        l.seat_width_m / 2.0 + 0.02 + width_m / 2.0 + s.between(0.0, 0.03)
    } else {
        l.seat_width_m / 2.0 - width_m / 2.0 + s.between(0.0, 0.03)
    };
    let z0 = -l.seat_depth_m / 2.0 + if office { 0.06 } else { 0.03 };
    let z1 = l.seat_depth_m / 2.0 - s.between(0.0, 0.06);
    let pad_colour = if office { plastic } else { l.frame_colour };
    for sx in [-1.0, 1.0] {
        let mirror = |shape: super::parts::Shape| {
            if sx < 0.0 { shape.mirrored_x() } else { shape }
        };
        let pad = rounded_box(
            Vec3::new(width_m / 2.0, thickness_m / 2.0, (z1 - z0) / 2.0),
            (thickness_m * 0.4).min(0.01),
            2,
        )
        .translated(Vec3::new(x, arm_top - thickness_m / 2.0, (z0 + z1) / 2.0));
        b.add_part("arm", &mirror(pad), pad_colour);
        let post_top = arm_top - thickness_m + JOINT_OVERLAP_M;
        if office {
            let zm = (z0 + z1) / 2.0;
            let post = cuboid_between(
                Vec3::new(x - 0.012, l.board_bottom_m - 0.045, zm - 0.025),
                Vec3::new(x + 0.012, post_top, zm + 0.025),
            );
            b.add_part("arm_post", &mirror(post), plastic);
            let bracket = cuboid_between(
                Vec3::new(
                    l.seat_width_m / 2.0 - 0.12,
                    l.board_bottom_m - 0.045,
                    zm - 0.025,
                ),
                Vec3::new(x, l.board_bottom_m - 0.02, zm + 0.025),
            );
            b.add_part("arm_post", &mirror(bracket), plastic);
        } else {
            for z in [z0 + 0.04, z1 - 0.04] {
                let from = Vec3::new(x, l.board_bottom_m, z);
                let to = Vec3::new(x, post_top, z);
                let post = if l.base == Base::Sled {
                    tube(from, to, l.tube_radius_m, ROUND_SEGMENTS)
                } else {
                    member(from, to, 0.025, l.round_members)
                };
                b.add_part("arm_post", &mirror(post), l.frame_colour);
            }
        }
    }
}
