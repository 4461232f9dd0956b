//! The simulated city: a street network drawn from the seed (a main street, straight or curving,
//! with side streets joining it at any angle), the ground of every place (road, lane markings,
//! parking, raised sidewalks, verges of terrain and other ground, all on rolling terrain with
//! embankments), and the objects on it, each a shape in its own frame with a label and an
//! instance id, standing or moving along a street or across one.

use super::*;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// SemanticKITTI raw labels used by the scene.
pub mod label {
    #![allow(missing_docs)]
    pub const CAR: u16 = 10;
    pub const BICYCLE: u16 = 11;
    pub const TRUCK: u16 = 18;
    pub const OTHER_VEHICLE: u16 = 20;
    pub const PERSON: u16 = 30;
    pub const ROAD: u16 = 40;
    pub const PARKING: u16 = 44;
    pub const SIDEWALK: u16 = 48;
    pub const OTHER_GROUND: u16 = 49;
    pub const BUILDING: u16 = 50;
    pub const FENCE: u16 = 51;
    pub const LANE_MARKING: u16 = 60;
    pub const VEGETATION: u16 = 70;
    pub const TRUNK: u16 = 71;
    pub const TERRAIN: u16 = 72;
    pub const POLE: u16 = 80;
    pub const TRAFFIC_SIGN: u16 = 81;
    pub const MOVING_CAR: u16 = 252;
    pub const MOVING_BICYCLIST: u16 = 253;
    pub const MOVING_PERSON: u16 = 254;
}

/// Where a place lies across a street, from its centre line out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(super) enum Zone {
    Road,
    Parking,
    Sidewalk,
    Verge,
    Beyond,
}

/// One street: a centre line from `origin` at `heading`, bending with `curvature` (1/m, 0 for a
/// straight street; positive turns left), over arc lengths `s_from..s_to`, and its
/// cross-section (widths \[m\]), the same on both sides.
#[derive(Clone, Copy, Debug)]
pub(super) struct Street {
    pub(super) origin: [f64; 2],
    pub(super) heading: f64,
    pub(super) curvature: f64,
    pub(super) s_from: f64,
    pub(super) s_to: f64,
    /// Half the road's width (the road spans |l| < this).
    pub(super) road_half_width: f64,
    /// Width of the parking lane beside the road on each side (0: none).
    pub(super) parking_width: f64,
    /// Angle of the parked cars to the street \[rad\] (0: parallel parking).
    pub(super) parking_angle: f64,
    pub(super) sidewalk_width: f64,
    pub(super) kerb_height: f64,
    /// Width of the verge (terrain / other ground) between sidewalk and building fronts.
    pub(super) verge_width: f64,
    /// Whether the road has a dashed centre line and edge lines.
    pub(super) markings: bool,
}

impl Street {
    fn straight(&self) -> bool {
        self.curvature.abs() < 1e-7
    }

    /// World position and heading of the point `l` to the left of the centre line at arc
    /// length `s`.
    pub(super) fn at(&self, s: f64, l: f64) -> ([f64; 2], f64) {
        if self.straight() {
            let (sn, cs) = self.heading.sin_cos();
            (
                [
                    self.origin[0] + s * cs - l * sn,
                    self.origin[1] + s * sn + l * cs,
                ],
                self.heading,
            )
        } else {
            let k = self.curvature;
            let (sn0, cs0) = self.heading.sin_cos();
            // Centre of curvature: 1/k along the left normal of the start.
            let c = [self.origin[0] - sn0 / k, self.origin[1] + cs0 / k];
            let theta = self.heading + k * s;
            let (sn, cs) = theta.sin_cos();
            let r = 1.0 / k - l;
            ([c[0] + r * sn, c[1] - r * cs], theta)
        }
    }

    /// Arc length and lateral offset (left positive) of world `(x, y)`.
    pub(super) fn local(&self, x: f64, y: f64) -> (f64, f64) {
        if self.straight() {
            let (sn, cs) = self.heading.sin_cos();
            let (dx, dy) = (x - self.origin[0], y - self.origin[1]);
            (dx * cs + dy * sn, -dx * sn + dy * cs)
        } else {
            let k = self.curvature;
            let (sn0, cs0) = self.heading.sin_cos();
            let c = [self.origin[0] - sn0 / k, self.origin[1] + cs0 / k];
            let (vx, vy) = (x - c[0], y - c[1]);
            let rho = (vx * vx + vy * vy).sqrt();
            let sg = k.signum();
            let theta = (sg * vx).atan2(-sg * vy);
            let turn = (theta - self.heading + PI).rem_euclid(TAU) - PI;
            (turn / k, 1.0 / k - sg * rho)
        }
    }

    pub(super) fn kerb(&self) -> f64 {
        self.road_half_width + self.parking_width
    }

    pub(super) fn sidewalk_outer(&self) -> f64 {
        self.kerb() + self.sidewalk_width
    }

    pub(super) fn front(&self) -> f64 {
        self.sidewalk_outer() + self.verge_width
    }

    /// The zone of lateral offset `l`.
    fn zone_of(&self, l: f64) -> Zone {
        let a = l.abs();
        if a < self.road_half_width {
            Zone::Road
        } else if a < self.kerb() {
            Zone::Parking
        } else if a < self.sidewalk_outer() {
            Zone::Sidewalk
        } else if a < self.front() {
            Zone::Verge
        } else {
            Zone::Beyond
        }
    }

    /// Zone, arc length and offset of `(x, y)` if it lies along this street (within its arc
    /// lengths and 60 m of its centre line).
    pub(super) fn place(&self, x: f64, y: f64) -> Option<(Zone, f64, f64)> {
        let (s, l) = self.local(x, y);
        ((self.s_from..=self.s_to).contains(&s) && l.abs() < 60.0).then(|| (self.zone_of(l), s, l))
    }
}

/// Rolling terrain: two long sine waves (heights \[m\], wave vectors \[rad/m\]).
#[derive(Clone, Copy, Debug)]
pub(super) struct Terrain {
    amplitude: [f64; 2],
    wave: [[f64; 2]; 2],
    phase: [f64; 2],
}

impl Terrain {
    pub(super) fn height(&self, x: f64, y: f64) -> f64 {
        (0..2)
            .map(|i| {
                self.amplitude[i]
                    * (self.wave[i][0] * x + self.wave[i][1] * y + self.phase[i]).sin()
            })
            .sum()
    }

    /// The gradient of [`Self::height`].
    pub(super) fn gradient(&self, x: f64, y: f64) -> [f64; 2] {
        let mut g = [0.0; 2];
        for i in 0..2 {
            let c = self.amplitude[i]
                * (self.wave[i][0] * x + self.wave[i][1] * y + self.phase[i]).cos();
            g[0] += c * self.wave[i][0];
            g[1] += c * self.wave[i][1];
        }
        g
    }

    /// An upper bound of the gradient's norm.
    pub(super) fn max_slope(&self) -> f64 {
        (0..2)
            .map(|i| self.amplitude[i] * self.wave[i][0].hypot(self.wave[i][1]))
            .sum()
    }
}

/// What the ground is at one place.
#[derive(Clone, Copy, Debug)]
pub(super) struct Ground {
    /// SemanticKITTI raw label.
    pub(super) label: u16,
    /// Surface height \[m\] (world z).
    pub(super) height: f64,
    /// Reflectivity.
    pub(super) intensity: f64,
}

/// The street network and the ground.
pub(super) struct World {
    /// The main street (the ego car drives along it) first, then the side streets.
    pub(super) streets: Vec<Street>,
    pub(super) terrain: Terrain,
    /// Slope of the ground beyond the main street's sidewalks (embankments, cuttings).
    pub(super) embankment: f64,
    /// Share of the verges and open ground that is other ground rather than terrain.
    pub(super) other_ground_share: f64,
    /// Arc lengths of the junctions on the main street.
    pub(super) junctions: Vec<f64>,
}

impl World {
    pub(super) fn main(&self) -> &Street {
        &self.streets[0]
    }

    /// The smooth part of the ground height at `(x, y)`: terrain and the embankment along the
    /// main street; kerbs and verges come on top ([`Self::ground_at`]).
    pub(super) fn base_height(&self, x: f64, y: f64) -> f64 {
        let m = self.main();
        let (_, l) = m.local(x, y);
        let out = (l.abs() - m.sidewalk_outer()).max(0.0);
        self.terrain.height(x, y) + (self.embankment * out).clamp(-1.5, 2.5)
    }

    /// An upper bound of the slope of [`Self::base_height`].
    pub(super) fn max_slope(&self) -> f64 {
        self.terrain.max_slope() + self.embankment.abs()
    }

    /// The innermost zone of any street at `(x, y)`: the street's index, zone, arc length,
    /// offset, and how many streets have their road, parking or sidewalk here (more than one at
    /// a junction).
    fn zone_at(&self, x: f64, y: f64) -> (usize, Zone, f64, f64, usize) {
        let mut best = (0, Zone::Beyond, 0.0, f64::INFINITY, 0);
        for (i, st) in self.streets.iter().enumerate() {
            if let Some((z, s, l)) = st.place(x, y) {
                if z <= Zone::Sidewalk {
                    best.4 += 1;
                }
                if z < best.1 || (z == best.1 && l.abs() < best.3.abs()) {
                    best = (i, z, s, l, best.4);
                }
            }
        }
        best
    }

    /// Whether `(x, y)` is on the road, parking, sidewalk or verge of a street other than
    /// `own` (where no building, fence, parked car or tree of street `own` may stand).
    pub(super) fn taken(&self, own: usize, x: f64, y: f64) -> bool {
        self.streets
            .iter()
            .enumerate()
            .any(|(i, st)| i != own && st.place(x, y).is_some_and(|(z, _, _)| z <= Zone::Verge))
    }

    /// The ground at world `(x, y)`.
    pub(super) fn ground_at(&self, x: f64, y: f64) -> Ground {
        let base = self.base_height(x, y);
        let g = |label, dz: f64, intensity| Ground {
            label,
            height: base + dz,
            intensity,
        };
        let (i, zone, s, l, shared) = self.zone_at(x, y);
        let st = &self.streets[i];
        match zone {
            Zone::Road => {
                let a = l.abs();
                let centre_dash = a < 0.08 && s.rem_euclid(6.0) < 3.0;
                let edge_line = (st.road_half_width - 0.3..st.road_half_width - 0.15).contains(&a);
                if st.markings && (centre_dash || edge_line) && shared <= 1 {
                    g(label::LANE_MARKING, 0.0, 0.7)
                } else {
                    g(label::ROAD, 0.0, 0.26)
                }
            }
            Zone::Parking => g(label::PARKING, 0.0, 0.27),
            Zone::Sidewalk => g(label::SIDEWALK, st.kerb_height, 0.36),
            Zone::Verge | Zone::Beyond => {
                // Patches of other ground (driveways, gravel, yards) in 20 m cells.
                let cell = [(x / 20.0).floor() as i64, (y / 20.0).floor() as i64];
                let h = (cell[0].wrapping_mul(73_856_093) ^ cell[1].wrapping_mul(19_349_663))
                    .rem_euclid(1000) as f64
                    / 1000.0;
                if h < self.other_ground_share {
                    g(label::OTHER_GROUND, 0.05, 0.3)
                } else {
                    g(label::TERRAIN, 0.05, 0.4)
                }
            }
        }
    }
}

/// A shape in its object's frame: x forward, y left, z up from the ground under the object's
/// centre.
#[derive(Clone, Copy, Debug)]
pub(super) enum Shape {
    /// Box of half-extents `half` (x, y), from `z0` to `z1`.
    Box { half: [f64; 2], z0: f64, z1: f64 },
    /// Vertical cylinder.
    Cylinder { r: f64, z0: f64, z1: f64 },
    /// Ellipsoid of radii `r` centred `zc` above the ground.
    Ellipsoid { r: [f64; 3], zc: f64 },
}

impl Shape {
    /// Radius of the bounding circle in the xy plane.
    fn radius(&self) -> f64 {
        match *self {
            Shape::Box { half, .. } => half[0].hypot(half[1]),
            Shape::Cylinder { r, .. } => r,
            Shape::Ellipsoid { r, .. } => r[0].max(r[1]),
        }
    }
}

/// How an object moves.
#[derive(Clone, Copy, Debug)]
pub(super) enum Motion {
    /// Standing at `c` (ground height included), turned by `yaw`.
    Fixed { c: [f64; 3], yaw: f64 },
    /// Along street `street` at offset `l`, from arc length `s0` at `v` m/s (negative: against
    /// the street's direction); `dz` above the ground.
    Street {
        street: usize,
        s0: f64,
        l: f64,
        v: f64,
        dz: f64,
    },
    /// In a straight line from `p0` at velocity `v`, facing along it.
    Line { p0: [f64; 2], v: [f64; 2], dz: f64 },
}

/// Where an object is at one time: centre (world) and heading.
#[derive(Clone, Copy, Debug)]
pub(super) struct Pose {
    pub(super) c: [f64; 3],
    pub(super) yaw: f64,
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Object {
    pub(super) shape: Shape,
    pub(super) motion: Motion,
    pub(super) label: u16,
    pub(super) instance: u16,
    pub(super) intensity: f64,
}

impl Object {
    pub(super) fn pose(&self, world: &World, t: f64) -> Pose {
        match self.motion {
            Motion::Fixed { c, yaw } => Pose { c, yaw },
            Motion::Street {
                street,
                s0,
                l,
                v,
                dz,
            } => {
                let (p, h) = world.streets[street].at(s0 + v * t, l);
                let yaw = if v < 0.0 { h + PI } else { h };
                Pose {
                    c: [p[0], p[1], world.ground_at(p[0], p[1]).height + dz],
                    yaw,
                }
            }
            Motion::Line { p0, v, dz } => {
                let p = [p0[0] + v[0] * t, p0[1] + v[1] * t];
                Pose {
                    c: [p[0], p[1], world.ground_at(p[0], p[1]).height + dz],
                    yaw: v[1].atan2(v[0]),
                }
            }
        }
    }

    pub(super) fn radius(&self) -> f64 {
        self.shape.radius()
    }

    /// Ray parameter and unit surface normal (world) of the first hit of `o + s d` (|d| = 1)
    /// with the object at `pose`, if any.
    pub(super) fn hit(&self, pose: &Pose, o: &[f64; 3], d: &[f64; 3]) -> Option<(f64, [f64; 3])> {
        let (sn, cs) = pose.yaw.sin_cos();
        let (px, py) = (o[0] - pose.c[0], o[1] - pose.c[1]);
        // Into the object's frame (turned by -yaw).
        let o = [px * cs + py * sn, -px * sn + py * cs, o[2] - pose.c[2]];
        let d = [d[0] * cs + d[1] * sn, -d[0] * sn + d[1] * cs, d[2]];
        let to_world = |n: [f64; 3]| [n[0] * cs - n[1] * sn, n[0] * sn + n[1] * cs, n[2]];
        match self.shape {
            Shape::Box { half, z0, z1 } => {
                let min = [-half[0], -half[1], z0];
                let max = [half[0], half[1], z1];
                let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
                let mut axis = 0;
                for k in 0..3 {
                    if d[k].abs() < 1e-12 {
                        if o[k] < min[k] || o[k] > max[k] {
                            return None;
                        }
                    } else {
                        let a = (min[k] - o[k]) / d[k];
                        let b = (max[k] - o[k]) / d[k];
                        if a.min(b) > lo {
                            lo = a.min(b);
                            axis = k;
                        }
                        hi = hi.min(a.max(b));
                    }
                }
                if !(lo <= hi && lo > 0.0) {
                    return None;
                }
                let mut n = [0.0; 3];
                n[axis] = -d[axis].signum();
                Some((lo, to_world(n)))
            }
            Shape::Cylinder { r, z0, z1 } => {
                let a = d[0] * d[0] + d[1] * d[1];
                if a < 1e-12 {
                    return None;
                }
                let b = o[0] * d[0] + o[1] * d[1];
                let cc = o[0] * o[0] + o[1] * o[1] - r * r;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let s = (-b - disc.sqrt()) / a;
                let z = o[2] + s * d[2];
                if !(s > 0.0 && z >= z0 && z <= z1) {
                    return None;
                }
                let n = [(o[0] + s * d[0]) / r, (o[1] + s * d[1]) / r, 0.0];
                Some((s, to_world(n)))
            }
            Shape::Ellipsoid { r, zc } => {
                let p = [o[0] / r[0], o[1] / r[1], (o[2] - zc) / r[2]];
                let q = [d[0] / r[0], d[1] / r[1], d[2] / r[2]];
                let a = q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
                let b = p[0] * q[0] + p[1] * q[1] + p[2] * q[2];
                let cc = p[0] * p[0] + p[1] * p[1] + p[2] * p[2] - 1.0;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let s = (-b - disc.sqrt()) / a;
                if s <= 0.0 {
                    return None;
                }
                let h = [p[0] + s * q[0], p[1] + s * q[1], p[2] + s * q[2]];
                let n = [h[0] / r[0], h[1] / r[1], h[2] / r[2]];
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-12);
                Some((s, to_world([n[0] / len, n[1] / len, n[2] / len])))
            }
        }
    }
}

/// The procedural city around one drive.
pub(super) struct Scene {
    pub(super) world: World,
    pub(super) objects: Vec<Object>,
}

/// Draws a street's cross-section.
fn cross_section(rng: &mut ChaCha8Rng, main: bool) -> Street {
    let road_half_width = if main {
        rng.random_range(3.0..7.6)
    } else {
        rng.random_range(2.6..5.5)
    };
    let (parking_width, parking_angle) = if rng.random_bool(0.3) {
        (0.0, 0.0)
    } else if rng.random_bool(0.2) {
        (rng.random_range(4.6..5.4), rng.random_range(0.7..1.57))
    } else {
        (rng.random_range(2.0..2.6), 0.0)
    };
    Street {
        origin: [0.0; 2],
        heading: 0.0,
        curvature: 0.0,
        s_from: 0.0,
        s_to: 0.0,
        road_half_width,
        parking_width,
        parking_angle,
        sidewalk_width: rng.random_range(1.4..4.0),
        kerb_height: rng.random_range(0.08..0.16),
        verge_width: if rng.random_bool(0.35) {
            rng.random_range(0.0..0.8)
        } else {
            rng.random_range(0.8..7.0)
        },
        markings: main || rng.random_bool(0.4),
    }
}

impl World {
    /// Draws the street network of `seed` for a drive over main-street arc lengths
    /// `[0, drive]`: the main street ends 60 to 110 m before and after it (at a building
    /// across it, where the view ends in a real street too).
    pub(super) fn generate(seed: u64, drive: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_1A70_u64);
        let mut main = cross_section(&mut rng, true);
        let (s_from, s_to) = (
            -rng.random_range(60.0..110.0),
            drive + rng.random_range(60.0..110.0),
        );
        main.s_from = s_from;
        main.s_to = s_to;
        main.markings = rng.random_bool(0.8);
        if rng.random_bool(0.55) {
            let radius = rng.random_range(90.0..450.0);
            main.curvature = if rng.random_bool(0.5) { 1.0 } else { -1.0 } / radius;
        }
        let mut streets = vec![main];
        let mut junctions = Vec::new();
        // Junctions every 45 to 130 m, the first within reach of the start: T (left or
        // right), crossings and Y-shaped or skewed ones, at any angle to the main street.
        let mut s = s_from + rng.random_range(50.0..150.0);
        while s < s_to - 20.0 && junctions.len() < 4 {
            let (p, h) = main.at(s, 0.0);
            let skew = if rng.random_bool(0.35) {
                rng.random_range(0.45..0.75)
            } else {
                rng.random_range(0.75..FRAC_PI_2)
            };
            let angle = if rng.random_bool(0.5) {
                skew
            } else {
                PI - skew
            };
            let kind = rng.random_range(0..3); // 0: left, 1: right, 2: both
            let mut side = cross_section(&mut rng, false);
            side.origin = p;
            side.heading = h + angle;
            side.s_from = if kind == 0 { 0.0 } else { -150.0 };
            side.s_to = if kind == 1 { 0.0 } else { 150.0 };
            if rng.random_bool(0.2) {
                side.curvature = rng.random_range(-1.0 / 150.0..1.0 / 150.0);
            }
            streets.push(side);
            junctions.push(s);
            s += rng.random_range(45.0..130.0);
        }
        let wave = |rng: &mut ChaCha8Rng| {
            let len = rng.random_range(150.0..450.0);
            let dir: f64 = rng.random_range(0.0..TAU);
            [dir.cos() * TAU / len, dir.sin() * TAU / len]
        };
        let terrain = Terrain {
            amplitude: [rng.random_range(0.0..1.2), rng.random_range(0.0..0.5)],
            wave: [wave(&mut rng), wave(&mut rng)],
            phase: [rng.random_range(0.0..TAU), rng.random_range(0.0..TAU)],
        };
        let embankment = if rng.random_bool(0.5) {
            rng.random_range(-0.1..0.12)
        } else {
            0.0
        };
        World {
            streets,
            terrain,
            embankment,
            other_ground_share: rng.random_range(0.05..0.35),
            junctions,
        }
    }
}

/// Builds a scene's objects: one method per kind of thing along a street, all drawing from one
/// random stream so that a seed gives one scene.
pub(super) struct SceneBuilder {
    pub(super) world: World,
    pub(super) rng: ChaCha8Rng,
    pub(super) objects: Vec<Object>,
    pub(super) next_instance: u16,
    /// The ego car's speed on the main street.
    pub(super) ego_speed: f64,
}

/// A box shape of length `len`, width `w`, from `z0` to `z1`.
fn cuboid(len: f64, w: f64, z0: f64, z1: f64) -> Shape {
    Shape::Box {
        half: [len / 2.0, w / 2.0],
        z0,
        z1,
    }
}

impl SceneBuilder {
    pub(super) fn instance(&mut self) -> u16 {
        let i = self.next_instance;
        self.next_instance = self.next_instance.wrapping_add(1).max(1);
        i
    }

    /// Standing at `(x, y)` on the ground, turned by `yaw`.
    fn fixed(&self, x: f64, y: f64, yaw: f64) -> Motion {
        Motion::Fixed {
            c: [x, y, self.world.ground_at(x, y).height],
            yaw,
        }
    }

    /// A static object without an instance (stuff classes).
    fn stuff(&mut self, shape: Shape, motion: Motion, label: u16, intensity: f64) {
        self.objects.push(Object {
            shape,
            motion,
            label,
            instance: 0,
            intensity,
        });
    }

    /// A thing with its own instance id.
    fn thing(&mut self, shape: Shape, motion: Motion, label: u16, intensity: f64) {
        let instance = self.instance();
        self.objects.push(Object {
            shape,
            motion,
            label,
            instance,
            intensity,
        });
    }

    /// Whether a footprint of `len` x `w` centred at `(x, y)`, turned by `yaw`, stays off every
    /// street but `own` (corners, edge middles and centre tested).
    fn free(&self, own: usize, x: f64, y: f64, yaw: f64, len: f64, w: f64) -> bool {
        let (sn, cs) = yaw.sin_cos();
        [-1.0, 0.0, 1.0].iter().all(|&a: &f64| {
            [-1.0, 0.0, 1.0].iter().all(|&b: &f64| {
                let (u, v) = (a * len / 2.0, b * w / 2.0);
                !self
                    .world
                    .taken(own, x + u * cs - v * sn, y + u * sn + v * cs)
            })
        })
    }

    /// The arc lengths of street `i` to furnish.
    fn extent(&self, i: usize) -> (f64, f64) {
        let st = &self.world.streets[i];
        (st.s_from, st.s_to)
    }

    /// A building across each end of the main street.
    fn street_ends(&mut self) {
        let main = self.world.streets[0];
        for (s, dir) in [(main.s_from, -1.0), (main.s_to, 1.0)] {
            let depth = self.rng.random_range(10.0..20.0);
            let height = self.rng.random_range(8.0..24.0);
            let (p, h) = main.at(s + dir * depth / 2.0, 0.0);
            let m = self.fixed(p[0], p[1], h);
            let intensity = self.rng.random_range(0.12..0.45);
            self.stuff(
                cuboid(depth, 90.0, -0.5, height),
                m,
                label::BUILDING,
                intensity,
            );
        }
    }

    /// Buildings along one side of street `i` with irregular fronts (setbacks, gaps, courtyards
    /// between them), hedges or low walls in front of some, fences or bushes in the gaps, and
    /// now and then a second row behind.
    fn buildings(&mut self, i: usize, side: f64) {
        let st = self.world.streets[i];
        let (from, to) = self.extent(i);
        let mut s = from;
        while s < to {
            let len = self.rng.random_range(8.0..32.0);
            let depth = self.rng.random_range(8.0..16.0);
            let height = self.rng.random_range(4.0..22.0);
            let setback = if self.rng.random_bool(0.55) {
                0.0
            } else {
                self.rng.random_range(0.5..6.0)
            };
            let intensity = self.rng.random_range(0.12..0.45);
            let sc = s + len / 2.0;
            let l = side * (st.front() + setback + depth / 2.0);
            let (p, h) = st.at(sc, l);
            if self.free(i, p[0], p[1], h, len, depth) {
                let m = self.fixed(p[0], p[1], h);
                self.stuff(
                    cuboid(len, depth, -0.5, height),
                    m,
                    label::BUILDING,
                    intensity,
                );
                // In front: a hedge, a low wall or nothing.
                let front_l = side * (st.front() + setback.min(2.0) * 0.5 - 0.5);
                let (q, _) = st.at(sc, front_l);
                let choice = self.rng.random_range(0..10);
                if setback > 1.5 && choice < 4 && self.free(i, q[0], q[1], h, len, 0.8) {
                    let hh = self.rng.random_range(0.7..1.8);
                    let m = self.fixed(q[0], q[1], h);
                    self.stuff(cuboid(len, 0.8, 0.0, hh), m, label::VEGETATION, 0.3);
                } else if setback > 1.5 && choice < 6 && self.free(i, q[0], q[1], h, len, 0.3) {
                    let wh = self.rng.random_range(0.6..1.6);
                    let m = self.fixed(q[0], q[1], h);
                    self.stuff(cuboid(len, 0.25, 0.0, wh), m, label::FENCE, 0.32);
                }
                // A second row behind, seen over low buildings and through gaps.
                if self.rng.random_bool(0.35) {
                    let back =
                        side * (st.front() + setback + depth + self.rng.random_range(4.0..25.0));
                    let bd = self.rng.random_range(8.0..20.0);
                    let bh = self.rng.random_range(6.0..30.0);
                    let (b, _) = st.at(sc, back + side * bd / 2.0);
                    if self.free(i, b[0], b[1], h, len, bd) {
                        let m = self.fixed(b[0], b[1], h);
                        self.stuff(cuboid(len, bd, -0.5, bh), m, label::BUILDING, intensity);
                    }
                }
            }
            s += len;
            let gap = if self.rng.random_bool(0.3) {
                self.rng.random_range(0.0..1.0)
            } else {
                self.rng.random_range(2.0..14.0)
            };
            if gap > 1.5 {
                let sc = s + gap / 2.0;
                let bush = self.rng.random_bool(0.5);
                let r: f64 = self.rng.random_range(0.6..1.6);
                if bush {
                    let (p, h) = st.at(sc, side * (st.front() + r));
                    if self.free(i, p[0], p[1], h, 2.0 * r, 2.0 * r) {
                        let m = self.fixed(p[0], p[1], h);
                        self.stuff(
                            Shape::Ellipsoid {
                                r: [r * 1.5, r, r * 0.8],
                                zc: r * 0.5,
                            },
                            m,
                            label::VEGETATION,
                            0.22,
                        );
                    }
                } else {
                    let fh = self.rng.random_range(1.0..2.2);
                    let (p, h) = st.at(sc, side * (st.front() + 0.2));
                    if self.free(i, p[0], p[1], h, gap, 0.1) {
                        let m = self.fixed(p[0], p[1], h);
                        self.stuff(cuboid(gap, 0.06, 0.0, fh), m, label::FENCE, 0.3);
                    }
                }
                // Trees in the courtyard behind the gap.
                if self.rng.random_bool(0.4) {
                    let d = self.rng.random_range(4.0..15.0);
                    let (p, h) = st.at(sc, side * (st.front() + d));
                    self.tree(i, p, h);
                }
            }
            s += gap;
        }
    }

    /// A tree (trunk and crown) at `p`, if it stands off the other streets.
    fn tree(&mut self, i: usize, p: [f64; 2], h: f64) {
        let cr = self.rng.random_range(1.2..3.2);
        let trunk_h = self.rng.random_range(1.6..3.8);
        let r = self.rng.random_range(0.1..0.3);
        if !self.free(i, p[0], p[1], h, 0.6, 0.6) {
            return;
        }
        let m = self.fixed(p[0], p[1], h);
        self.stuff(
            Shape::Cylinder {
                r,
                z0: -0.2,
                z1: trunk_h + 0.5,
            },
            m,
            label::TRUNK,
            0.3,
        );
        let squash = self.rng.random_range(0.8..1.0);
        self.stuff(
            Shape::Ellipsoid {
                r: [cr, cr * squash, cr * 0.9],
                zc: trunk_h + cr * 0.8,
            },
            m,
            label::VEGETATION,
            0.3,
        );
    }

    /// Poles near the kerb, half of them with a traffic sign, and now and then a signpost.
    fn poles(&mut self, i: usize, side: f64) {
        let st = self.world.streets[i];
        let (from, to) = self.extent(i);
        let mut s = from + self.rng.random_range(0.0..10.0);
        while s < to {
            let h = self.rng.random_range(3.0..8.0);
            let sign = self.rng.random_bool(0.45);
            let (p, head) = st.at(s, side * (st.kerb() + 0.4));
            if self.free(i, p[0], p[1], head, 0.2, 0.2) {
                let m = self.fixed(p[0], p[1], head);
                let r = self.rng.random_range(0.05..0.14);
                self.stuff(Shape::Cylinder { r, z0: 0.0, z1: h }, m, label::POLE, 0.35);
                if sign {
                    let z0 = self.rng.random_range(1.8f64..2.6).min(h - 0.6);
                    self.stuff(
                        cuboid(0.04, 0.7, z0, z0 + 0.7),
                        m,
                        label::TRAFFIC_SIGN,
                        0.92,
                    );
                }
            }
            s += self.rng.random_range(12.0..32.0);
        }
    }

    /// Street trees on the sidewalk, or in the verge where it is wide.
    fn street_trees(&mut self, i: usize, side: f64) {
        let st = self.world.streets[i];
        let (from, to) = self.extent(i);
        if self.rng.random_bool(0.2) {
            return;
        }
        let spacing = self.rng.random_range(6.0..20.0);
        let l = if st.verge_width > 2.5 {
            side * (st.sidewalk_outer() + st.verge_width / 2.0)
        } else {
            side * (st.kerb() + st.sidewalk_width * 0.6)
        };
        let mut s = from + self.rng.random_range(0.0..8.0);
        while s < to {
            let (p, h) = st.at(s, l);
            self.tree(i, p, h);
            s += self.rng.random_range(spacing * 0.6..spacing * 1.4);
        }
    }

    /// Shrubs and low walls scattered in the verge.
    fn verge_clutter(&mut self, i: usize, side: f64) {
        let st = self.world.streets[i];
        if st.verge_width < 0.8 {
            return;
        }
        let (from, to) = self.extent(i);
        let spacing = self.rng.random_range(4.0..20.0);
        let mut s = from + self.rng.random_range(0.0..spacing);
        while s < to {
            let r = self.rng.random_range(0.3f64..1.2).min(st.verge_width / 2.0);
            let l =
                side * (st.sidewalk_outer() + self.rng.random_range(r..st.verge_width - r + 1e-3));
            let (p, h) = st.at(s, l);
            if self.free(i, p[0], p[1], h, 2.0 * r, 2.0 * r) {
                let m = self.fixed(p[0], p[1], h);
                let stretch = self.rng.random_range(1.0..2.5);
                let shape = Shape::Ellipsoid {
                    r: [r * stretch, r, r * 0.9],
                    zc: r * 0.4,
                };
                self.stuff(shape, m, label::VEGETATION, 0.3);
            }
            s += self.rng.random_range(spacing * 0.5..spacing * 1.5);
        }
    }

    /// A vehicle's footprint and height: cars mostly, some vans and trucks.
    fn vehicle_size(&mut self) -> (f64, f64, f64, u16) {
        let k = self.rng.random_range(0..100);
        if k < 8 {
            (
                self.rng.random_range(6.0..9.0),
                2.4,
                self.rng.random_range(2.8..3.5),
                label::TRUCK,
            )
        } else if k < 14 {
            (5.2, 2.0, 2.2, label::OTHER_VEHICLE)
        } else {
            (
                self.rng.random_range(3.8..4.9),
                self.rng.random_range(1.7..1.95),
                self.rng.random_range(1.4..1.7),
                label::CAR,
            )
        }
    }

    /// Parked vehicles in the parking lane, parallel or at an angle (none without one), now
    /// and then a bicycle by the kerb.
    fn parked_vehicles(&mut self, i: usize, side: f64) {
        let st = self.world.streets[i];
        if st.parking_width == 0.0 {
            return;
        }
        let (from, to) = self.extent(i);
        let gap_mean = self.rng.random_range(0.5..7.0);
        let mut s = from + self.rng.random_range(0.0..5.0);
        while s < to {
            let (len, w, h, lab) = self.vehicle_size();
            let angled = st.parking_angle > 0.0;
            let along = if angled {
                w / st.parking_angle.sin() + 0.6
            } else {
                len
            };
            let (p, head) = st.at(
                s + along / 2.0,
                side * (st.road_half_width + st.parking_width / 2.0 + 0.1),
            );
            let yaw = if angled {
                head + side * st.parking_angle
            } else {
                head
            };
            let footprint = if angled {
                (along, st.parking_width)
            } else {
                (len, w)
            };
            if self.rng.random_bool(0.9) && self.free(i, p[0], p[1], head, footprint.0, footprint.1)
            {
                let intensity = self.rng.random_range(0.03..0.6);
                let m = self.fixed(p[0], p[1], yaw);
                self.thing(cuboid(len, w, 0.2, h), m, lab, intensity);
            }
            s += along + self.rng.random_range(gap_mean * 0.2..gap_mean * 1.8);
            if self.rng.random_bool(0.12) {
                let (p, head) = st.at(s + 0.9, side * (st.kerb() + 0.4));
                if self.free(i, p[0], p[1], head, 1.8, 0.6) {
                    let m = self.fixed(p[0], p[1], head);
                    self.thing(cuboid(1.7, 0.6, 0.0, 1.1), m, label::BICYCLE, 0.3);
                }
                s += 2.5;
            }
        }
    }

    /// People on the sidewalk: some standing, some walking along it.
    fn people(&mut self, i: usize, side: f64) {
        let st = self.world.streets[i];
        let (from, to) = self.extent(i);
        let (l_in, l_out) = (st.kerb() + 0.5, st.sidewalk_outer() - 0.3);
        let mut s = from + self.rng.random_range(0.0..6.0);
        while s < to {
            let walking = self.rng.random_bool(0.6);
            let l = side
                * self
                    .rng
                    .random_range(l_in.min(l_out - 0.01)..l_out.max(l_in));
            let z1 = self.rng.random_range(1.5..1.9);
            let shape = Shape::Cylinder {
                r: self.rng.random_range(0.2..0.3),
                z0: 0.0,
                z1,
            };
            let (p, head) = st.at(s, l);
            if walking {
                let v = self.rng.random_range(0.9..1.7)
                    * if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let motion = Motion::Street {
                    street: i,
                    s0: s,
                    l,
                    v,
                    dz: 0.0,
                };
                self.thing(shape, motion, label::MOVING_PERSON, 0.22);
            } else if self.free(i, p[0], p[1], head, 0.5, 0.5) {
                let m = self.fixed(p[0], p[1], head);
                self.thing(shape, m, label::PERSON, 0.22);
            }
            s += self.rng.random_range(5.0..22.0);
        }
    }

    /// Cyclists by the road's right edge.
    fn cyclists(&mut self, i: usize, side: f64) {
        let st = self.world.streets[i];
        let (from, to) = self.extent(i);
        let mut s = from + self.rng.random_range(0.0..20.0);
        while s < to {
            let v = -side * self.rng.random_range(3.5..6.5);
            let motion = Motion::Street {
                street: i,
                s0: s,
                l: side * (st.road_half_width - 0.9),
                v,
                dz: 0.0,
            };
            self.thing(
                cuboid(1.8, 0.6, 0.0, 1.75),
                motion,
                label::MOVING_BICYCLIST,
                0.3,
            );
            s += self.rng.random_range(25.0..70.0);
        }
    }

    /// Moving traffic on both lanes of street `i`: on the main street's ego lane at the ego's
    /// speed, ahead of or behind it; on a side street only away from the junction.
    fn traffic(&mut self, i: usize, side: f64) {
        let st = self.world.streets[i];
        let (from, to) = self.extent(i);
        let l = side * st.road_half_width / 2.0;
        let ego_lane = i == 0 && side < 0.0;
        let mut s = from + self.rng.random_range(0.0..15.0);
        while s < to {
            if ego_lane && (-14.0..26.0).contains(&s) {
                s = 26.0;
            }
            if i > 0 && s.abs() < 20.0 {
                s += 20.0;
                continue;
            }
            let v = if ego_lane {
                self.ego_speed
            } else {
                let speed = self.rng.random_range(5.0..13.0);
                // Right-hand traffic: the left lane runs against the street, a side street's
                // traffic away from the junction.
                if i == 0 {
                    -speed
                } else {
                    speed * s.signum()
                }
            };
            let (len, w, h, _) = self.vehicle_size();
            let intensity = self.rng.random_range(0.03..0.7);
            let motion = Motion::Street {
                street: i,
                s0: s,
                l,
                v,
                dz: 0.0,
            };
            self.thing(cuboid(len, w, 0.2, h), motion, label::MOVING_CAR, intensity);
            s += self.rng.random_range(20.0..50.0);
        }
    }

    /// People crossing the main street near a junction, and a pole with a sign at its corners.
    fn crossings(&mut self) {
        let main = self.world.streets[0];
        for j in self.world.junctions.clone() {
            for _ in 0..self.rng.random_range(0..3) {
                let s = j + self.rng.random_range(-14.0..14.0);
                let dir = if self.rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let l0 = -dir * main.kerb() + dir * self.rng.random_range(-1.0..main.kerb() * 1.5);
                let (p, h) = main.at(s, l0);
                let speed = self.rng.random_range(0.9..1.6);
                let n = h + dir * FRAC_PI_2;
                let motion = Motion::Line {
                    p0: p,
                    v: [n.cos() * speed, n.sin() * speed],
                    dz: 0.0,
                };
                let shape = Shape::Cylinder {
                    r: 0.25,
                    z0: 0.0,
                    z1: self.rng.random_range(1.5..1.9),
                };
                self.thing(shape, motion, label::MOVING_PERSON, 0.22);
            }
        }
    }
}

impl Scene {
    /// The city of `seed` around a drive over main-street arc lengths `[0, drive]` at
    /// `ego_speed` m/s.
    pub(super) fn generate(seed: u64, drive: f64, ego_speed: f64) -> Self {
        let world = World::generate(seed, drive);
        let streets = world.streets.len();
        let mut b = SceneBuilder {
            world,
            rng: ChaCha8Rng::seed_from_u64(seed),
            objects: Vec::new(),
            next_instance: 1,
            ego_speed,
        };
        for i in 0..streets {
            for side in [-1.0f64, 1.0] {
                b.buildings(i, side);
                b.poles(i, side);
                b.street_trees(i, side);
                b.verge_clutter(i, side);
                b.parked_vehicles(i, side);
                b.people(i, side);
                b.cyclists(i, side);
                b.traffic(i, side);
            }
        }
        b.crossings();
        b.street_ends();
        Scene {
            world: b.world,
            objects: b.objects,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn street(curvature: f64) -> Street {
        let mut st = cross_section(&mut ChaCha8Rng::seed_from_u64(3), true);
        st.origin = [12.0, -4.0];
        st.heading = 0.7;
        st.curvature = curvature;
        st.s_from = -100.0;
        st.s_to = 100.0;
        st
    }

    #[test]
    fn local_coordinates_invert_positions_on_straight_and_curved_streets() {
        for k in [0.0, 1.0 / 90.0, -1.0 / 250.0] {
            let st = street(k);
            for (s, l) in [(0.0, 0.0), (35.0, 4.5), (-80.0, -12.0), (99.0, 30.0)] {
                let (p, _) = st.at(s, l);
                let (s2, l2) = st.local(p[0], p[1]);
                assert!(
                    (s - s2).abs() < 1e-9 && (l - l2).abs() < 1e-9,
                    "k {k}: ({s}, {l}) -> ({s2}, {l2})"
                );
            }
        }
    }

    #[test]
    fn a_curved_centre_line_is_an_arc_of_its_radius() {
        // From the definition: the centre of curvature lies 1/k to the left of the start, every
        // centre-line point 1/|k| from it, and the heading turns by k s.
        let k = 1.0 / 120.0;
        let st = street(k);
        let c = [12.0 - 0.7f64.sin() * 120.0, -4.0 + 0.7f64.cos() * 120.0];
        for s in [-60.0, 0.0, 25.0, 90.0] {
            let (p, h) = st.at(s, 0.0);
            assert!(((p[0] - c[0]).hypot(p[1] - c[1]) - 120.0).abs() < 1e-9);
            assert!((h - (0.7 + k * s)).abs() < 1e-12);
            // The heading is the direction of travel: a small step ahead moves along it.
            let (q, _) = st.at(s + 1e-4, 0.0);
            let dir = (q[1] - p[1]).atan2(q[0] - p[0]);
            assert!((dir - h).abs() < 1e-3, "{dir} vs {h}");
        }
        // A point 3 m to the left of the centre line is 3 m closer to the centre (left turn).
        let (p, _) = st.at(10.0, 3.0);
        assert!(((p[0] - c[0]).hypot(p[1] - c[1]) - 117.0).abs() < 1e-9);
    }

    #[test]
    fn seeds_draw_curving_streets_and_junctions_of_every_kind_and_angle() {
        let (mut curved, mut skewed, mut right_angled) = (0, 0, 0);
        let (mut left, mut right, mut both) = (0, 0, 0);
        for seed in 0..60 {
            let w = World::generate(seed, 20.0);
            curved += usize::from(w.main().curvature != 0.0);
            for (j, side) in w.junctions.iter().zip(&w.streets[1..]) {
                let (_, h) = w.main().at(*j, 0.0);
                let angle = (side.heading - h).rem_euclid(PI);
                let off_square = (angle - FRAC_PI_2).abs();
                skewed += usize::from(off_square > 0.6);
                right_angled += usize::from(off_square < 0.2);
                match (side.s_from < 0.0, side.s_to > 0.0) {
                    (false, true) => left += 1,
                    (true, false) => right += 1,
                    (true, true) => both += 1,
                    (false, false) => panic!("seed {seed}: an empty side street"),
                }
            }
        }
        assert!(
            (15..45).contains(&curved),
            "{curved} of 60 main streets curve"
        );
        assert!(
            skewed > 10 && right_angled > 4,
            "skewed {skewed}, near-square {right_angled}"
        );
        assert!(
            left > 5 && right > 5 && both > 5,
            "T left {left}, T right {right}, crossings {both}"
        );
    }

    #[test]
    fn the_ground_follows_the_cross_section_and_the_terrain() {
        let w = World::generate(5, 20.0);
        let m = *w.main();
        for s in [0.0, 10.0, 20.0] {
            // Away from junctions, as the drive's first metres are in seed 5.
            if w.junctions.iter().any(|j| (j - s).abs() < 30.0) {
                continue;
            }
            let at = |l: f64| {
                let (p, _) = m.at(s, l);
                (w.ground_at(p[0], p[1]), w.base_height(p[0], p[1]))
            };
            let (g, base) = at(-m.road_half_width / 2.0);
            assert_eq!(g.label, label::ROAD);
            assert_eq!(g.height, base);
            let (g, base) = at(m.kerb() + m.sidewalk_width / 2.0);
            assert_eq!(g.label, label::SIDEWALK);
            assert!((g.height - base - m.kerb_height).abs() < 1e-12);
            if m.parking_width > 0.0 {
                assert_eq!(
                    at(-(m.road_half_width + m.parking_width / 2.0)).0.label,
                    label::PARKING
                );
            }
            let (g, _) = at(m.front() + 20.0);
            assert!([label::TERRAIN, label::OTHER_GROUND].contains(&g.label));
        }
    }

    #[test]
    fn a_turned_box_is_hit_where_its_face_is() {
        // A 4 x 2 m box turned by 45 degrees at the origin, seen along -x from x = 10 at
        // z = 1. A point (x, 0) is (x, -x) / sqrt(2) in the box's frame, inside while
        // x / sqrt(2) <= 1: the ray enters at x = sqrt(2), through the long face y = -1 of the
        // box's frame, whose normal is (1, -1) / sqrt(2) in the world.
        let o = Object {
            shape: Shape::Box {
                half: [2.0, 1.0],
                z0: 0.0,
                z1: 2.0,
            },
            motion: Motion::Fixed {
                c: [0.0, 0.0, 0.0],
                yaw: PI / 4.0,
            },
            label: label::CAR,
            instance: 1,
            intensity: 0.3,
        };
        let pose = Pose {
            c: [0.0; 3],
            yaw: PI / 4.0,
        };
        let h = 0.5f64.sqrt();
        let (s, n) = o.hit(&pose, &[10.0, 0.0, 1.0], &[-1.0, 0.0, 0.0]).unwrap();
        assert!((s - (10.0 - 2f64.sqrt())).abs() < 1e-9, "{s}");
        assert!(
            (n[0] - h).abs() < 1e-9 && (n[1] + h).abs() < 1e-9 && n[2] == 0.0,
            "{n:?}"
        );
        // Along -y from y = 10: (0, y) is (y, y) / sqrt(2), through the face y = +1 at
        // y = sqrt(2), normal (-1, 1) / sqrt(2).
        let (s, n) = o.hit(&pose, &[0.0, 10.0, 1.0], &[0.0, -1.0, 0.0]).unwrap();
        assert!((s - (10.0 - 2f64.sqrt())).abs() < 1e-9, "{s}");
        assert!((n[0] + h).abs() < 1e-9 && (n[1] - h).abs() < 1e-9, "{n:?}");
        // From above, straight down onto the top face.
        let (s, n) = o.hit(&pose, &[0.5, 0.2, 5.0], &[0.0, 0.0, -1.0]).unwrap();
        assert!((s - 3.0).abs() < 1e-9 && n == [0.0, 0.0, 1.0], "{s} {n:?}");
        // Above it: no hit.
        assert!(o.hit(&pose, &[10.0, 0.0, 2.5], &[-1.0, 0.0, 0.0]).is_none());
    }
}
