//! The built-in model families: every model of every category, over many seeds, is a valid,
//! finite mesh of closed, outward-wound parts, centred on its box, at realistic size; the
//! documented variants all occur; fronts face +z.

use std::collections::{BTreeSet, HashMap};

use nalgebra::Vector3;
use synth::category::Category;
use synth::mesh::Mesh;
use synth::procedural::{self, ProceduralModel, car, dims_range};

/// Seeds checked per category for the geometric invariants.
const SEEDS_PER_CATEGORY: u64 = 60;
/// Seeds over which every documented variant must appear.
const VARIETY_SEEDS: u64 = 200;
/// Seeds of the orientation checks.
const ORIENTATION_SEEDS: u64 = 40;
/// Largest allowed offset of the box centre from the origin, metres.
const CENTRE_TOLERANCE_M: f64 = 1e-5;
/// Largest allowed deviation of a vertex normal from unit length.
const NORMAL_LENGTH_TOLERANCE: f64 = 1e-5;
/// Triangle budget of one model: enough for detail, small enough to render hundreds per second.
const MAX_TRIANGLES: usize = 20_000;
/// Fewest triangles of any model.
const MIN_TRIANGLES: usize = 100;

fn position(mesh: &Mesh, i: u32) -> Vector3<f64> {
    Vector3::from(mesh.positions[i as usize].map(f64::from))
}

/// A position's bits with -0 folded onto +0, for welding.
fn weld_key(p: [f32; 3]) -> [u32; 3] {
    p.map(|c| (c + 0.0).to_bits())
}

/// For the triangles `range` of `mesh`, welded by position: the number of directed edges that
/// are not matched by exactly one opposite edge (0 for a closed, consistently oriented
/// surface), and the signed volume in cubic metres.
fn closedness(mesh: &Mesh, range: std::ops::Range<usize>) -> (usize, f64) {
    let mut ids: HashMap<[u32; 3], usize> = HashMap::new();
    let mut id = |i: u32| {
        let n = ids.len();
        *ids.entry(weld_key(mesh.positions[i as usize])).or_insert(n)
    };
    let mut edges: HashMap<(usize, usize), usize> = HashMap::new();
    let mut volume = 0.0;
    for t in &mesh.triangles[range] {
        let [a, b, c] = t.map(&mut id);
        for e in [(a, b), (b, c), (c, a)] {
            *edges.entry(e).or_default() += 1;
        }
        let [p0, p1, p2] = t.map(|i| position(mesh, i));
        volume += p0.dot(&p1.cross(&p2)) / 6.0;
    }
    let unmatched = edges
        .iter()
        .filter(|&(&(u, v), &n)| n != 1 || edges.get(&(v, u)) != Some(&1))
        .count();
    (unmatched, volume)
}

fn check_model(model: &ProceduralModel) {
    let what = format!("{} seed {} ({})", model.category, model.seed, model.variant);
    assert_eq!(
        model.variant,
        procedural::variant(model.category, model.seed),
        "{what}: the variant is known without building the model"
    );
    let mesh = &model.mesh;
    mesh.validate().unwrap_or_else(|e| panic!("{what}: {e}"));
    let n = mesh.triangle_count();
    assert!(
        (MIN_TRIANGLES..=MAX_TRIANGLES).contains(&n),
        "{what}: {n} triangles"
    );

    let (min, max) = mesh.aabb();
    let centre = (min + max) / 2.0;
    assert!(
        centre.norm() < CENTRE_TOLERANCE_M,
        "{what}: box centre {centre:?}"
    );
    let dims = mesh.dims();
    let range = dims_range(model.category);
    assert!(
        range.contains([dims.x, dims.y, dims.z]),
        "{what}: dims {dims:?} outside {range:?}"
    );

    for (i, normal) in mesh.normals.iter().enumerate() {
        let len = Vector3::from(normal.map(f64::from)).norm();
        assert!(
            (len - 1.0).abs() < NORMAL_LENGTH_TOLERANCE,
            "{what}: normal {i} has length {len}"
        );
    }
    for (i, t) in mesh.triangles.iter().enumerate() {
        let [p0, p1, p2] = t.map(|k| position(mesh, k));
        let face = (p1 - p0).cross(&(p2 - p0));
        let vertex_normals: Vector3<f64> = t
            .iter()
            .map(|&k| Vector3::from(mesh.normals[k as usize].map(f64::from)))
            .sum();
        assert!(
            face.dot(&vertex_normals) > 0.0,
            "{what}: triangle {i} is wound against its normals"
        );
    }

    // Parts tile the triangle list, and each is closed and outward.
    let mut next = 0;
    for part in &model.parts {
        assert_eq!(part.triangles.start, next, "{what}: parts leave a gap");
        next = part.triangles.end;
        let (unmatched, volume) = closedness(mesh, part.triangles.clone());
        assert_eq!(
            unmatched, 0,
            "{what}: part '{}' has {unmatched} unmatched edges",
            part.name
        );
        assert!(
            volume > 0.0,
            "{what}: part '{}' has signed volume {volume} m^3",
            part.name
        );
    }
    assert_eq!(next, n, "{what}: parts do not cover every triangle");

    // Materials: unique, non-empty names, colours in [0, 1], every one used.
    let names: BTreeSet<&str> = mesh.materials.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(
        names.len(),
        mesh.materials.len(),
        "{what}: duplicate materials"
    );
    assert!(names.iter().all(|n| !n.is_empty()));
    for m in &mesh.materials {
        assert!(
            m.base_color.iter().all(|c| (0.0..=1.0).contains(c)),
            "{what}: colour {:?}",
            m.base_color
        );
    }
    let used: BTreeSet<u32> = mesh.triangle_materials.iter().copied().collect();
    assert_eq!(used.len(), mesh.materials.len(), "{what}: unused materials");
}

fn check_category(category: Category) {
    for seed in 0..SEEDS_PER_CATEGORY {
        check_model(&procedural::build_model(category, seed));
    }
}

#[test]
fn chairs_are_valid_closed_outward_centred_and_realistic() {
    check_category(Category::Chair);
}

#[test]
fn tables_are_valid_closed_outward_centred_and_realistic() {
    check_category(Category::Table);
}

#[test]
fn sofas_are_valid_closed_outward_centred_and_realistic() {
    check_category(Category::Sofa);
}

#[test]
fn beds_are_valid_closed_outward_centred_and_realistic() {
    check_category(Category::Bed);
}

#[test]
fn cars_are_valid_closed_outward_centred_and_realistic() {
    check_category(Category::Car);
}

#[test]
fn pool_models_are_checked_too() {
    for category in Category::ALL {
        for index in 0..10 {
            let model = procedural::pool_model(category, 42, index);
            assert_eq!(
                model.seed,
                procedural::pool_seed(category, 42, index),
                "pool model {index} uses its derived seed"
            );
            check_model(&model);
        }
    }
}

#[test]
fn models_are_a_function_of_category_and_seed() {
    for category in Category::ALL {
        let a = procedural::build_model(category, 11);
        assert_eq!(a, procedural::build_model(category, 11));
        assert_ne!(a.mesh, procedural::build_model(category, 12).mesh);
        assert!(!a.parameters.is_empty());
    }
}

/// The `/`-separated choices of every variant over the variety seeds, one set per position.
/// (`check_model` asserts that `variant` names what `generate` builds.)
fn variant_choices(category: Category) -> Vec<BTreeSet<String>> {
    let mut choices: Vec<BTreeSet<String>> = Vec::new();
    for seed in 0..VARIETY_SEEDS {
        let variant = procedural::variant(category, seed);
        let mut fields = variant.split('/');
        assert_eq!(fields.next(), Some(category.name()), "variant {variant}");
        for (i, field) in fields.enumerate() {
            if choices.len() <= i {
                choices.push(BTreeSet::new());
            }
            choices[i].insert(field.to_owned());
        }
    }
    choices
}

fn set(items: &[&str]) -> BTreeSet<String> {
    items.iter().map(|s| (*s).to_owned()).collect()
}

#[test]
fn every_documented_variant_occurs() {
    assert_eq!(
        variant_choices(Category::Chair),
        vec![
            set(&["four-legs", "pedestal", "sled"]),
            set(&["slatted", "solid"]),
            set(&["arms", "no-arms"]),
        ]
    );
    assert_eq!(
        variant_choices(Category::Table),
        vec![
            set(&["coffee", "dining", "side"]),
            set(&["rect", "round"]),
            set(&["legs", "pedestal"]),
        ]
    );
    assert_eq!(
        variant_choices(Category::Sofa),
        vec![
            set(&["1-seat", "2-seat", "3-seat", "4-seat"]),
            set(&["arms", "no-arms"]),
            set(&["legs", "plinth"]),
        ]
    );
    assert_eq!(
        variant_choices(Category::Bed),
        vec![
            set(&["double", "king", "queen", "single"]),
            set(&["headboard", "no-headboard"]),
            set(&["footboard", "no-footboard"]),
        ]
    );
    assert_eq!(
        variant_choices(Category::Car),
        vec![set(&["hatchback", "sedan", "suv", "van"])]
    );
}

/// Mean z (metres) of the vertices of the parts named `name`, if there are any.
fn mean_z_of(model: &ProceduralModel, name: &str) -> Option<f64> {
    let mut sum = 0.0;
    let mut count = 0usize;
    for part in model.parts.iter().filter(|p| p.name == name) {
        for t in &model.mesh.triangles[part.triangles.clone()] {
            for &i in t {
                sum += position(&model.mesh, i).z;
                count += 1;
            }
        }
    }
    (count > 0).then(|| sum / count as f64)
}

#[test]
fn fronts_face_plus_z() {
    for seed in 0..ORIENTATION_SEEDS {
        let chair = procedural::build_model(Category::Chair, seed);
        let back = ["back", "rail", "slat"]
            .iter()
            .find_map(|n| mean_z_of(&chair, n))
            .expect("every chair has a back");
        assert!(back < 0.0, "chair seed {seed}: back at z = {back}");

        let sofa = procedural::build_model(Category::Sofa, seed);
        let seat = mean_z_of(&sofa, "seat_cushion").expect("seat cushions");
        let frame_top = sofa
            .mesh
            .positions
            .iter()
            .max_by(|a, b| a[1].total_cmp(&b[1]))
            .map(|p| f64::from(p[2]))
            .expect("vertices");
        assert!(
            seat > frame_top,
            "sofa seed {seed}: seat in front of the back"
        );

        let bed = procedural::build_model(Category::Bed, seed);
        let pillows = mean_z_of(&bed, "pillow").expect("pillows");
        assert!(pillows < 0.0, "bed seed {seed}: pillows at the head, -z");
        if let Some(head) = mean_z_of(&bed, "headboard") {
            assert!(head < 0.0, "bed seed {seed}: headboard at z = {head}");
        }
        if let Some(foot) = mean_z_of(&bed, "footboard") {
            assert!(foot > 0.0, "bed seed {seed}: footboard at z = {foot}");
        }

        let car = procedural::build_model(Category::Car, seed);
        let head = mean_z_of(&car, "headlight").expect("headlights");
        let tail = mean_z_of(&car, "taillight").expect("tail-lights");
        assert!(head > 0.0 && tail < 0.0, "car seed {seed}: nose at +z");
    }
}

#[test]
fn cars_have_windows_wheels_and_body_type_dimensions() {
    for seed in 0..SEEDS_PER_CATEGORY {
        let model = procedural::build_model(Category::Car, seed);
        let body_type = model.variant.trim_start_matches("car/");
        let ranges = car::body_ranges(body_type).expect("a documented body type");
        let dims = model.mesh.dims();
        // Bumpers and lights stand up to 2 cm proud of the body length.
        let what = format!("car seed {seed} ({body_type}) dims {dims:?}");
        assert!(ranges.width_m.contains(dims.x), "{what}");
        assert!(ranges.height_m.contains(dims.y), "{what}");
        assert!(
            dims.z >= ranges.length_m.min && dims.z <= ranges.length_m.max + 0.02,
            "{what}"
        );
        let window = model
            .mesh
            .materials
            .iter()
            .position(|m| m.name == "window")
            .expect("a window material") as u32;
        assert!(model.mesh.triangle_materials.contains(&window));
        let tires = model.parts.iter().filter(|p| p.name == "tire").count();
        assert_eq!(tires, 4, "{what}");
    }
}

#[test]
fn a_sedan_is_about_the_size_of_a_real_one() {
    // A mid-size sedan: about 4.7 m long, 1.45 m tall and 1.8 m wide.
    let seed = (0..VARIETY_SEEDS)
        .find(|&seed| procedural::variant(Category::Car, seed) == "car/sedan")
        .expect("a sedan among the variety seeds");
    let sedan = procedural::build_model(Category::Car, seed);
    let d = sedan.mesh.dims();
    assert!((d.z - 4.7).abs() < 0.35, "length {}", d.z);
    assert!((d.y - 1.45).abs() < 0.06, "height {}", d.y);
    assert!((d.x - 1.8).abs() < 0.1, "width {}", d.x);
}
