//! The simulated HDL-64E: its beams, the ego car's path, and one scan of the scene as KITTI
//! `.bin` points with SemanticKITTI labels.

use super::*;

/// The HDL-64E model.
pub(super) const BEAMS: usize = 64;
pub(super) const AZIMUTH_STEPS: usize = 2083;
pub(super) const SENSOR_HEIGHT: f64 = 1.73;
pub(super) const MAX_RANGE: f64 = 120.0;
pub(super) const MIN_RANGE: f64 = 0.9;
pub(super) const RANGE_NOISE_M: f64 = 0.02;
pub(super) const DROPOUT: f64 = 0.015;
pub(super) const SCAN_PERIOD_S: f64 = 0.1;

/// Ego pose at scan `k` on a lane at `lane_y`: world position of the sensor and yaw \[rad\].
pub(super) fn ego_pose(cfg: &SimConfig, lane_y: f64, k: usize) -> ([f64; 3], f64) {
    let t = k as f64 * SCAN_PERIOD_S;
    let x = cfg.ego_speed * t;
    // A gentle lane-keeping wobble, so that poses carry rotations too.
    let y = lane_y + 0.15 * (0.7 * t).sin();
    let yaw = 0.01 * (0.7 * t).cos();
    ([x, y, SENSOR_HEIGHT], yaw)
}

/// Beam elevations \[deg\] of the HDL-64E model: upper block +2.0 to -8.33, lower -8.83 to -24.9.
pub(super) fn elevations() -> [f64; BEAMS] {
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
pub(super) fn scan(scene: &Scene, cfg: &SimConfig, k: usize) -> (Vec<u8>, Vec<u8>) {
    let (pts, labs, _) = scan_with_rings(scene, cfg, k);
    (pts, labs)
}

/// [`scan`], and the beam (laser ring, 0 the highest) of every point.
pub(super) fn scan_with_rings(
    scene: &Scene,
    cfg: &SimConfig,
    k: usize,
) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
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
    let mut rings = Vec::with_capacity(BEAMS * AZIMUTH_STEPS);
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
            rings.push(b as u8);
        }
    }
    (pts, labs, rings)
}

/// A standard normal sample (Box-Muller).
pub(super) fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
