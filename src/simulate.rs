//! Synthetic SemanticKITTI sequences: a procedural urban street scanned by a simulated
//! Velodyne HDL-64E on a car driving along it. Deterministic for a given seed.
//!
//! The scene: a straight street along world +x with road, lane markings, parking lanes,
//! raised sidewalks, terrain and other-ground patches, buildings with gaps, fences, poles,
//! traffic signs, trees (trunk + crown), bushes, parked cars, trucks and bicycles, standing
//! people, and moving cars, cyclists and pedestrians (SemanticKITTI moving labels 252-254,
//! one instance id per object for the whole sequence). The seed also draws the street's
//! [`Layout`]: road width, parking lanes or none, sidewalk and verge widths, building setback,
//! cross streets, and how dense vegetation, parking and other ground are, so that different
//! seeds give different streets, not one street with other objects.

use crate::io::write_atomic;
use crate::progress::Progress;
use anyhow::{Context, Result};
use nalgebra::{Matrix4, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// SemanticKITTI raw labels used by the scene.
pub mod label {
    #![allow(missing_docs)]
    pub const CAR: u16 = 10;
    pub const BICYCLE: u16 = 11;
    pub const TRUCK: u16 = 18;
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

/// Settings of a simulated sequence.
#[derive(Clone, Copy, Debug)]
pub struct SimConfig {
    /// Number of scans (10 Hz).
    pub scans: usize,
    /// Seed of the scene and the sensor noise.
    pub seed: u64,
    /// Ego speed [m/s].
    pub ego_speed: f64,
    /// Sequence number: the files go to `sequences/NN` (two digits).
    pub sequence: u32,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scans: 10,
            seed: 1,
            ego_speed: 8.0,
            sequence: 0,
        }
    }
}

/// The street's cross-section and what is along it, drawn from the seed. Widths \[m\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    /// Half the road's width (the road spans |y| < this).
    pub road_half_width: f64,
    /// Width of the parking lane beside the road on each side (0: none).
    pub parking_width: f64,
    /// Width of the raised sidewalk.
    pub sidewalk_width: f64,
    /// Height of the sidewalk's kerb.
    pub kerb_height: f64,
    /// Width of the verge (terrain / other ground) between sidewalk and buildings.
    pub verge_width: f64,
    /// World x of the centres of the cross streets.
    pub cross_streets: [f64; 4],
    /// Number of cross streets in use (the first ones of `cross_streets`).
    pub cross_street_count: usize,
    /// Half the width of a cross street's road.
    pub cross_half_width: f64,
    /// Mean spacing of street trees.
    pub tree_spacing: f64,
    /// Probability that a gap between buildings holds a bush (else a fence).
    pub bush_share: f64,
    /// Share of the verge that is other ground (driveways, gravel) rather than terrain.
    pub other_ground_share: f64,
    /// Mean gap between parked vehicles.
    pub parking_gap: f64,
}

impl Layout {
    /// Draws the layout of the street of `seed`, with cross streets in world x in
    /// `[x_from, x_to]`.
    pub fn generate(seed: u64, x_from: f64, x_to: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_1A70_u64);
        let road_half_width = rng.random_range(3.4..7.6);
        let parking_width = if rng.random_bool(0.25) {
            0.0
        } else {
            rng.random_range(2.0..2.6)
        };
        let sidewalk_width = rng.random_range(1.6..4.0);
        let kerb_height = rng.random_range(0.08..0.16);
        let verge_width = rng.random_range(0.5..6.0);
        let mut cross_streets = [0.0; 4];
        let mut cross_street_count = 0;
        // Cross streets every 50 to 130 m, the first one within reach of the start.
        let mut x = x_from + rng.random_range(60.0..150.0);
        while x < x_to && cross_street_count < cross_streets.len() {
            cross_streets[cross_street_count] = x;
            cross_street_count += 1;
            x += rng.random_range(50.0..130.0);
        }
        Self {
            road_half_width,
            parking_width,
            sidewalk_width,
            kerb_height,
            verge_width,
            cross_streets,
            cross_street_count,
            cross_half_width: rng.random_range(3.0..5.5),
            tree_spacing: rng.random_range(7.0..26.0),
            bush_share: rng.random_range(0.2..0.8),
            other_ground_share: rng.random_range(0.05..0.35),
            parking_gap: rng.random_range(1.0..12.0),
        }
    }

    /// Where the parking lane (or, without one, the road) ends.
    fn kerb_y(&self) -> f64 {
        self.road_half_width + self.parking_width
    }

    /// Where the sidewalk ends.
    fn sidewalk_outer_y(&self) -> f64 {
        self.kerb_y() + self.sidewalk_width
    }

    /// Where the building fronts are.
    pub fn building_y(&self) -> f64 {
        self.sidewalk_outer_y() + self.verge_width
    }

    /// The lateral position of the ego lane's centre (right-hand traffic).
    pub fn ego_lane_y(&self) -> f64 {
        -self.road_half_width / 2.0
    }

    /// Distance along x from `x` to the nearest cross street's centre line.
    fn cross_distance(&self, x: f64) -> f64 {
        self.cross_streets[..self.cross_street_count]
            .iter()
            .map(|c| (x - c).abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether world x `[x0, x1]` overlaps a cross street with its sidewalks (where no
    /// building, fence, parked car or tree stands).
    fn crosses_street(&self, x0: f64, x1: f64) -> bool {
        let half = self.cross_half_width + self.sidewalk_width;
        self.cross_streets[..self.cross_street_count]
            .iter()
            .any(|c| x1 > c - half && x0 < c + half)
    }
}

/// The HDL-64E model.
const BEAMS: usize = 64;
const AZIMUTH_STEPS: usize = 2083;
const SENSOR_HEIGHT: f64 = 1.73;
const MAX_RANGE: f64 = 120.0;
const MIN_RANGE: f64 = 0.9;
const RANGE_NOISE_M: f64 = 0.02;
const DROPOUT: f64 = 0.015;
const SCAN_PERIOD_S: f64 = 0.1;

/// KITTI odometry sequence 00 calibration: camera projections and velodyne-to-camera `Tr`.
const CALIB_P: [[f64; 12]; 4] = [
    [
        718.856, 0.0, 607.1928, 0.0, 0.0, 718.856, 185.2157, 0.0, 0.0, 0.0, 1.0, 0.0,
    ],
    [
        718.856, 0.0, 607.1928, -386.1448, 0.0, 718.856, 185.2157, 0.0, 0.0, 0.0, 1.0, 0.0,
    ],
    [
        718.856,
        0.0,
        607.1928,
        45.38225,
        0.0,
        718.856,
        185.2157,
        -0.1130887,
        0.0,
        0.0,
        1.0,
        0.003779761,
    ],
    [
        718.856,
        0.0,
        607.1928,
        -337.2877,
        0.0,
        718.856,
        185.2157,
        2.369057,
        0.0,
        0.0,
        1.0,
        0.004915215,
    ],
];
/// Velodyne-to-left-camera transform of KITTI sequence 00 (3 x 4, row-major).
pub const CALIB_TR: [f64; 12] = [
    4.276802385584e-04,
    -9.999672484946e-01,
    -8.084491683471e-03,
    -1.198459927713e-02,
    -7.210626507497e-03,
    8.081198471645e-03,
    -9.999413164504e-01,
    -5.403984729748e-02,
    9.999738645903e-01,
    4.859485810390e-04,
    -7.206933692422e-03,
    -2.921968648686e-01,
];

/// A 3 x 4 row-major matrix as a 4 x 4 homogeneous transform.
pub fn mat34_to_4(m: &[f64; 12]) -> Matrix4<f64> {
    Matrix4::new(
        m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11], 0.0, 0.0, 0.0,
        1.0,
    )
}

#[derive(Clone, Copy, Debug)]
enum Shape {
    /// Axis-aligned box (world frame, at time 0).
    Box { min: [f64; 3], max: [f64; 3] },
    /// Vertical cylinder.
    Cylinder {
        c: [f64; 2],
        r: f64,
        z0: f64,
        z1: f64,
    },
    /// Axis-aligned ellipsoid.
    Ellipsoid { c: [f64; 3], r: [f64; 3] },
}

#[derive(Clone, Copy, Debug)]
struct Object {
    shape: Shape,
    label: u16,
    instance: u16,
    intensity: f64,
    /// Velocity along world x [m/s].
    vx: f64,
}

impl Object {
    /// Bounding circle in the xy plane at time `t`.
    fn bounds(&self, t: f64) -> ([f64; 2], f64) {
        let dx = self.vx * t;
        match self.shape {
            Shape::Box { min, max } => {
                let c = [(min[0] + max[0]) / 2.0 + dx, (min[1] + max[1]) / 2.0];
                let r = ((max[0] - min[0]).powi(2) + (max[1] - min[1]).powi(2)).sqrt() / 2.0;
                (c, r)
            }
            Shape::Cylinder { c, r, .. } => ([c[0] + dx, c[1]], r),
            Shape::Ellipsoid { c, r } => ([c[0] + dx, c[1]], r[0].max(r[1])),
        }
    }

    /// Ray parameter of the first hit of `o + s d` (|d| = 1) at time `t`, if any.
    fn hit(&self, o: &[f64; 3], d: &[f64; 3], t: f64) -> Option<f64> {
        let o = [o[0] - self.vx * t, o[1], o[2]];
        match self.shape {
            Shape::Box { min, max } => {
                let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
                for k in 0..3 {
                    if d[k].abs() < 1e-12 {
                        if o[k] < min[k] || o[k] > max[k] {
                            return None;
                        }
                    } else {
                        let a = (min[k] - o[k]) / d[k];
                        let b = (max[k] - o[k]) / d[k];
                        lo = lo.max(a.min(b));
                        hi = hi.min(a.max(b));
                    }
                }
                (lo <= hi && lo > 0.0).then_some(lo)
            }
            Shape::Cylinder { c, r, z0, z1 } => {
                let (px, py) = (o[0] - c[0], o[1] - c[1]);
                let a = d[0] * d[0] + d[1] * d[1];
                if a < 1e-12 {
                    return None;
                }
                let b = px * d[0] + py * d[1];
                let cc = px * px + py * py - r * r;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let s = (-b - disc.sqrt()) / a;
                let z = o[2] + s * d[2];
                (s > 0.0 && z >= z0 && z <= z1).then_some(s)
            }
            Shape::Ellipsoid { c, r } => {
                let p = [
                    (o[0] - c[0]) / r[0],
                    (o[1] - c[1]) / r[1],
                    (o[2] - c[2]) / r[2],
                ];
                let q = [d[0] / r[0], d[1] / r[1], d[2] / r[2]];
                let a = q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
                let b = p[0] * q[0] + p[1] * q[1] + p[2] * q[2];
                let cc = p[0] * p[0] + p[1] * p[1] + p[2] * p[2] - 1.0;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let s = (-b - disc.sqrt()) / a;
                (s > 0.0).then_some(s)
            }
        }
    }
}

/// What the ground is at one place.
#[derive(Clone, Copy, Debug)]
struct Ground {
    /// SemanticKITTI raw label.
    label: u16,
    /// Surface height \[m\] above the road.
    height: f64,
    /// Remission.
    intensity: f64,
}

impl Layout {
    /// The ground at world `(x, y)`.
    fn ground_at(&self, x: f64, y: f64) -> Ground {
        let g = |label, height, intensity| Ground {
            label,
            height,
            intensity,
        };
        let ay = y.abs();
        let dx = self.cross_distance(x);
        let outside_road = ay >= self.road_half_width;
        if outside_road && dx < self.cross_half_width {
            // The cross street's road, joining the main road.
            return g(label::ROAD, 0.0, 0.22);
        }
        if outside_road && dx < self.cross_half_width + self.sidewalk_width {
            return g(label::SIDEWALK, self.kerb_height, 0.3);
        }
        if ay < self.road_half_width {
            let centre_dash = ay < 0.08 && x.rem_euclid(6.0) < 3.0;
            let edge_line = (self.road_half_width - 0.3..self.road_half_width - 0.15).contains(&ay);
            if (centre_dash || edge_line) && dx >= self.cross_half_width {
                g(label::LANE_MARKING, 0.0, 0.7)
            } else {
                g(label::ROAD, 0.0, 0.22)
            }
        } else if ay < self.kerb_y() {
            g(label::PARKING, 0.0, 0.25)
        } else if ay < self.sidewalk_outer_y() {
            g(label::SIDEWALK, self.kerb_height, 0.3)
        } else {
            // Patches of other ground (driveways, gravel) in the verge and beyond.
            let period = 37.0;
            let patch = (x + if y > 0.0 { 7.0 } else { 0.0 }).rem_euclid(period)
                < period * self.other_ground_share;
            if patch {
                g(label::OTHER_GROUND, 0.05, 0.28)
            } else {
                g(label::TERRAIN, 0.05, 0.32)
            }
        }
    }
}

/// The procedural street.
struct Scene {
    layout: Layout,
    objects: Vec<Object>,
}

/// Builds a scene's objects: one method per kind of thing along the street, all drawing from
/// one random stream so that a seed gives one scene.
struct SceneBuilder {
    layout: Layout,
    rng: ChaCha8Rng,
    objects: Vec<Object>,
    next_instance: u16,
    x_from: f64,
    x_to: f64,
}

impl SceneBuilder {
    fn instance(&mut self) -> u16 {
        let i = self.next_instance;
        self.next_instance = self.next_instance.wrapping_add(1).max(1);
        i
    }

    /// A static object without an instance (stuff classes).
    fn stuff(&mut self, shape: Shape, label: u16, intensity: f64) {
        self.objects.push(Object {
            shape,
            label,
            instance: 0,
            intensity,
            vx: 0.0,
        });
    }

    /// A thing with its own instance id, moving along x at `vx` [m/s].
    fn thing(&mut self, shape: Shape, label: u16, intensity: f64, vx: f64) {
        let instance = self.instance();
        self.objects.push(Object {
            shape,
            label,
            instance,
            intensity,
            vx,
        });
    }

    /// Buildings with gaps behind the verge; the gaps hold fences or bushes. None stands on a
    /// cross street.
    fn buildings(&mut self, side: f64) {
        let front = self.layout.building_y();
        let mut x = self.x_from;
        while x < self.x_to {
            let len = self.rng.random_range(10.0..30.0);
            let depth = self.rng.random_range(8.0..15.0);
            let height = self.rng.random_range(6.0..20.0);
            let intensity = self.rng.random_range(0.15..0.4);
            if !self.layout.crosses_street(x, x + len) {
                let (y0, y1) = (side * front, side * (front + depth));
                self.stuff(
                    Shape::Box {
                        min: [x, y0.min(y1), 0.0],
                        max: [x + len, y0.max(y1), height],
                    },
                    label::BUILDING,
                    intensity,
                );
            }
            x += len;
            let gap = self.rng.random_range(3.0..12.0);
            let bush = self.rng.random_bool(self.layout.bush_share);
            let fence_h = self.rng.random_range(1.0..2.0);
            let r: f64 = self.rng.random_range(0.6..1.4);
            if !self.layout.crosses_street(x, x + gap) {
                let y = side * (front - 0.2);
                if bush {
                    self.stuff(
                        Shape::Ellipsoid {
                            c: [x + gap / 2.0, side * (front - r.min(front - 0.5)), r * 0.6],
                            r: [r * 1.5, r, r * 0.8],
                        },
                        label::VEGETATION,
                        0.2,
                    );
                } else {
                    self.stuff(
                        Shape::Box {
                            min: [x, y - 0.03, 0.0],
                            max: [x + gap, y + 0.03, fence_h],
                        },
                        label::FENCE,
                        0.3,
                    );
                }
            }
            x += gap;
        }
    }

    /// Poles near the kerb, half of them with a traffic sign.
    fn poles(&mut self, side: f64) {
        let y = side * (self.layout.kerb_y() + 0.4);
        let mut x = self.x_from + self.rng.random_range(0.0..10.0);
        while x < self.x_to {
            let h = self.rng.random_range(5.0..7.0);
            let sign = self.rng.random_bool(0.5);
            self.stuff(
                Shape::Cylinder {
                    c: [x, y],
                    r: 0.08,
                    z0: 0.0,
                    z1: h,
                },
                label::POLE,
                0.35,
            );
            if sign {
                self.stuff(
                    Shape::Box {
                        min: [x - 0.02, y - 0.35, 2.2],
                        max: [x + 0.02, y + 0.35, 2.9],
                    },
                    label::TRAFFIC_SIGN,
                    0.92,
                );
            }
            x += self.rng.random_range(18.0..30.0);
        }
    }

    /// Street trees (trunk and crown) on the sidewalk, or in the verge where it is wide.
    fn trees(&mut self, side: f64) {
        let l = self.layout;
        let y = if l.verge_width > 2.5 {
            side * (l.sidewalk_outer_y() + l.verge_width / 2.0)
        } else {
            side * (l.kerb_y() + l.sidewalk_width * 0.6)
        };
        let mut x = self.x_from + self.rng.random_range(0.0..8.0);
        while x < self.x_to {
            let trunk_h = self.rng.random_range(2.2..3.5);
            let r = self.rng.random_range(0.12..0.25);
            let cr = self.rng.random_range(1.5..2.6);
            if !l.crosses_street(x - 1.0, x + 1.0) {
                self.stuff(
                    Shape::Cylinder {
                        c: [x, y],
                        r,
                        z0: 0.0,
                        z1: trunk_h + 0.5,
                    },
                    label::TRUNK,
                    0.25,
                );
                self.stuff(
                    Shape::Ellipsoid {
                        c: [x, y, trunk_h + cr * 0.8],
                        r: [cr, cr, cr * 0.9],
                    },
                    label::VEGETATION,
                    0.18,
                );
            }
            let spacing = l.tree_spacing;
            x += self.rng.random_range(spacing * 0.6..spacing * 1.4);
        }
    }

    /// Parked cars and trucks in the parking lane (none without one), now and then a bicycle
    /// by the kerb.
    fn parked_vehicles(&mut self, side: f64) {
        let l = self.layout;
        if l.parking_width == 0.0 {
            return;
        }
        let mut x = self.x_from + self.rng.random_range(0.0..5.0);
        while x < self.x_to {
            let truck = self.rng.random_bool(0.15);
            let (len, w, h, lab) = if truck {
                (7.5, 2.4, 3.2, label::TRUCK)
            } else {
                (4.4, 1.8, 1.5, label::CAR)
            };
            let yc = side * (l.road_half_width + l.parking_width / 2.0 + 0.1);
            let intensity = self.rng.random_range(0.05..0.6);
            if !l.crosses_street(x, x + len) {
                self.thing(
                    Shape::Box {
                        min: [x, yc - w / 2.0, 0.15],
                        max: [x + len, yc + w / 2.0, h],
                    },
                    lab,
                    intensity,
                    0.0,
                );
            }
            x += len
                + self
                    .rng
                    .random_range(l.parking_gap * 0.2..l.parking_gap * 1.8);
            if self.rng.random_bool(0.15) {
                let yb = side * (l.kerb_y() + 0.4);
                if !l.crosses_street(x, x + 1.7) {
                    self.thing(
                        Shape::Box {
                            min: [x, yb - 0.3, l.kerb_height],
                            max: [x + 1.7, yb + 0.3, 1.1],
                        },
                        label::BICYCLE,
                        0.3,
                        0.0,
                    );
                }
                x += 2.5;
            }
        }
    }

    /// People on the sidewalk: some standing, some walking along it.
    fn people(&mut self, side: f64) {
        let l = self.layout;
        let (y_in, y_out) = (l.kerb_y() + 0.7, l.sidewalk_outer_y() - 0.3);
        let mut x = self.x_from + self.rng.random_range(0.0..6.0);
        while x < self.x_to {
            let walking = self.rng.random_bool(0.6);
            let yc = side * self.rng.random_range(y_in.min(y_out - 0.01)..y_out);
            let z1 = self.rng.random_range(1.55..1.9);
            let vx = if walking {
                side * self.rng.random_range(1.0..1.6)
            } else {
                0.0
            };
            let lab = if walking {
                label::MOVING_PERSON
            } else {
                label::PERSON
            };
            self.thing(
                Shape::Cylinder {
                    c: [x, yc],
                    r: 0.25,
                    z0: l.kerb_height,
                    z1,
                },
                lab,
                0.22,
                vx,
            );
            x += self.rng.random_range(6.0..20.0);
        }
    }

    /// Cyclists by the road edge, riding on the right.
    fn cyclists(&mut self, side: f64) {
        let yc = side * (self.layout.road_half_width - 0.9);
        let mut x = self.x_from + self.rng.random_range(0.0..20.0);
        while x < self.x_to {
            let vx = -side * self.rng.random_range(3.5..6.0);
            self.thing(
                Shape::Box {
                    min: [x, yc - 0.3, 0.0],
                    max: [x + 1.8, yc + 0.3, 1.75],
                },
                label::MOVING_BICYCLIST,
                0.3,
                vx,
            );
            x += self.rng.random_range(25.0..60.0);
        }
    }

    /// Moving cars: oncoming on the left lane, same direction on the ego lane (ahead of or
    /// behind the ego car, never overlapping it).
    fn moving_cars(&mut self, side: f64) {
        let lane_y = side * self.layout.road_half_width / 2.0;
        let ego_lane = side < 0.0;
        let mut x = self.x_from + self.rng.random_range(0.0..15.0);
        while x < self.x_to {
            if ego_lane && (-12.0..25.0).contains(&x) {
                x = 25.0;
            }
            let speed = if ego_lane {
                8.0
            } else {
                -self.rng.random_range(6.0..13.0)
            };
            let intensity = self.rng.random_range(0.05..0.7);
            self.thing(
                Shape::Box {
                    min: [x, lane_y - 0.9, 0.15],
                    max: [x + 4.4, lane_y + 0.9, 1.5],
                },
                label::MOVING_CAR,
                intensity,
                speed,
            );
            x += self.rng.random_range(20.0..45.0);
        }
    }
}

impl Scene {
    fn generate(seed: u64, x_from: f64, x_to: f64) -> Self {
        let layout = Layout::generate(seed, x_from, x_to);
        let mut b = SceneBuilder {
            layout,
            rng: ChaCha8Rng::seed_from_u64(seed),
            objects: Vec::new(),
            next_instance: 1,
            x_from,
            x_to,
        };
        for side in [-1.0f64, 1.0] {
            b.buildings(side);
            b.poles(side);
            b.trees(side);
            b.parked_vehicles(side);
            b.people(side);
            b.cyclists(side);
            b.moving_cars(side);
        }
        Scene {
            layout,
            objects: b.objects,
        }
    }
}

/// Ego pose at scan `k` on a lane at `lane_y`: world position of the sensor and yaw \[rad\].
fn ego_pose(cfg: &SimConfig, lane_y: f64, k: usize) -> ([f64; 3], f64) {
    let t = k as f64 * SCAN_PERIOD_S;
    let x = cfg.ego_speed * t;
    // A gentle lane-keeping wobble, so that poses carry rotations too.
    let y = lane_y + 0.15 * (0.7 * t).sin();
    let yaw = 0.01 * (0.7 * t).cos();
    ([x, y, SENSOR_HEIGHT], yaw)
}

/// Beam elevations \[deg\] of the HDL-64E model: upper block +2.0 to -8.33, lower -8.83 to -24.9.
fn elevations() -> [f64; BEAMS] {
    let mut e = [0.0; BEAMS];
    for (i, v) in e.iter_mut().enumerate() {
        *v = if i < 32 {
            2.0 - (2.0 + 8.33) * i as f64 / 31.0
        } else {
            -8.83 - (24.9 - 8.83) * (i - 32) as f64 / 31.0
        };
    }
    e
}

/// Points (KITTI `.bin` bytes) and labels (`.label` bytes) of scan `k`.
fn scan(scene: &Scene, cfg: &SimConfig, k: usize) -> (Vec<u8>, Vec<u8>) {
    let time = k as f64 * SCAN_PERIOD_S;
    let (pos, yaw) = ego_pose(cfg, scene.layout.ego_lane_y(), k);
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
    let inv = rot.inverse();
    let elev = elevations();
    let mut rng =
        ChaCha8Rng::seed_from_u64(cfg.seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(k as u64 + 1)));
    // Per-laser azimuth offsets, fixed for the sensor (seeded from the scene seed).
    let mut lrng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(77));
    let offsets: Vec<f64> = (0..BEAMS)
        .map(|_| lrng.random_range(-0.0015..0.0015))
        .collect();

    // Cull objects per azimuth column through their bounding circles.
    let near: Vec<(usize, f64, f64)> = scene
        .objects
        .iter()
        .enumerate()
        .filter_map(|(i, o)| {
            let (c, r) = o.bounds(time);
            let (dx, dy) = (c[0] - pos[0], c[1] - pos[1]);
            let d = (dx * dx + dy * dy).sqrt();
            if d - r > MAX_RANGE {
                return None;
            }
            let half = if d <= r {
                std::f64::consts::PI
            } else {
                (r / d).asin() + 0.01
            };
            Some((i, dy.atan2(dx), half))
        })
        .collect();

    let mut pts = Vec::with_capacity(BEAMS * AZIMUTH_STEPS * 16);
    let mut labs = Vec::with_capacity(BEAMS * AZIMUTH_STEPS * 4);
    let mut candidates = Vec::new();
    for step in 0..AZIMUTH_STEPS {
        let az_local =
            std::f64::consts::PI - std::f64::consts::TAU * step as f64 / AZIMUTH_STEPS as f64;
        let az_world = az_local + yaw;
        candidates.clear();
        for &(i, c, half) in &near {
            let diff = (az_world - c + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            if diff.abs() <= half + 0.003 {
                candidates.push(i);
            }
        }
        for (b, e) in elev.iter().enumerate() {
            if rng.random_bool(DROPOUT) {
                continue;
            }
            let a = az_world + offsets[b];
            let el = e.to_radians();
            let d = [el.cos() * a.cos(), el.cos() * a.sin(), el.sin()];
            let mut best = f64::INFINITY;
            let mut hit: Option<(u16, u16, f64)> = None;
            for &i in &candidates {
                let o = &scene.objects[i];
                if let Some(s) = o.hit(&pos, &d, time) {
                    if s < best {
                        best = s;
                        hit = Some((o.label, o.instance, o.intensity));
                    }
                }
            }
            // Ground: try the plane of the zone the z = 0 hit falls in.
            if d[2] < 0.0 {
                let mut s = -pos[2] / d[2];
                let mut g = scene.layout.ground_at(pos[0] + s * d[0], pos[1] + s * d[1]);
                if g.height != 0.0 {
                    s = (g.height - pos[2]) / d[2];
                    g = scene.layout.ground_at(pos[0] + s * d[0], pos[1] + s * d[1]);
                }
                if s < best {
                    best = s;
                    hit = Some((g.label, 0, g.intensity));
                }
            }
            let Some((lab, instance, inten)) = hit else {
                continue;
            };
            if !(MIN_RANGE..MAX_RANGE).contains(&best) {
                continue;
            }
            let range = best + gaussian(&mut rng) * RANGE_NOISE_M;
            let world = Vector3::new(
                pos[0] + range * d[0],
                pos[1] + range * d[1],
                pos[2] + range * d[2],
            );
            let local = inv * (world - Vector3::new(pos[0], pos[1], pos[2]));
            let remission = (inten + gaussian(&mut rng) * 0.04).clamp(0.0, 0.99);
            for v in [
                local.x as f32,
                local.y as f32,
                local.z as f32,
                remission as f32,
            ] {
                pts.extend_from_slice(&v.to_le_bytes());
            }
            labs.extend_from_slice(&(u32::from(lab) | (u32::from(instance) << 16)).to_le_bytes());
        }
    }
    (pts, labs)
}

/// A standard normal sample (Box-Muller).
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Generates scan `k` of the sequence `cfg` in memory: KITTI `.bin` bytes and `.label` bytes.
pub fn generate_scan(cfg: &SimConfig, k: usize) -> (Vec<u8>, Vec<u8>) {
    scan(&scene_for(cfg), cfg, k)
}

fn scene_for(cfg: &SimConfig) -> Scene {
    let x_to = cfg.ego_speed * SCAN_PERIOD_S * cfg.scans as f64;
    Scene::generate(cfg.seed, -MAX_RANGE - 20.0, x_to + MAX_RANGE + 20.0)
}

/// Velodyne pose of scan `k` relative to scan 0 (4 x 4).
pub fn velodyne_pose(cfg: &SimConfig, k: usize) -> Matrix4<f64> {
    // The lane's lateral offset cancels in the relative pose.
    let world = |k| {
        let (p, yaw) = ego_pose(cfg, 0.0, k);
        let mut m = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw).to_homogeneous();
        m[(0, 3)] = p[0];
        m[(1, 3)] = p[1];
        m[(2, 3)] = p[2];
        m
    };
    let w0: Matrix4<f64> = world(0);
    w0.try_inverse().unwrap_or_else(Matrix4::identity) * world(k)
}

/// `v` as KITTI writes it: `%.12e`, e.g. `-1.198459927713e-02`.
fn sci(v: f64, digits: usize) -> String {
    let s = format!("{v:.digits$e}");
    match s.split_once('e') {
        Some((mantissa, exp)) => {
            let e: i32 = exp.parse().unwrap_or(0);
            format!("{mantissa}e{}{:02}", if e < 0 { '-' } else { '+' }, e.abs())
        }
        None => s,
    }
}

/// The top 3 x 4 of `m`, row-major, space-separated.
fn fmt_row(m: &Matrix4<f64>) -> String {
    let mut out = Vec::with_capacity(12);
    for r in 0..3 {
        for c in 0..4 {
            out.push(sci(m[(r, c)], 12));
        }
    }
    out.join(" ")
}

/// What a simulation wrote.
#[derive(Debug)]
pub struct SimSummary {
    /// The sequence directory (`OUT/sequences/NN`).
    pub sequence_dir: PathBuf,
    /// Points per scan.
    pub points: Vec<usize>,
}

/// Writes sequence `cfg.sequence` of `cfg.scans` scans under `out/sequences/NN/` (velodyne, labels,
/// poses.txt in the left-camera frame, calib.txt, times.txt), scans in parallel; `progress`
/// hears of every finished scan (stage "simulating").
pub fn simulate(out: &Path, cfg: &SimConfig, progress: &dyn Progress) -> Result<SimSummary> {
    let seq = out.join("sequences").join(format!("{:02}", cfg.sequence));
    let velo = seq.join("velodyne");
    let labels = seq.join("labels");
    for d in [&velo, &labels] {
        std::fs::create_dir_all(d)
            .with_context(|| format!("{}: cannot create directory", d.display()))?;
    }
    let scene = scene_for(cfg);
    progress.start("simulating", cfg.scans as u64);
    let points = (0..cfg.scans)
        .into_par_iter()
        .map(|k| -> Result<usize> {
            let (pts, labs) = scan(&scene, cfg, k);
            write_atomic(
                &velo.join(format!("{k:06}.bin")),
                |w| Ok(w.write_all(&pts)?),
            )?;
            write_atomic(&labels.join(format!("{k:06}.label")), |w| {
                Ok(w.write_all(&labs)?)
            })?;
            progress.step();
            Ok(pts.len() / 16)
        })
        .collect::<Result<Vec<_>>>();
    progress.finish();
    let points = points?;

    let tr = mat34_to_4(&CALIB_TR);
    let tr_inv = tr.try_inverse().context("calibration Tr is singular")?;
    let mut poses = String::new();
    let mut times = String::new();
    for k in 0..cfg.scans {
        // SemanticKITTI stores left-camera poses: P = Tr * V * Tr^-1.
        let p = tr * velodyne_pose(cfg, k) * tr_inv;
        poses.push_str(&fmt_row(&p));
        poses.push('\n');
        times.push_str(&sci(k as f64 * SCAN_PERIOD_S, 6));
        times.push('\n');
    }
    let mut calib = String::new();
    for (i, p) in CALIB_P.iter().enumerate() {
        calib.push_str(&format!("P{i}: {}\n", fmt_row(&mat34_to_4(p))));
    }
    calib.push_str(&format!("Tr: {}\n", fmt_row(&tr)));
    write_atomic(&seq.join("poses.txt"), |w| {
        Ok(w.write_all(poses.as_bytes())?)
    })?;
    write_atomic(&seq.join("times.txt"), |w| {
        Ok(w.write_all(times.as_bytes())?)
    })?;
    write_atomic(&seq.join("calib.txt"), |w| {
        Ok(w.write_all(calib.as_bytes())?)
    })?;
    Ok(SimSummary {
        sequence_dir: seq,
        points,
    })
}
