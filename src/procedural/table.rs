//! Tables: dining, coffee and side tables; rectangular or round tops; on four (or three) legs
//! or on a pedestal. Rectangular tops have their long side along x; tables have no preferred
//! front, so +z is simply one long side.
//!
//! Variant: `table/{dining|coffee|side}/{rect|round}/{legs|pedestal}`.

use std::f64::consts::{PI, TAU};

use nalgebra::{Rotation3, Vector3};

use super::FamilyOutput;
use super::palette;
use super::params::{DimsRange, ParamRange, Sampler};
use super::parts::{
    ModelBuilder, Shape, Vec3, cuboid, cuboid_between, frustum_between, hexahedron, lathe,
    rounded_box,
};

/// Limits of the 3D box `(dx, dy, dz)` of every table, metres.
pub const DIMS_RANGE: DimsRange = DimsRange {
    min_m: [0.40, 0.38, 0.40],
    max_m: [2.20, 0.78, 1.30],
};

/// Height (floor to top surface) of dining tables, metres.
pub const DINING_HEIGHT_M: ParamRange = ParamRange::new(0.72, 0.78);
/// Height of coffee tables, metres.
pub const COFFEE_HEIGHT_M: ParamRange = ParamRange::new(0.38, 0.48);
/// Height of side tables, metres.
pub const SIDE_HEIGHT_M: ParamRange = ParamRange::new(0.50, 0.65);
/// Length (x) of rectangular dining tables, metres.
pub const DINING_LENGTH_M: ParamRange = ParamRange::new(1.20, 2.20);
/// Width (z) of rectangular dining tables, metres.
pub const DINING_WIDTH_M: ParamRange = ParamRange::new(0.75, 1.00);
/// Diameter of round dining tables, metres.
pub const DINING_DIAMETER_M: ParamRange = ParamRange::new(0.90, 1.30);
/// Length (x) of rectangular coffee tables, metres.
pub const COFFEE_LENGTH_M: ParamRange = ParamRange::new(0.90, 1.30);
/// Width (z) of rectangular coffee tables, metres.
pub const COFFEE_WIDTH_M: ParamRange = ParamRange::new(0.50, 0.75);
/// Diameter of round coffee tables, metres.
pub const COFFEE_DIAMETER_M: ParamRange = ParamRange::new(0.60, 1.00);
/// Side length of (near-square) rectangular side tables, metres.
pub const SIDE_SIZE_M: ParamRange = ParamRange::new(0.40, 0.60);
/// Diameter of round side tables, metres.
pub const SIDE_DIAMETER_M: ParamRange = ParamRange::new(0.40, 0.60);
/// Thickness of the top, metres.
pub const TOP_THICKNESS_M: ParamRange = ParamRange::new(0.02, 0.05);
/// Thickness of the legs, metres.
pub const LEG_THICKNESS_M: ParamRange = ParamRange::new(0.03, 0.08);
/// Inset of the legs from the edge of the top, metres.
pub const LEG_INSET_M: ParamRange = ParamRange::new(0.02, 0.10);
/// Height of the apron under the top, metres.
pub const APRON_HEIGHT_M: ParamRange = ParamRange::new(0.05, 0.10);
/// Height of a lower shelf above the floor, metres.
pub const SHELF_HEIGHT_M: ParamRange = ParamRange::new(0.08, 0.20);
/// Radius of a pedestal column, metres.
pub const COLUMN_RADIUS_M: ParamRange = ParamRange::new(0.03, 0.07);
/// Radius of a pedestal's foot (disc or cross), as a fraction of the top's half size.
pub const FOOT_RADIUS_RATIO: ParamRange = ParamRange::new(0.55, 0.8);

/// Sides of round tops.
const ROUND_TOP_SEGMENTS: usize = 48;
/// Sides of legs and columns.
const ROUND_SEGMENTS: usize = 16;
/// Legs reach this far into the top, metres.
const JOINT_OVERLAP_M: f64 = 0.005;
/// Rectangular tables longer than this stand on two pedestals, metres.
const TWIN_PEDESTAL_LENGTH_M: f64 = 1.0;

/// What the table is for (sets its size).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Dining,
    Coffee,
    Side,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Dining => "dining",
            Kind::Coffee => "coffee",
            Kind::Side => "side",
        }
    }
}

/// Leg sections.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LegStyle {
    Square,
    Tapered,
    Round,
    Turned,
}

const KINDS: [(Kind, f64); 3] = [
    (Kind::Dining, 0.45),
    (Kind::Coffee, 0.3),
    (Kind::Side, 0.25),
];
const LEG_STYLES: [(LegStyle, f64); 4] = [
    (LegStyle::Square, 0.3),
    (LegStyle::Tapered, 0.25),
    (LegStyle::Round, 0.25),
    (LegStyle::Turned, 0.2),
];

/// The choices that name the variant, drawn first from the seed.
#[derive(Clone, Copy, Debug)]
struct Choices {
    kind: Kind,
    round: bool,
    pedestal: bool,
}

impl Choices {
    fn draw(s: &mut Sampler) -> Self {
        let kind = s.pick(&KINDS);
        let round = s.chance(match kind {
            Kind::Dining => 0.3,
            Kind::Coffee => 0.35,
            Kind::Side => 0.5,
        });
        let pedestal = s.chance(if round { 0.5 } else { 0.25 });
        Self {
            kind,
            round,
            pedestal,
        }
    }

    fn variant(&self) -> String {
        let Self {
            kind,
            round,
            pedestal,
        } = self;
        format!(
            "table/{}/{}/{}",
            kind.name(),
            if *round { "round" } else { "rect" },
            if *pedestal { "pedestal" } else { "legs" }
        )
    }
}

/// The variant of the model for `seed`, without building it.
pub(crate) fn variant(seed: u64) -> String {
    Choices::draw(&mut Sampler::new(seed)).variant()
}

/// Generates the table for `seed`.
pub(crate) fn generate(seed: u64) -> FamilyOutput {
    let mut s = Sampler::new(seed);
    let mut b = ModelBuilder::new();
    let choices = Choices::draw(&mut s);
    let Choices {
        kind,
        round,
        pedestal,
    } = choices;

    let wood = palette::draw(&mut s, &palette::WOODS);
    let base_colour = if s.chance(0.3) {
        palette::draw(&mut s, &palette::METALS)
    } else {
        wood
    };

    let height_m = s.uniform(
        "height_m",
        match kind {
            Kind::Dining => DINING_HEIGHT_M,
            Kind::Coffee => COFFEE_HEIGHT_M,
            Kind::Side => SIDE_HEIGHT_M,
        },
    );
    // Half sizes of the top along x and z.
    let (half_x, half_z) = if round {
        let d = s.uniform(
            "diameter_m",
            match kind {
                Kind::Dining => DINING_DIAMETER_M,
                Kind::Coffee => COFFEE_DIAMETER_M,
                Kind::Side => SIDE_DIAMETER_M,
            },
        );
        (d / 2.0, d / 2.0)
    } else {
        let (length, width) = match kind {
            Kind::Dining => (
                s.uniform("length_m", DINING_LENGTH_M),
                s.uniform("width_m", DINING_WIDTH_M),
            ),
            Kind::Coffee => (
                s.uniform("length_m", COFFEE_LENGTH_M),
                s.uniform("width_m", COFFEE_WIDTH_M),
            ),
            Kind::Side => {
                let a = s.uniform("length_m", SIDE_SIZE_M);
                let b = s.uniform("width_m", SIDE_SIZE_M);
                (a.max(b), a.min(b))
            }
        };
        (length / 2.0, width / 2.0)
    };
    let top_m = s.uniform("top_thickness_m", TOP_THICKNESS_M);
    let under_top = height_m - top_m;

    // The top.
    let top = if round {
        let bevel = top_m * s.between(0.1, 0.4);
        lathe(
            &[
                [half_x - bevel, under_top],
                [half_x, under_top + bevel],
                [half_x, height_m],
            ],
            ROUND_TOP_SEGMENTS,
            false,
        )
    } else {
        rounded_box(
            Vec3::new(half_x, top_m / 2.0, half_z),
            s.between(0.0, top_m * 0.45),
            2,
        )
        .translated(Vec3::new(0.0, height_m - top_m / 2.0, 0.0))
    };
    b.add_part("top", &top, wood);

    if pedestal {
        let column_r = s.uniform("column_radius_m", COLUMN_RADIUS_M);
        let foot_ratio = s.uniform("foot_radius_ratio", FOOT_RADIUS_RATIO);
        let cross_feet = s.chance(0.4);
        let twin = !round && 2.0 * half_x > TWIN_PEDESTAL_LENGTH_M;
        let foot_r = foot_ratio * half_z;
        let centres: Vec<f64> = if twin {
            let x = half_x - foot_r - s.between(0.05, 0.2);
            vec![-x, x]
        } else {
            vec![0.0]
        };
        for x in centres {
            pedestal_base(
                &mut b,
                Vec3::new(x, 0.0, 0.0),
                under_top + JOINT_OVERLAP_M,
                column_r,
                foot_r,
                cross_feet,
                base_colour,
            );
        }
        if twin {
            // A stretcher between the two pedestals.
            let x = half_x - foot_r;
            b.add_part(
                "stretcher",
                &cuboid_between(
                    Vec3::new(-x, under_top * 0.35, -column_r * 0.5),
                    Vec3::new(x, under_top * 0.35 + 0.06, column_r * 0.5),
                ),
                base_colour,
            );
        }
    } else {
        let top = Top {
            kind,
            round,
            half_x_m: half_x,
            half_z_m: half_z,
            under_top_m: under_top,
        };
        legs(&mut s, &mut b, &top, base_colour, wood);
    }

    let (mesh, parts) = b.finish();
    FamilyOutput {
        mesh,
        parts,
        variant: choices.variant(),
        parameters: s.into_parameters(),
    }
}

/// A pedestal at `centre` (floor level): column from the floor to `top_y`, on a disc foot or
/// four cross feet of reach `foot_r`.
fn pedestal_base(
    b: &mut ModelBuilder,
    centre: Vec3,
    top_y: f64,
    column_r: f64,
    foot_r: f64,
    cross_feet: bool,
    colour: [f32; 3],
) {
    let foot_h = 0.03;
    let plate_r = (column_r * 2.5).min(foot_r);
    let column = lathe(
        &[
            [column_r * 1.6, foot_h],
            [column_r * 1.6, foot_h + 0.04],
            [column_r, foot_h + 0.12],
            [column_r, top_y - 0.05],
            [plate_r, top_y - 0.02],
            [plate_r, top_y],
        ],
        ROUND_SEGMENTS * 2,
        false,
    );
    b.add_part("column", &column.translated(centre), colour);
    if cross_feet {
        for k in 0..4 {
            let yaw =
                Rotation3::from_axis_angle(&Vector3::y_axis(), PI / 4.0 + TAU * k as f64 / 4.0);
            let foot = hexahedron(std::array::from_fn(|c| {
                let tip = c & 1 != 0;
                let top = c & 2 != 0;
                let side = if c & 4 != 0 { 1.0 } else { -1.0 };
                let x = if tip { foot_r } else { 0.0 };
                let y = match (tip, top) {
                    (_, false) => 0.0,
                    (false, true) => foot_h + 0.05,
                    (true, true) => foot_h,
                };
                Vec3::new(x, y, side * 0.03)
            }));
            b.add_part("foot", &foot.rotated(&yaw).translated(centre), colour);
        }
    } else {
        let disc = lathe(
            &[
                [foot_r, 0.0],
                [foot_r, foot_h * 0.5],
                [foot_r * 0.9, foot_h],
            ],
            ROUND_SEGMENTS * 3,
            false,
        );
        b.add_part("foot", &disc.translated(centre), colour);
    }
}

/// A turned leg profile from the floor to `length_m`, at most `radius_m` thick.
fn turned_leg(radius_m: f64, length_m: f64) -> Shape {
    let r = radius_m;
    let h = length_m;
    lathe(
        &[
            [r * 0.55, 0.0],
            [r * 0.7, h * 0.04],
            [r * 0.5, h * 0.12],
            [r * 0.62, h * 0.55],
            [r * 0.85, h * 0.66],
            [r * 0.55, h * 0.72],
            [r, h * 0.78],
            [r, h],
        ],
        ROUND_SEGMENTS,
        true,
    )
}

/// The table top the legs are placed against.
struct Top {
    kind: Kind,
    round: bool,
    half_x_m: f64,
    half_z_m: f64,
    /// Height of the underside of the top above the floor.
    under_top_m: f64,
}

/// Four legs (three on some small round tables), with an optional apron and lower shelf.
fn legs(
    s: &mut Sampler,
    b: &mut ModelBuilder,
    top: &Top,
    colour: [f32; 3],
    shelf_colour: [f32; 3],
) {
    let &Top {
        kind,
        round,
        half_x_m: half_x,
        half_z_m: half_z,
        under_top_m: under_top,
    } = top;
    let style = s.pick(&LEG_STYLES);
    let thickness = s.uniform("leg_thickness_m", LEG_THICKNESS_M);
    let inset = s.uniform("leg_inset_m", LEG_INSET_M);
    let half_t = thickness / 2.0;
    let length = under_top + JOINT_OVERLAP_M;
    let three = round && kind != Kind::Dining && s.chance(0.3);
    let positions: Vec<Vec3> = if round {
        let reach = (half_x - inset - half_t) * if three { 0.8 } else { 0.72 };
        let n = if three { 3 } else { 4 };
        let phase = if three { 0.0 } else { PI / 4.0 };
        (0..n)
            .map(|k| {
                let a = phase + TAU * k as f64 / n as f64;
                Vec3::new(reach * a.cos(), 0.0, reach * a.sin())
            })
            .collect()
    } else {
        let (x, z) = (half_x - inset - half_t, half_z - inset - half_t);
        vec![
            Vec3::new(-x, 0.0, -z),
            Vec3::new(x, 0.0, -z),
            Vec3::new(-x, 0.0, z),
            Vec3::new(x, 0.0, z),
        ]
    };
    for &p in &positions {
        let shape = match style {
            LegStyle::Square => cuboid(Vec3::new(half_t, length / 2.0, half_t))
                .translated(p + Vec3::new(0.0, length / 2.0, 0.0)),
            LegStyle::Tapered => hexahedron(std::array::from_fn(|k| {
                let sign = |bit: usize| if k & bit != 0 { 1.0 } else { -1.0 };
                let (y, half) = if k & 2 != 0 {
                    (length, half_t)
                } else {
                    (0.0, half_t * 0.55)
                };
                p + Vec3::new(sign(1) * half, y, sign(4) * half)
            })),
            LegStyle::Round => frustum_between(
                p,
                p + Vec3::new(0.0, length, 0.0),
                half_t,
                half_t,
                ROUND_SEGMENTS,
            ),
            LegStyle::Turned => turned_leg(half_t, length).translated(p),
        };
        b.add_part("leg", &shape, colour);
    }
    if !round && s.chance(if kind == Kind::Dining { 0.7 } else { 0.4 }) {
        let height = s.uniform("apron_height_m", APRON_HEIGHT_M);
        let (x, z) = (half_x - inset - half_t, half_z - inset - half_t);
        let t = 0.01;
        let y0 = under_top - height;
        let y1 = under_top + JOINT_OVERLAP_M;
        for sz in [-1.0, 1.0] {
            b.add_part(
                "apron",
                &cuboid_between(Vec3::new(-x, y0, sz * z - t), Vec3::new(x, y1, sz * z + t)),
                colour,
            );
        }
        for sx in [-1.0, 1.0] {
            b.add_part(
                "apron",
                &cuboid_between(Vec3::new(sx * x - t, y0, -z), Vec3::new(sx * x + t, y1, z)),
                colour,
            );
        }
    }
    if !round && kind != Kind::Dining && s.chance(0.35) {
        let y = s.uniform("shelf_height_m", SHELF_HEIGHT_M);
        let (x, z) = (half_x - inset, half_z - inset);
        b.add_part(
            "shelf",
            &cuboid_between(Vec3::new(-x, y, -z), Vec3::new(x, y + 0.018, z)),
            shelf_colour,
        );
    }
}
