//! Synthetic SemanticKITTI sequences: a procedural urban street scanned by a simulated
//! Velodyne HDL-64E on a car driving along it. Deterministic for a given seed.
//!
//! The scene: a straight street along world +x with road, lane markings, parking lanes,
//! raised sidewalks, terrain and other-ground patches, buildings with gaps, fences, poles,
//! traffic signs, trees (trunk + crown), bushes, parked cars, trucks and bicycles, standing
//! people, and moving cars, cyclists and pedestrians (SemanticKITTI moving labels 252-254,
//! one instance id per object for the whole sequence).

use crate::io::write_atomic;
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
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scans: 10,
            seed: 1,
            ego_speed: 8.0,
        }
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
const EGO_LANE_Y: f64 = -2.75;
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

/// The procedural street.
struct Scene {
    objects: Vec<Object>,
}

/// Ground class and height [m] at world `(x, y)`.
fn ground_at(x: f64, y: f64) -> (u16, f64, f64) {
    let ay = y.abs();
    if ay < 5.5 {
        let centre_dash = ay < 0.08 && x.rem_euclid(6.0) < 3.0;
        let edge_line = (5.2..5.35).contains(&ay);
        if centre_dash || edge_line {
            (label::LANE_MARKING, 0.0, 0.7)
        } else {
            (label::ROAD, 0.0, 0.22)
        }
    } else if ay < 7.5 {
        (label::PARKING, 0.0, 0.25)
    } else if ay < 10.0 {
        (label::SIDEWALK, 0.12, 0.3)
    } else {
        // Patches of other ground (driveways, gravel) in the terrain strip.
        let patch = (x + if y > 0.0 { 7.0 } else { 0.0 }).rem_euclid(37.0) < 6.0;
        if patch {
            (label::OTHER_GROUND, 0.05, 0.28)
        } else {
            (label::TERRAIN, 0.05, 0.32)
        }
    }
}

impl Scene {
    fn generate(seed: u64, x_from: f64, x_to: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut objects = Vec::new();
        let mut next_instance = 1u16;
        let mut inst = || {
            let i = next_instance;
            next_instance = next_instance.wrapping_add(1).max(1);
            i
        };
        let stuff = |shape, label, intensity| Object {
            shape,
            label,
            instance: 0,
            intensity,
            vx: 0.0,
        };
        for side in [-1.0f64, 1.0] {
            // Buildings with gaps; the gaps hold fences, bushes and terrain.
            let mut x = x_from;
            while x < x_to {
                let len = rng.random_range(10.0..30.0);
                let depth = rng.random_range(8.0..15.0);
                let height = rng.random_range(6.0..20.0);
                let y0 = side * 13.0;
                let y1 = side * (13.0 + depth);
                objects.push(stuff(
                    Shape::Box {
                        min: [x, y0.min(y1), 0.0],
                        max: [x + len, y0.max(y1), height],
                    },
                    label::BUILDING,
                    rng.random_range(0.15..0.4),
                ));
                x += len;
                let gap = rng.random_range(3.0..12.0);
                if rng.random_bool(0.5) {
                    objects.push(stuff(
                        Shape::Box {
                            min: [x, side * 12.8 - 0.03, 0.0],
                            max: [x + gap, side * 12.8 + 0.03, rng.random_range(1.0..2.0)],
                        },
                        label::FENCE,
                        0.3,
                    ));
                } else {
                    let r = rng.random_range(0.6..1.4);
                    objects.push(stuff(
                        Shape::Ellipsoid {
                            c: [x + gap / 2.0, side * 11.5, r * 0.6],
                            r: [r * 1.5, r, r * 0.8],
                        },
                        label::VEGETATION,
                        0.2,
                    ));
                }
                x += gap;
            }
            // Poles with some traffic signs, trees, along the sidewalk.
            let mut x = x_from + rng.random_range(0.0..10.0);
            while x < x_to {
                let h = rng.random_range(5.0..7.0);
                objects.push(stuff(
                    Shape::Cylinder {
                        c: [x, side * 7.9],
                        r: 0.08,
                        z0: 0.0,
                        z1: h,
                    },
                    label::POLE,
                    0.35,
                ));
                if rng.random_bool(0.5) {
                    objects.push(stuff(
                        Shape::Box {
                            min: [x - 0.02, side * 7.9 - 0.35, 2.2],
                            max: [x + 0.02, side * 7.9 + 0.35, 2.9],
                        },
                        label::TRAFFIC_SIGN,
                        0.92,
                    ));
                }
                x += rng.random_range(18.0..30.0);
            }
            let mut x = x_from + rng.random_range(0.0..8.0);
            while x < x_to {
                let trunk_h = rng.random_range(2.2..3.5);
                let r = rng.random_range(0.12..0.25);
                objects.push(stuff(
                    Shape::Cylinder {
                        c: [x, side * 9.4],
                        r,
                        z0: 0.0,
                        z1: trunk_h + 0.5,
                    },
                    label::TRUNK,
                    0.25,
                ));
                let cr = rng.random_range(1.5..2.6);
                objects.push(stuff(
                    Shape::Ellipsoid {
                        c: [x, side * 9.4, trunk_h + cr * 0.8],
                        r: [cr, cr, cr * 0.9],
                    },
                    label::VEGETATION,
                    0.18,
                ));
                x += rng.random_range(9.0..16.0);
            }
            // Parked vehicles in the parking lane, now and then a bicycle by the kerb.
            let mut x = x_from + rng.random_range(0.0..5.0);
            while x < x_to {
                let truck = rng.random_bool(0.15);
                let (len, w, h, lab) = if truck {
                    (7.5, 2.4, 3.2, label::TRUCK)
                } else {
                    (4.4, 1.8, 1.5, label::CAR)
                };
                let yc = side * 6.5;
                objects.push(Object {
                    shape: Shape::Box {
                        min: [x, yc - w / 2.0, 0.15],
                        max: [x + len, yc + w / 2.0, h],
                    },
                    label: lab,
                    instance: inst(),
                    intensity: rng.random_range(0.05..0.6),
                    vx: 0.0,
                });
                x += len + rng.random_range(1.0..9.0);
                if rng.random_bool(0.15) {
                    objects.push(Object {
                        shape: Shape::Box {
                            min: [x, side * 7.6 - 0.3, 0.12],
                            max: [x + 1.7, side * 7.6 + 0.3, 1.1],
                        },
                        label: label::BICYCLE,
                        instance: inst(),
                        intensity: 0.3,
                        vx: 0.0,
                    });
                    x += 2.5;
                }
            }
            // People: some standing, some walking along the sidewalk.
            let mut x = x_from + rng.random_range(0.0..6.0);
            while x < x_to {
                let walking = rng.random_bool(0.6);
                let yc = side * rng.random_range(8.3..9.6);
                objects.push(Object {
                    shape: Shape::Cylinder {
                        c: [x, yc],
                        r: 0.25,
                        z0: 0.12,
                        z1: rng.random_range(1.55..1.9),
                    },
                    label: if walking {
                        label::MOVING_PERSON
                    } else {
                        label::PERSON
                    },
                    instance: inst(),
                    intensity: 0.22,
                    vx: if walking {
                        side * rng.random_range(1.0..1.6)
                    } else {
                        0.0
                    },
                });
                x += rng.random_range(6.0..20.0);
            }
            // Cyclists by the road edge.
            let mut x = x_from + rng.random_range(0.0..20.0);
            while x < x_to {
                let yc = side * 4.6;
                objects.push(Object {
                    shape: Shape::Box {
                        min: [x, yc - 0.3, 0.0],
                        max: [x + 1.8, yc + 0.3, 1.75],
                    },
                    label: label::MOVING_BICYCLIST,
                    instance: inst(),
                    intensity: 0.3,
                    vx: -side * rng.random_range(3.5..6.0),
                });
                x += rng.random_range(25.0..60.0);
            }
            // Moving cars: oncoming on the left lane, same direction on the ego lane (ahead of
            // or behind the ego car, never overlapping it).
            let mut x = x_from + rng.random_range(0.0..15.0);
            while x < x_to {
                let lane_y = if side > 0.0 { 2.75 } else { EGO_LANE_Y };
                let ego_lane = side < 0.0;
                if ego_lane && (-12.0..25.0).contains(&x) {
                    x = 25.0;
                }
                let speed = if ego_lane {
                    8.0
                } else {
                    -rng.random_range(6.0..13.0)
                };
                objects.push(Object {
                    shape: Shape::Box {
                        min: [x, lane_y - 0.9, 0.15],
                        max: [x + 4.4, lane_y + 0.9, 1.5],
                    },
                    label: label::MOVING_CAR,
                    instance: inst(),
                    intensity: rng.random_range(0.05..0.7),
                    vx: speed,
                });
                x += rng.random_range(20.0..45.0);
            }
        }
        Scene { objects }
    }
}

/// Ego pose at scan `k`: world position of the sensor and yaw [rad].
fn ego_pose(cfg: &SimConfig, k: usize) -> ([f64; 3], f64) {
    let t = k as f64 * SCAN_PERIOD_S;
    let x = cfg.ego_speed * t;
    // A gentle lane-keeping wobble, so that poses carry rotations too.
    let y = EGO_LANE_Y + 0.15 * (0.7 * t).sin();
    let yaw = 0.01 * (0.7 * t).cos();
    ([x, y, SENSOR_HEIGHT], yaw)
}

/// Beam elevations [deg] of the HDL-64E model: upper block +2.0 to -8.33, lower -8.83 to -24.9.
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
    let (pos, yaw) = ego_pose(cfg, k);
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
                let (mut lab, h, mut inten) = ground_at(pos[0] + s * d[0], pos[1] + s * d[1]);
                if h != 0.0 {
                    s = (h - pos[2]) / d[2];
                    let g = ground_at(pos[0] + s * d[0], pos[1] + s * d[1]);
                    lab = g.0;
                    inten = g.2;
                }
                if s < best {
                    best = s;
                    hit = Some((lab, 0, inten));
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
    let world = |k| {
        let (p, yaw) = ego_pose(cfg, k);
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
    /// The sequence directory (`OUT/sequences/00`).
    pub sequence_dir: PathBuf,
    /// Points per scan.
    pub points: Vec<usize>,
}

/// Writes a sequence `00` of `cfg.scans` scans under `out/sequences/00/` (velodyne, labels,
/// poses.txt in the left-camera frame, calib.txt, times.txt), scans in parallel; `progress` is
/// called once per finished scan.
pub fn simulate(out: &Path, cfg: &SimConfig, progress: &(dyn Fn() + Sync)) -> Result<SimSummary> {
    let seq = out.join("sequences").join("00");
    let velo = seq.join("velodyne");
    let labels = seq.join("labels");
    for d in [&velo, &labels] {
        std::fs::create_dir_all(d)
            .with_context(|| format!("{}: cannot create directory", d.display()))?;
    }
    let scene = scene_for(cfg);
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
            progress();
            Ok(pts.len() / 16)
        })
        .collect::<Result<Vec<_>>>()?;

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
