//! The 16 objects of the scene (the paper's categories: cans, juice boxes, circuits, cars and
//! boxes) and their printed faces, painted from the skins and procedural patterns.
//!
//! Look-alike pairs are deliberate, as in the paper's object set: the *cola* can and its
//! *generic copy* share the layout with a slightly different print; the three *Sunny* juice boxes
//! share the layout and differ in colour (grey level) and picture.

use super::rng::SplitMix64;
use super::texture::{Canvas, Photo};

/// Texel size printed objects aim at, metres (0.4 mm: finer than a pixel at 0.5 m).
const PRINT_TEXEL_M: f64 = 0.0004;

/// The shape of an object, in its own frame (origin at the centre, z up), metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Shape {
    /// A box with these full extents along x, y, z.
    Cuboid { size: [f64; 3] },
    /// An upright cylinder.
    Cylinder { radius: f64, height: f64 },
}

impl Shape {
    /// Full extents along the object's x, y, z axes, metres.
    pub fn size(&self) -> [f64; 3] {
        match *self {
            Shape::Cuboid { size } => size,
            Shape::Cylinder { radius, height } => [2.0 * radius, 2.0 * radius, height],
        }
    }
}

/// An object before it is placed: name, category, shape and face prints.
///
/// Faces of a cuboid: `[+x, -x, +y, -y, +z]` (the bottom is never seen); of a cylinder:
/// `[side]` (the lid is procedural). Each canvas is painted as seen from outside, `v` down
/// (for the top, `v` runs towards `-y`).
pub(crate) struct Design {
    pub name: &'static str,
    pub category: &'static str,
    pub shape: Shape,
    pub faces: Vec<Canvas>,
}

/// The skins object prints are painted from; indices wrap around when fewer are loaded.
pub(crate) struct Skins<'a>(pub &'a [Photo]);

impl Skins<'_> {
    fn get(&self, i: usize) -> Option<&Photo> {
        if self.0.is_empty() {
            None
        } else {
            self.0.get(i % self.0.len())
        }
    }
}

// Indices of the built-in skins (see `texture::assets::SKINS`).
const CHELSEA: usize = 0;
const COFFEE: usize = 1;
const COINS: usize = 2;
const COLOR: usize = 3;
const LOGO: usize = 4;
const PAGE: usize = 5;
const ROCKET: usize = 6;
const TEXT: usize = 7;

fn pow2_texels(extent_m: f64) -> usize {
    let n = (extent_m / PRINT_TEXEL_M).max(1.0);
    let p = n.log2().round().clamp(4.0, 9.0);
    1usize << (p as u32)
}

/// A blank canvas for a face `eu` x `ev` metres.
fn face(eu: f64, ev: f64, value: f32) -> Canvas {
    Canvas::new(pow2_texels(eu), pow2_texels(ev), value)
}

fn photo(
    c: &mut Canvas,
    skins: &Skins,
    i: usize,
    rect: [f32; 4],
    gain: f32,
    bias: f32,
    flip: bool,
) {
    if let Some(p) = skins.get(i) {
        c.photo(rect, p, [0.0, 0.0, 1.0, 1.0], gain, bias, flip);
    }
}

fn photo_crop(
    c: &mut Canvas,
    skins: &Skins,
    i: usize,
    rect: [f32; 4],
    crop: [f32; 4],
    gain: f32,
    bias: f32,
) {
    if let Some(p) = skins.get(i) {
        c.photo(rect, p, crop, gain, bias, false);
    }
}

/// Cuboid faces `[+x, -x, +y, -y, +z]` for full size `s`: (width, height) in metres.
fn cuboid_face_sizes(s: [f64; 3]) -> [(f64, f64); 5] {
    [
        (s[1], s[2]),
        (s[1], s[2]),
        (s[0], s[2]),
        (s[0], s[2]),
        (s[0], s[1]),
    ]
}

/// A barcode of random bar widths.
fn barcode(c: &mut Canvas, rect: [f32; 4], rng: &mut SplitMix64) {
    c.rect(rect, 0.95);
    let [x0, y0, x1, y1] = rect;
    let mut x = x0 + 0.05 * (x1 - x0);
    while x < x1 - 0.05 * (x1 - x0) {
        let w = (x1 - x0) * rng.range(0.01, 0.035) as f32;
        if rng.uniform() < 0.6 {
            c.rect([x, y0 + 0.1 * (y1 - y0), x + w, y1 - 0.1 * (y1 - y0)], 0.05);
        }
        x += w;
    }
}

// ----------------------------------------------------------------------------------------------
// Cans
// ----------------------------------------------------------------------------------------------

const CAN_RADIUS: f64 = 0.033;
const CAN_HEIGHT: f64 = 0.122;

fn can_canvas(value: f32) -> Canvas {
    face(std::f64::consts::TAU * CAN_RADIUS, CAN_HEIGHT, value)
}

fn can_rims(c: &mut Canvas) {
    c.rect([0.0, 0.0, 1.0, 0.05], 0.72);
    c.rect([0.0, 0.95, 1.0, 1.0], 0.72);
}

/// The cola can; `generic` is its look-alike copy: same layout, slightly different print.
fn cola(skins: &Skins, generic: bool, rng: &mut SplitMix64) -> Design {
    let mut c = can_canvas(if generic { 0.27 } else { 0.21 });
    let (phase, half) = if generic { (0.17, 0.042) } else { (0.1, 0.05) };
    c.wave(0.6, 0.08, 1.0, phase, half, 0.93);
    c.wave(0.6, 0.08, 1.0, phase + 0.5, 0.012, 0.93);
    for k in 0..2 {
        let x = 0.08 + 0.5 * k as f32;
        let rect = if generic {
            [x + 0.03, 0.16, x + 0.3, 0.44]
        } else {
            [x, 0.12, x + 0.34, 0.46]
        };
        photo(&mut c, skins, LOGO, rect, 0.22, 0.55, generic);
    }
    c.text([0.05, 0.78, 0.95, 0.92], 2, 0.9, rng.next_u64());
    can_rims(&mut c);
    c.grain(0.03, rng.next_u64());
    Design {
        name: if generic { "cola_generic" } else { "cola" },
        category: "can",
        shape: Shape::Cylinder {
            radius: CAN_RADIUS,
            height: CAN_HEIGHT,
        },
        faces: vec![c],
    }
}

fn energy_can(skins: &Skins, rng: &mut SplitMix64) -> Design {
    let mut c = can_canvas(0.14);
    c.stripes([0.0, 0.05, 1.0, 0.95], 0.8, 0.07, 0.3, 0.78);
    c.rect([0.2, 0.25, 0.8, 0.7], 0.1);
    photo(
        &mut c,
        skins,
        ROCKET,
        [0.22, 0.27, 0.78, 0.68],
        0.2,
        0.5,
        false,
    );
    c.text([0.1, 0.74, 0.9, 0.9], 2, 0.85, rng.next_u64());
    can_rims(&mut c);
    c.grain(0.03, rng.next_u64());
    Design {
        name: "energy_drink",
        category: "can",
        shape: Shape::Cylinder {
            radius: CAN_RADIUS,
            height: CAN_HEIGHT,
        },
        faces: vec![c],
    }
}

fn beer_can(skins: &Skins, rng: &mut SplitMix64) -> Design {
    let mut c = can_canvas(0.78);
    photo(
        &mut c,
        skins,
        COINS,
        [0.0, 0.28, 0.5, 0.62],
        0.2,
        0.45,
        false,
    );
    photo(
        &mut c,
        skins,
        COINS,
        [0.5, 0.28, 1.0, 0.62],
        0.2,
        0.45,
        true,
    );
    c.checker([0.0, 0.66, 1.0, 0.74], 24, 1, 0.15, 0.85);
    c.text([0.1, 0.08, 0.9, 0.24], 2, 0.12, rng.next_u64());
    c.text([0.1, 0.77, 0.9, 0.92], 2, 0.2, rng.next_u64());
    can_rims(&mut c);
    c.grain(0.03, rng.next_u64());
    Design {
        name: "beer",
        category: "can",
        shape: Shape::Cylinder {
            radius: CAN_RADIUS,
            height: CAN_HEIGHT,
        },
        faces: vec![c],
    }
}

// ----------------------------------------------------------------------------------------------
// Juice boxes
// ----------------------------------------------------------------------------------------------

const JUICE_SIZE: [f64; 3] = [0.063, 0.040, 0.105];

/// A *Sunny* juice box: one layout, the flavour sets the colour (grey level) and the picture.
fn sunny_juice(skins: &Skins, flavour: usize, rng: &mut SplitMix64) -> Design {
    let (name, bg, pic) = match flavour {
        0 => ("juice_orange", 0.82, COFFEE),
        1 => ("juice_apple", 0.52, CHELSEA),
        _ => ("juice_peach", 0.67, COLOR),
    };
    let sizes = cuboid_face_sizes(JUICE_SIZE);
    let brand_seed = 0x5a5a_1234; // the brand's lettering is the same on every flavour
    let mut faces = Vec::with_capacity(5);
    for (i, &(eu, ev)) in sizes.iter().enumerate() {
        let mut c = face(eu, ev, bg);
        match i {
            2 | 3 => {
                // Front and back: brand band, picture, flavour name, wave.
                c.rect([0.0, 0.0, 1.0, 0.2], 0.16);
                c.text([0.1, 0.03, 0.9, 0.17], 1, 0.95, brand_seed);
                c.ellipse(0.8, 0.3, 0.12, 0.07, 0.95);
                c.frame([0.12, 0.27, 0.88, 0.68], 0.03, 0.1);
                photo(
                    &mut c,
                    skins,
                    pic,
                    [0.15, 0.29, 0.85, 0.66],
                    0.22,
                    0.5,
                    i == 3,
                );
                c.text([0.15, 0.72, 0.85, 0.82], 1, 0.1, rng.next_u64());
                c.wave(0.9, 0.03, 2.0, 0.0, 0.025, 0.2);
            }
            0 | 1 => {
                // Sides: nutrition facts.
                c.rect([0.0, 0.0, 1.0, 0.2], 0.16);
                c.rect([0.1, 0.3, 0.9, 0.85], 0.95);
                photo_crop(
                    &mut c,
                    skins,
                    PAGE,
                    [0.12, 0.32, 0.88, 0.83],
                    [0.0, 0.0, 0.6, 0.7],
                    0.25,
                    0.55,
                );
            }
            _ => {
                // Top: the straw hole and a fold line.
                c.rect([0.0, 0.45, 1.0, 0.55], bg * 0.8);
                c.ellipse(0.75, 0.3, 0.06, 0.1, 0.9);
                c.ellipse(0.75, 0.3, 0.03, 0.05, 0.3);
            }
        }
        c.grain(0.02, rng.next_u64());
        faces.push(c);
    }
    Design {
        name,
        category: "juice_box",
        shape: Shape::Cuboid { size: JUICE_SIZE },
        faces,
    }
}

/// A juice box of another brand: another layout.
fn other_juice(skins: &Skins, rng: &mut SplitMix64) -> Design {
    let size = [0.060, 0.038, 0.100];
    let mut faces = Vec::with_capacity(5);
    for (i, &(eu, ev)) in cuboid_face_sizes(size).iter().enumerate() {
        let mut c = face(eu, ev, 0.35);
        if i < 4 {
            c.stripes(
                [0.0, 0.0, 1.0, 1.0],
                std::f32::consts::FRAC_PI_2,
                0.25,
                0.5,
                0.6,
            );
            c.rect([0.1, 0.35, 0.9, 0.75], 0.92);
            photo_crop(
                &mut c,
                skins,
                TEXT,
                [0.12, 0.37, 0.88, 0.73],
                [0.1, 0.1, 0.9, 0.9],
                0.3,
                0.5,
            );
            c.text([0.1, 0.82, 0.9, 0.95], 1, 0.95, rng.next_u64());
        } else {
            c.ellipse(0.3, 0.5, 0.1, 0.15, 0.9);
        }
        c.grain(0.02, rng.next_u64());
        faces.push(c);
    }
    Design {
        name: "juice_tropic",
        category: "juice_box",
        shape: Shape::Cuboid { size },
        faces,
    }
}

// ----------------------------------------------------------------------------------------------
// Circuits
// ----------------------------------------------------------------------------------------------

fn circuit(k: usize, rng: &mut SplitMix64) -> Design {
    let size = [
        [0.100, 0.070, 0.016],
        [0.085, 0.055, 0.020],
        [0.120, 0.080, 0.014],
    ][k % 3];
    let board = [0.30, 0.22, 0.36][k % 3];
    let mut faces = Vec::with_capacity(5);
    for (i, &(eu, ev)) in cuboid_face_sizes(size).iter().enumerate() {
        let mut c = face(eu, ev, board);
        if i == 4 {
            // Traces: Manhattan segments.
            for _ in 0..40 {
                let x = rng.range(0.05, 0.95) as f32;
                let y = rng.range(0.05, 0.95) as f32;
                let len = rng.range(0.05, 0.4) as f32;
                let w = 0.006;
                if rng.uniform() < 0.5 {
                    c.rect([x, y, (x + len).min(0.97), y + w * 1.4], 0.55);
                } else {
                    c.rect([x, y, x + w, (y + len).min(0.97)], 0.55);
                }
            }
            // Chips with pins.
            for _ in 0..(3 + k) {
                let w = rng.range(0.12, 0.28) as f32;
                let h = rng.range(0.12, 0.3) as f32;
                let x = rng.range(0.05, 0.95 - f64::from(w)) as f32;
                let y = rng.range(0.08, 0.92 - f64::from(h)) as f32;
                let pins = (w / 0.03) as usize;
                for p in 0..pins {
                    let px = x + (p as f32 + 0.3) * w / pins as f32;
                    c.rect([px, y - 0.03, px + 0.012, y + h + 0.03], 0.8);
                }
                c.rect([x, y, x + w, y + h], 0.07);
                c.text(
                    [x + 0.02, y + 0.3 * h, x + w - 0.02, y + 0.6 * h],
                    1,
                    0.6,
                    rng.next_u64(),
                );
            }
            // Pads, capacitors, a connector.
            for _ in 0..14 {
                let x = rng.range(0.05, 0.95) as f32;
                let y = rng.range(0.05, 0.95) as f32;
                c.ellipse(x, y, 0.015, 0.02, 0.85);
                c.ellipse(x, y, 0.006, 0.008, 0.1);
            }
            let cx = rng.range(0.2, 0.6) as f32;
            c.checker([cx, 0.03, cx + 0.3, 0.1], 12, 2, 0.12, 0.8);
            c.text([0.05, 0.88, 0.6, 0.97], 1, 0.92, rng.next_u64());
        } else {
            c.rect([0.0, 0.35, 1.0, 0.55], 0.75);
            c.checker([0.1, 0.6, 0.9, 0.9], 10, 1, 0.1, 0.6);
        }
        c.grain(0.02, rng.next_u64());
        faces.push(c);
    }
    Design {
        name: ["circuit_arduino", "circuit_sensor", "circuit_power"][k % 3],
        category: "circuit",
        shape: Shape::Cuboid { size },
        faces,
    }
}

// ----------------------------------------------------------------------------------------------
// Toy cars
// ----------------------------------------------------------------------------------------------

fn car(k: usize, rng: &mut SplitMix64) -> Design {
    let size = [[0.110, 0.050, 0.045], [0.095, 0.045, 0.040]][k % 2];
    let body = [0.7, 0.33][k % 2];
    let mut faces = Vec::with_capacity(5);
    for (i, &(eu, ev)) in cuboid_face_sizes(size).iter().enumerate() {
        let mut c = face(eu, ev, body);
        match i {
            // Front (+x) and back (-x).
            0 | 1 => {
                c.rect([0.1, 0.1, 0.9, 0.42], 0.12);
                let lamp = if i == 0 { 0.95 } else { 0.45 };
                c.ellipse(0.18, 0.62, 0.1, 0.1, lamp);
                c.ellipse(0.82, 0.62, 0.1, 0.1, lamp);
                c.stripes(
                    [0.35, 0.55, 0.65, 0.75],
                    std::f32::consts::FRAC_PI_2,
                    0.04,
                    0.5,
                    0.1,
                );
                c.rect([0.3, 0.82, 0.7, 0.95], 0.85);
            }
            // Sides: windows, wheels, door lines.
            2 | 3 => {
                c.rect([0.25, 0.08, 0.48, 0.42], 0.1);
                c.rect([0.52, 0.08, 0.75, 0.42], 0.1);
                c.rect([0.2, 0.5, 0.8, 0.52], body * 0.5);
                c.rect([0.5, 0.45, 0.51, 0.8], body * 0.5);
                for x in [0.2, 0.8] {
                    c.ellipse(x, 0.78, 0.1, 0.22, 0.05);
                    c.ellipse(x, 0.78, 0.045, 0.1, 0.7);
                }
                c.text([0.55, 0.55, 0.75, 0.62], 1, 0.95, rng.next_u64());
            }
            // Roof: windscreen, roof panel, rear window, stripes.
            _ => {
                c.rect([0.62, 0.1, 0.78, 0.9], 0.1);
                c.rect([0.22, 0.1, 0.32, 0.9], 0.1);
                c.rect([0.0, 0.42, 1.0, 0.58], if k == 0 { 0.1 } else { 0.9 });
                c.rect([0.84, 0.12, 0.96, 0.3], 0.9);
                c.rect([0.84, 0.7, 0.96, 0.88], 0.9);
            }
        }
        c.grain(0.02, rng.next_u64());
        faces.push(c);
    }
    Design {
        name: ["car_sport", "car_police"][k % 2],
        category: "car",
        shape: Shape::Cuboid { size },
        faces,
    }
}

// ----------------------------------------------------------------------------------------------
// Cardboard boxes
// ----------------------------------------------------------------------------------------------

fn cardboard(skins: &Skins, k: usize, rng: &mut SplitMix64) -> Design {
    let size = [
        [0.150, 0.100, 0.080],
        [0.120, 0.120, 0.070],
        [0.200, 0.110, 0.050],
    ][k % 3];
    let pic = [COFFEE, CHELSEA, ROCKET][k % 3];
    let name = ["box_coffee", "box_cat_food", "box_rocket_kit"][k % 3];
    let bg = [0.62, 0.58, 0.85][k % 3];
    let mut faces = Vec::with_capacity(5);
    for (i, &(eu, ev)) in cuboid_face_sizes(size).iter().enumerate() {
        let mut c = face(eu, ev, bg);
        match i {
            2 | 3 => {
                c.frame([0.04, 0.06, 0.96, 0.94], 0.02, 0.2);
                photo(
                    &mut c,
                    skins,
                    pic,
                    [0.08, 0.12, 0.62, 0.88],
                    0.22,
                    0.5,
                    i == 3,
                );
                c.text([0.66, 0.15, 0.94, 0.55], 4, 0.15, rng.next_u64());
                c.rect([0.66, 0.62, 0.94, 0.86], 0.25);
                c.text([0.68, 0.66, 0.92, 0.82], 2, 0.9, rng.next_u64());
            }
            0 => {
                barcode(&mut c, [0.2, 0.55, 0.8, 0.85], rng);
                c.text([0.1, 0.1, 0.9, 0.45], 3, 0.15, rng.next_u64());
            }
            1 => {
                photo_crop(
                    &mut c,
                    skins,
                    pic,
                    [0.1, 0.1, 0.9, 0.6],
                    [0.3, 0.2, 0.7, 0.6],
                    0.2,
                    0.5,
                );
                c.frame([0.2, 0.68, 0.8, 0.92], 0.03, 0.1);
                c.text([0.25, 0.72, 0.75, 0.88], 1, 0.1, rng.next_u64());
            }
            _ => {
                // Top: packing tape along x and a label.
                c.rect([0.0, 0.42, 1.0, 0.58], (bg + 0.15).min(0.95));
                c.frame([0.08, 0.1, 0.45, 0.36], 0.01, 0.2);
                c.text([0.1, 0.13, 0.43, 0.33], 3, 0.15, rng.next_u64());
                photo_crop(
                    &mut c,
                    skins,
                    LOGO,
                    [0.6, 0.64, 0.9, 0.92],
                    [0.1, 0.1, 0.9, 0.9],
                    0.2,
                    0.5,
                );
            }
        }
        c.grain(0.04, rng.next_u64());
        faces.push(c);
    }
    Design {
        name,
        category: "box",
        shape: Shape::Cuboid { size },
        faces,
    }
}

/// The 16 objects, in id order (id = index + 1): 4 cans, 4 juice boxes, 3 circuits, 2 cars,
/// 3 boxes. `rng` varies the details of the prints (text, traces); the layouts are fixed.
pub(crate) fn designs(skins: &Skins, rng: &mut SplitMix64) -> Vec<Design> {
    vec![
        cola(skins, false, rng),
        cola(skins, true, rng),
        energy_can(skins, rng),
        beer_can(skins, rng),
        sunny_juice(skins, 0, rng),
        sunny_juice(skins, 1, rng),
        sunny_juice(skins, 2, rng),
        other_juice(skins, rng),
        circuit(0, rng),
        circuit(1, rng),
        circuit(2, rng),
        car(0, rng),
        car(1, rng),
        cardboard(skins, 0, rng),
        cardboard(skins, 1, rng),
        cardboard(skins, 2, rng),
    ]
}
