//! Passenger cars: sedan, hatchback, SUV and van. A lower body extruded from a side profile
//! with wheel arches, a greenhouse (cabin) that narrows towards the roof with its windows in a
//! separate `window` material, B-pillars, four wheels (tyre and rim), bumpers, grille, head- and
//! tail-lights. The nose faces +z; +x is the car's left (the viewer's right seen from the front).
//!
//! Variant: `car/{sedan|hatchback|suv|van}`.

use std::f64::consts::PI;

use nalgebra::{Rotation3, Vector3};

use super::FamilyOutput;
use super::palette;
use super::params::{DimsRange, ParamRange, Sampler};
use super::parts::{
    ExtrusionSlots, ModelBuilder, Vec3, cuboid_between, extrusion, hexahedron, lathe,
};

/// Limits of the 3D box `(dx, dy, dz)` of every car, metres.
pub const DIMS_RANGE: DimsRange = DimsRange {
    min_m: [1.68, 1.40, 3.80],
    max_m: [2.05, 2.10, 5.42],
};

/// The parameter ranges of one body type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyRanges {
    /// Overall length (z), metres.
    pub length_m: ParamRange,
    /// Overall width (x) without mirrors, metres.
    pub width_m: ParamRange,
    /// Overall height (y), metres.
    pub height_m: ParamRange,
    /// Wheel (tyre) radius, metres.
    pub wheel_radius_m: ParamRange,
    /// Height of the underbody above the ground, metres.
    pub ground_clearance_m: ParamRange,
    /// Height of the beltline (bottom of the side windows) as a fraction of the height.
    pub beltline_ratio: ParamRange,
    /// Length of the hood (nose to windshield base) as a fraction of the length.
    pub hood_ratio: ParamRange,
    /// Length of the trunk deck as a fraction of the length (zero: the rear window reaches the
    /// tail).
    pub deck_ratio: ParamRange,
    /// Windshield angle from the horizontal, radians.
    pub windshield_angle_rad: ParamRange,
    /// Rear window angle from the horizontal, radians.
    pub rear_window_angle_rad: ParamRange,
    /// Wheelbase as a fraction of the length.
    pub wheelbase_ratio: ParamRange,
    /// Front overhang (nose to front axle) as a fraction of the length.
    pub front_overhang_ratio: ParamRange,
    /// Drop of the nose below the beltline, metres.
    pub nose_drop_m: ParamRange,
}

const fn deg(d: f64) -> f64 {
    d * PI / 180.0
}

/// Sedans (three-box: hood, cabin, trunk), e.g. 4.7 x 1.45 x 1.8 m.
pub const SEDAN: BodyRanges = BodyRanges {
    length_m: ParamRange::new(4.40, 4.95),
    width_m: ParamRange::new(1.75, 1.88),
    height_m: ParamRange::new(1.40, 1.50),
    wheel_radius_m: ParamRange::new(0.31, 0.34),
    ground_clearance_m: ParamRange::new(0.13, 0.16),
    beltline_ratio: ParamRange::new(0.62, 0.67),
    hood_ratio: ParamRange::new(0.24, 0.29),
    deck_ratio: ParamRange::new(0.12, 0.17),
    windshield_angle_rad: ParamRange::new(deg(25.0), deg(32.0)),
    rear_window_angle_rad: ParamRange::new(deg(24.0), deg(32.0)),
    wheelbase_ratio: ParamRange::new(0.57, 0.61),
    front_overhang_ratio: ParamRange::new(0.19, 0.22),
    nose_drop_m: ParamRange::new(0.12, 0.20),
};

/// Hatchbacks (two-box, steep rear hatch).
pub const HATCHBACK: BodyRanges = BodyRanges {
    length_m: ParamRange::new(3.80, 4.35),
    width_m: ParamRange::new(1.68, 1.80),
    height_m: ParamRange::new(1.42, 1.55),
    wheel_radius_m: ParamRange::new(0.29, 0.32),
    ground_clearance_m: ParamRange::new(0.13, 0.16),
    beltline_ratio: ParamRange::new(0.58, 0.64),
    hood_ratio: ParamRange::new(0.20, 0.25),
    deck_ratio: ParamRange::new(0.0, 0.0),
    windshield_angle_rad: ParamRange::new(deg(27.0), deg(34.0)),
    rear_window_angle_rad: ParamRange::new(deg(50.0), deg(65.0)),
    wheelbase_ratio: ParamRange::new(0.60, 0.64),
    front_overhang_ratio: ParamRange::new(0.18, 0.21),
    nose_drop_m: ParamRange::new(0.12, 0.20),
};

/// Sport utility vehicles (tall two-box, near-vertical tailgate).
pub const SUV: BodyRanges = BodyRanges {
    length_m: ParamRange::new(4.40, 4.90),
    width_m: ParamRange::new(1.80, 1.98),
    height_m: ParamRange::new(1.65, 1.85),
    wheel_radius_m: ParamRange::new(0.35, 0.39),
    ground_clearance_m: ParamRange::new(0.18, 0.23),
    beltline_ratio: ParamRange::new(0.56, 0.62),
    hood_ratio: ParamRange::new(0.20, 0.25),
    deck_ratio: ParamRange::new(0.0, 0.0),
    windshield_angle_rad: ParamRange::new(deg(30.0), deg(38.0)),
    rear_window_angle_rad: ParamRange::new(deg(65.0), deg(80.0)),
    wheelbase_ratio: ParamRange::new(0.58, 0.62),
    front_overhang_ratio: ParamRange::new(0.18, 0.21),
    nose_drop_m: ParamRange::new(0.05, 0.12),
};

/// Vans and minivans (one-box, short hood, vertical rear).
pub const VAN: BodyRanges = BodyRanges {
    length_m: ParamRange::new(4.80, 5.40),
    width_m: ParamRange::new(1.90, 2.05),
    height_m: ParamRange::new(1.85, 2.10),
    wheel_radius_m: ParamRange::new(0.32, 0.36),
    ground_clearance_m: ParamRange::new(0.15, 0.19),
    beltline_ratio: ParamRange::new(0.50, 0.56),
    hood_ratio: ParamRange::new(0.09, 0.14),
    deck_ratio: ParamRange::new(0.0, 0.0),
    windshield_angle_rad: ParamRange::new(deg(40.0), deg(55.0)),
    rear_window_angle_rad: ParamRange::new(deg(82.0), deg(88.0)),
    wheelbase_ratio: ParamRange::new(0.58, 0.63),
    front_overhang_ratio: ParamRange::new(0.15, 0.19),
    nose_drop_m: ParamRange::new(0.15, 0.28),
};

/// Tyre width, metres.
pub const TYRE_WIDTH_M: ParamRange = ParamRange::new(0.19, 0.26);
/// Narrowing of the greenhouse from beltline to roof on each side, metres.
pub const TUMBLEHOME_M: ParamRange = ParamRange::new(0.10, 0.18);

/// Width of each headlight, metres.
pub const HEADLIGHT_WIDTH_M: ParamRange = ParamRange::new(0.18, 0.32);

/// Sides of the wheels.
const WHEEL_SEGMENTS: usize = 24;
/// Steps of each wheel-arch semicircle.
const ARCH_STEPS: usize = 8;
/// Gap between tyre and wheel arch, metres.
const ARCH_GAP_M: f64 = 0.04;
/// Shortest roof (windshield top to rear window top), as a fraction of the length.
const MIN_ROOF_RATIO: f64 = 0.18;
/// How far the greenhouse reaches down into the lower body, metres.
const GREENHOUSE_SINK_M: f64 = 0.02;
/// How far lights, grille and pillars stand proud of the surface they sit on, metres.
const PROUD_M: f64 = 0.004;
/// Probability of roof rails on an SUV or van.
const ROOF_RAIL_PROBABILITY: f64 = 0.5;
/// Height of roof rails, metres.
const ROOF_RAIL_HEIGHT_M: f64 = 0.05;

/// Body types.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum BodyType {
    Sedan,
    Hatchback,
    Suv,
    Van,
}

impl BodyType {
    fn name(self) -> &'static str {
        match self {
            BodyType::Sedan => "sedan",
            BodyType::Hatchback => "hatchback",
            BodyType::Suv => "suv",
            BodyType::Van => "van",
        }
    }

    fn ranges(self) -> BodyRanges {
        match self {
            BodyType::Sedan => SEDAN,
            BodyType::Hatchback => HATCHBACK,
            BodyType::Suv => SUV,
            BodyType::Van => VAN,
        }
    }
}

const BODY_TYPES: [(BodyType, f64); 4] = [
    (BodyType::Sedan, 0.3),
    (BodyType::Hatchback, 0.25),
    (BodyType::Suv, 0.3),
    (BodyType::Van, 0.15),
];

/// The body ranges of a car variant name (`sedan`, `hatchback`, `suv`, `van`).
pub fn body_ranges(body_type: &str) -> Option<BodyRanges> {
    BODY_TYPES
        .iter()
        .map(|(t, _)| *t)
        .find(|t| t.name() == body_type)
        .map(BodyType::ranges)
}

/// The choices that name the variant, drawn first from the seed.
#[derive(Clone, Copy, Debug)]
struct Choices {
    body_type: BodyType,
}

impl Choices {
    fn draw(s: &mut Sampler) -> Self {
        Self {
            body_type: s.pick(&BODY_TYPES),
        }
    }

    fn variant(&self) -> String {
        format!("car/{}", self.body_type.name())
    }
}

/// The variant of the model for `seed`, without building it.
pub(crate) fn variant(seed: u64) -> String {
    Choices::draw(&mut Sampler::new(seed)).variant()
}

/// Generates the car for `seed`.
pub(crate) fn generate(seed: u64) -> FamilyOutput {
    let mut s = Sampler::new(seed);
    let mut b = ModelBuilder::new();
    let choices = Choices::draw(&mut s);
    let body_type = choices.body_type;
    let r = body_type.ranges();

    let paint = palette::draw(&mut s, &palette::CAR_PAINTS);
    let glass = palette::jitter(&mut s, palette::GLASS);
    let rubber = palette::jitter(&mut s, palette::RUBBER);
    let alloy = palette::jitter(&mut s, palette::ALLOY);
    let plastic = palette::jitter(&mut s, palette::BLACK_PLASTIC);
    let bumper_colour = if s.chance(0.6) { paint } else { plastic };

    let length = s.uniform("length_m", r.length_m);
    let width = s.uniform("width_m", r.width_m);
    let height = s.uniform("height_m", r.height_m);
    let wheel_r = s.uniform("wheel_radius_m", r.wheel_radius_m);
    let clearance = s.uniform("ground_clearance_m", r.ground_clearance_m);
    let belt = height * s.uniform("beltline_ratio", r.beltline_ratio);
    let hood = length * s.uniform("hood_ratio", r.hood_ratio);
    let deck = length * s.uniform("deck_ratio", r.deck_ratio);
    let windshield = s.uniform("windshield_angle_rad", r.windshield_angle_rad);
    let rear_window = s.uniform("rear_window_angle_rad", r.rear_window_angle_rad);
    let wheelbase = length * s.uniform("wheelbase_ratio", r.wheelbase_ratio);
    let front_overhang = length * s.uniform("front_overhang_ratio", r.front_overhang_ratio);
    let nose_drop = s.uniform("nose_drop_m", r.nose_drop_m);
    let tyre_w = s.uniform("tyre_width_m", TYRE_WIDTH_M);
    let tumblehome = s.uniform("tumblehome_m", TUMBLEHOME_M);
    let rails =
        matches!(body_type, BodyType::Suv | BodyType::Van) && s.chance(ROOF_RAIL_PROBABILITY);
    let roof = if rails {
        height - ROOF_RAIL_HEIGHT_M
    } else {
        height
    };

    let half_l = length / 2.0;
    let half_w = width / 2.0;
    let z_front_axle = half_l - front_overhang;
    let z_rear_axle = z_front_axle - wheelbase;
    let arch_r = (wheel_r + ARCH_GAP_M).min(belt - wheel_r - 0.08);

    // Lower body: side profile (z, y), counter-clockwise, from the rear along the underbody
    // (with both wheel arches) to the nose, back over the hood and deck to the tail.
    let nose_y = (belt - nose_drop).max(clearance + 0.3);
    let mut body = vec![[-half_l + 0.15, clearance]];
    for axle in [z_rear_axle, z_front_axle] {
        body.push([axle - arch_r, clearance]);
        for k in 0..=ARCH_STEPS {
            let theta = PI * (1.0 - k as f64 / ARCH_STEPS as f64);
            body.push([axle + arch_r * theta.cos(), wheel_r + arch_r * theta.sin()]);
        }
        body.push([axle + arch_r, clearance]);
    }
    let z_windshield = half_l - hood;
    body.extend([
        [half_l - 0.15, clearance],
        [half_l, clearance + 0.15],
        [half_l, nose_y],
        [half_l - 0.1, nose_y + 0.04],
        [z_windshield, belt],
    ]);
    let z_rear_glass = -half_l + if deck > 0.0 { deck } else { 0.04 };
    if deck > 0.0 {
        body.extend([[z_rear_glass, belt], [-half_l + 0.08, belt - 0.02]]);
    } else {
        body.push([-half_l + 0.05, belt]);
    }
    body.extend([[-half_l, belt - 0.12], [-half_l, clearance + 0.2]]);
    b.add_part(
        "body",
        &extrusion(&body, half_w, half_w, &ExtrusionSlots::default()),
        paint,
    );

    // Greenhouse: windshield, roof and rear window in the side view; the roof keeps a
    // minimum length by steepening both screens where needed.
    let glass_h = roof - belt;
    let mut windshield_run = glass_h / windshield.tan();
    let mut rear_run = glass_h / rear_window.tan();
    let available = z_windshield - z_rear_glass - MIN_ROOF_RATIO * length;
    if windshield_run + rear_run > available {
        let scale = available / (windshield_run + rear_run);
        windshield_run *= scale;
        rear_run *= scale;
    }
    let z_roof_front = z_windshield - windshield_run;
    let z_roof_rear = z_rear_glass + rear_run;
    let round = 0.06;
    let greenhouse = [
        [z_rear_glass, belt - GREENHOUSE_SINK_M],
        [z_windshield, belt - GREENHOUSE_SINK_M],
        [z_roof_front, roof - round * 0.5],
        [z_roof_front - round, roof],
        [z_roof_rear + round, roof],
        [z_roof_rear, roof - round * 0.5],
    ];
    // Slot 1 (glass): windshield, rear window and both sides.
    let slots = ExtrusionSlots {
        edges: vec![0, 1, 0, 0, 0, 1],
        caps: 1,
    };
    let low_half_w = half_w - 0.03;
    let high_half_w = low_half_w - tumblehome;
    let window = b.material("window", glass);
    let body_material = b.material("body", paint);
    b.add_with_slots(
        "greenhouse",
        &extrusion(&greenhouse, low_half_w, high_half_w, &slots),
        body_material,
        &[window],
    );

    // B-pillars on the side glass, halfway along the roof.
    let side_x = |y: f64| {
        let t = (y - (belt - GREENHOUSE_SINK_M)) / (roof - belt + GREENHOUSE_SINK_M);
        low_half_w + (high_half_w - low_half_w) * t
    };
    let z_pillar = (z_roof_front + z_roof_rear) / 2.0 + 0.1;
    for sx in [-1.0, 1.0] {
        let pillar = hexahedron(std::array::from_fn(|k| {
            let outer = k & 1 != 0;
            let y = if k & 2 != 0 { roof - 0.02 } else { belt - 0.01 };
            let z = z_pillar + if k & 4 != 0 { 0.05 } else { -0.05 };
            let x = side_x(y) + if outer { PROUD_M } else { -0.03 };
            Vec3::new(sx * x, y, z)
        }));
        b.add("pillar", &pillar, body_material);
    }

    // Wheels: tyre and rim, rotated from +y onto the x axis.
    let to_x = Rotation3::from_axis_angle(&Vector3::z_axis(), -PI / 2.0);
    let hw = tyre_w / 2.0;
    let tyre = lathe(
        &[
            [wheel_r - 0.05, -hw],
            [wheel_r - 0.015, -hw],
            [wheel_r, -hw + 0.025],
            [wheel_r, hw - 0.025],
            [wheel_r - 0.015, hw],
            [wheel_r - 0.05, hw],
        ],
        WHEEL_SEGMENTS,
        false,
    )
    .rotated(&to_x);
    let rim = lathe(
        &[[wheel_r * 0.64, -hw - 0.004], [wheel_r * 0.64, hw + 0.004]],
        WHEEL_SEGMENTS,
        false,
    )
    .rotated(&to_x);
    let wheel_x = half_w - hw - 0.02;
    for z in [z_front_axle, z_rear_axle] {
        for sx in [-1.0, 1.0] {
            let centre = Vec3::new(sx * wheel_x, wheel_r, z);
            b.add_part("tire", &tyre.clone().translated(centre), rubber);
            b.add_part("rim", &rim.clone().translated(centre), alloy);
        }
    }

    // Bumpers, grille and lights on the nose and tail faces.
    for sz in [-1.0, 1.0] {
        b.add_part(
            "bumper",
            &cuboid_between(
                Vec3::new(-(half_w - 0.02), clearance + 0.02, sz * (half_l - 0.15)),
                Vec3::new(half_w - 0.02, clearance + 0.17, sz * (half_l + 0.01)),
            ),
            bumper_colour,
        );
    }
    let light_w = s.uniform("headlight_width_m", HEADLIGHT_WIDTH_M);
    let headlight = palette::jitter(&mut s, palette::HEADLIGHT);
    let taillight = palette::jitter(&mut s, palette::TAILLIGHT);
    let light_h = (nose_y - clearance - 0.2).clamp(0.06, 0.12);
    for sx in [-1.0, 1.0] {
        let x0 = half_w - 0.08 - light_w;
        let x1 = half_w - 0.08;
        let head = cuboid_between(
            Vec3::new(x0, nose_y - 0.02 - light_h, half_l - 0.05),
            Vec3::new(x1, nose_y - 0.02, half_l + PROUD_M),
        );
        let tail_top = belt - 0.14;
        let tail = cuboid_between(
            Vec3::new(
                half_w - 0.06 - light_w * 0.8,
                tail_top - 0.1,
                -half_l - PROUD_M,
            ),
            Vec3::new(half_w - 0.06, tail_top, -half_l + 0.05),
        );
        let (head, tail) = if sx < 0.0 {
            (head.mirrored_x(), tail.mirrored_x())
        } else {
            (head, tail)
        };
        b.add_part("headlight", &head, headlight);
        b.add_part("taillight", &tail, taillight);
    }
    let grille_half = half_w - 0.13 - light_w;
    if grille_half > 0.1 {
        b.add_part(
            "grille",
            &cuboid_between(
                Vec3::new(
                    -grille_half,
                    (nose_y - 0.04 - 1.5 * light_h).max(clearance + 0.19),
                    half_l - 0.05,
                ),
                Vec3::new(grille_half, nose_y - 0.04, half_l + PROUD_M),
            ),
            plastic,
        );
    }
    if rails {
        for sx in [-1.0, 1.0] {
            let x = sx * (high_half_w - 0.06);
            b.add_part(
                "roof_rail",
                &cuboid_between(
                    Vec3::new(x - 0.015, roof - 0.01, z_roof_rear + 0.05),
                    Vec3::new(x + 0.015, height, z_roof_front - 0.1),
                ),
                plastic,
            );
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
