//! Synthetic SemanticKITTI sequences: a drive through a procedural city, scanned by a simulated
//! Velodyne HDL-64E on the ego car. Deterministic for a given seed.
//!
//! The seed draws the street network (a main street, straight or curving, that the ego car
//! follows, and side streets joining it at any angle: T, crossing, Y and skewed junctions),
//! each street's cross-section (road, parking lane parallel or angled or none, raised
//! sidewalks, verge), rolling terrain with embankments, and what stands and moves along the
//! streets: buildings with irregular fronts, hedges, walls, fences, bushes, poles, signs, trees,
//! parked and moving vehicles, cyclists, standing, walking and crossing people (SemanticKITTI
//! moving labels 252-254, one instance id per object for the whole sequence). The sensor model
//! is in `sensor.rs`; docs/cli.md (Synthetic data) describes both for users.

mod objects;
mod scene;
mod sensor;
mod world;

use crate::io::write_atomic;
use crate::progress::Progress;
use anyhow::{Context, Result};
use nalgebra::{Matrix4, Rotation3, Vector3};
use objects::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use scene::*;
use sensor::*;
use std::path::{Path, PathBuf};
use world::*;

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

/// Generates scan `k` of the sequence `cfg` in memory: KITTI `.bin` bytes and `.label` bytes.
pub fn generate_scan(cfg: &SimConfig, k: usize) -> (Vec<u8>, Vec<u8>) {
    scan(&scene_for(cfg), cfg, k)
}

/// [`generate_scan`], and the laser ring of every point (0 the highest of the 64 beams, 63 the
/// lowest; elevations from +2.0 deg to -24.9 deg), which a `.bin` file does not hold: for
/// checking ring estimates.
pub fn generate_scan_with_rings(cfg: &SimConfig, k: usize) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
    sensor::scan_with_rings(&scene_for(cfg), cfg, k)
}

fn scene_for(cfg: &SimConfig) -> Scene {
    Scene::generate(cfg.seed, drive_length(cfg), cfg.ego_speed)
}

/// How far the ego car drives along the main street during the sequence.
fn drive_length(cfg: &SimConfig) -> f64 {
    cfg.ego_speed * SCAN_PERIOD_S * cfg.scans as f64
}

/// Velodyne pose of scan `k` relative to scan 0 (4 x 4).
pub fn velodyne_pose(cfg: &SimConfig, k: usize) -> Matrix4<f64> {
    relative_pose(cfg, &World::generate(cfg.seed, drive_length(cfg)), k)
}

/// [`velodyne_pose`] in the street network `world` of `cfg`.
fn relative_pose(cfg: &SimConfig, world: &World, k: usize) -> Matrix4<f64> {
    let at = |k| {
        let (p, rot) = ego_pose(cfg, world, k);
        let mut m = rot.to_homogeneous();
        m[(0, 3)] = p[0];
        m[(1, 3)] = p[1];
        m[(2, 3)] = p[2];
        m
    };
    let w0: Matrix4<f64> = at(0);
    w0.try_inverse().unwrap_or_else(Matrix4::identity) * at(k)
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
        let p = tr * relative_pose(cfg, &scene.world, k) * tr_inv;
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
