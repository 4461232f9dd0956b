//! The simulated HDL-64E: its beams, the ego car's path, and one scan of the city as KITTI
//! `.bin` points with SemanticKITTI labels.
//!
//! The sensor model: 64 lasers with their own elevation (the nominal table plus a fixed
//! per-laser error) and intensity gain, a range noise, rays that return nothing (more often
//! far away, at grazing incidence and on dark surfaces), mixed points between a foreground and
//! a background edge, remission falling with range and incidence, and the ego car's roof and
//! body, which shadow the lowest beams.

use super::*;

/// The HDL-64E model.
pub(super) const BEAMS: usize = 64;
pub(super) const AZIMUTH_STEPS: usize = 2083;
pub(super) const SENSOR_HEIGHT: f64 = 1.73;
pub(super) const MAX_RANGE: f64 = 120.0;
pub(super) const MIN_RANGE: f64 = 0.9;
pub(super) const RANGE_NOISE_M: f64 = 0.02;
/// Share of rays that return nothing wherever they hit.
pub(super) const DROPOUT: f64 = 0.002;
pub(super) const SCAN_PERIOD_S: f64 = 0.1;
/// Share of rays across a depth edge of more than 1 m that return a mixed point.
const MIXED_POINTS: f64 = 0.2;
/// The ego car's roof seen from the sensor: an ellipse (semi-axes along x and y \[m\]) this far
/// below it. It shadows the lowest beams: all of the lowest one and a falling share of the
/// next few.
const EGO_ROOF: ([f64; 2], f64) = ([0.93, 0.69], 0.32);

/// Ego pose at scan `k`: world position of the sensor and its orientation (heading of the
/// main street with a gentle lane-keeping wobble, pitch and roll of the ground under it).
pub(super) fn ego_pose(cfg: &SimConfig, world: &World, k: usize) -> ([f64; 3], Rotation3<f64>) {
    let t = k as f64 * SCAN_PERIOD_S;
    let main = world.main();
    let l = -main.road_half_width / 2.0 + 0.15 * (0.7 * t).sin();
    let (p, heading) = main.at(cfg.ego_speed * t, l);
    let yaw = heading + 0.01 * (0.7 * t).cos();
    // Slopes of the ground along and across the car, over its length and width.
    let h = |dx: f64, dy: f64| world.base_height(p[0] + dx, p[1] + dy);
    let (sn, cs) = yaw.sin_cos();
    let along = (h(2.0 * cs, 2.0 * sn) - h(-2.0 * cs, -2.0 * sn)) / 4.0;
    let across = (h(-sn, cs) - h(sn, -cs)) / 2.0;
    let rot = Rotation3::from_euler_angles(across.atan(), -along.atan(), yaw);
    ([p[0], p[1], h(0.0, 0.0) + SENSOR_HEIGHT], rot)
}

/// Beam elevations \[deg\] of the HDL-64E's nominal table: upper block +2.0 to -8.33, lower
/// -8.83 to -24.9.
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

/// Whether the ray from the sensor along `d` (sensor frame) meets the ego car's roof.
fn shadowed(d: &[f64; 3]) -> bool {
    let ([a, b], depth) = EGO_ROOF;
    if d[2] >= 0.0 {
        return false;
    }
    let t = depth / -d[2];
    (t * d[0] / a).powi(2) + (t * d[1] / b).powi(2) <= 1.0
}

/// Ray parameter of the ground hit of `o + s d`, its ground, and the cosine of the incidence.
fn ground_hit(world: &World, o: &[f64; 3], d: &[f64; 3]) -> Option<(f64, Ground, f64)> {
    let at = |s: f64| [o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]];
    // Sphere tracing on the smooth ground: the gap to it shrinks at most by |dz| + slope
    // per metre along the ray.
    let slope = world.max_slope();
    let rate = (-d[2]).max(0.0) + slope * (d[0] * d[0] + d[1] * d[1]).sqrt();
    if rate < 1e-6 {
        return None;
    }
    let mut s = 0.0;
    let mut converged = false;
    for _ in 0..64 {
        let p = at(s);
        let gap = p[2] - world.base_height(p[0], p[1]);
        if gap < 2e-3 {
            converged = true;
            break;
        }
        s += gap / rate;
        if s > MAX_RANGE {
            return None;
        }
    }
    if !converged {
        return None;
    }
    // Kerbs and verges on top: a few steps of the linearised surface.
    let mut g = world.ground_at(at(s)[0], at(s)[1]);
    for _ in 0..3 {
        let p = at(s);
        let grad = world.terrain.gradient(p[0], p[1]);
        let denom = grad[0] * d[0] + grad[1] * d[1] - d[2];
        if denom < 1e-3 {
            break;
        }
        s = (s + (p[2] - g.height) / denom).max(0.0);
        let p = at(s);
        g = world.ground_at(p[0], p[1]);
    }
    let p = at(s);
    let grad = world.terrain.gradient(p[0], p[1]);
    let n = [-grad[0], -grad[1], 1.0];
    let cos = -(n[0] * d[0] + n[1] * d[1] + n[2] * d[2]) / (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
    Some((s, g, cos))
}

/// [`scan`], and the beam (laser ring, 0 the highest) of every point.
pub(super) fn scan_with_rings(
    scene: &Scene,
    cfg: &SimConfig,
    k: usize,
) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
    let world = &scene.world;
    let time = k as f64 * SCAN_PERIOD_S;
    let (pos, rot) = ego_pose(cfg, world, k);
    let yaw = rot.euler_angles().2;
    let inv = rot.inverse();
    let mut rng =
        ChaCha8Rng::seed_from_u64(cfg.seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(k as u64 + 1)));
    // The sensor's lasers, fixed for a sequence (seeded from the scene seed): azimuth and
    // elevation errors and intensity gains.
    let mut lrng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(77));
    let nominal = elevations();
    let lasers: Vec<(f64, f64, f64)> = (0..BEAMS)
        .map(|b| {
            let az = lrng.random_range(-0.0015..0.0015);
            let el = (nominal[b] + lrng.random_range(-0.06..0.06)).to_radians();
            let gain = lrng.random_range(0.75..1.25);
            (az, el, gain)
        })
        .collect();

    // Cull objects per azimuth column through their bounding circles.
    let near: Vec<(usize, Pose, f64, f64)> = scene
        .objects
        .iter()
        .enumerate()
        .filter_map(|(i, o)| {
            let pose = o.pose(world, time);
            let r = o.radius();
            let (dx, dy) = (pose.c[0] - pos[0], pose.c[1] - pos[1]);
            let d = (dx * dx + dy * dy).sqrt();
            if d - r > MAX_RANGE {
                return None;
            }
            let half = if d <= r + 0.5 {
                std::f64::consts::PI
            } else {
                (r / d).asin() + 0.01
            };
            Some((i, pose, dy.atan2(dx), half))
        })
        .collect();

    let mut pts = Vec::with_capacity(BEAMS * AZIMUTH_STEPS * 16);
    let mut labs = Vec::with_capacity(BEAMS * AZIMUTH_STEPS * 4);
    let mut rings = Vec::with_capacity(BEAMS * AZIMUTH_STEPS);
    let mut candidates = Vec::new();
    let mut previous = [f64::NAN; BEAMS];
    for step in 0..AZIMUTH_STEPS {
        let az_local =
            std::f64::consts::PI - std::f64::consts::TAU * step as f64 / AZIMUTH_STEPS as f64;
        let az_world = az_local + yaw;
        candidates.clear();
        for (n, &(_, _, c, half)) in near.iter().enumerate() {
            let diff = (az_world - c + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            // The margin covers the tilt of the sensor (pitch and roll of a few degrees).
            if diff.abs() <= half + 0.05 {
                candidates.push(n);
            }
        }
        for (b, &(daz, el, gain)) in lasers.iter().enumerate() {
            let a = az_local + daz;
            let local_d = [el.cos() * a.cos(), el.cos() * a.sin(), el.sin()];
            if rng.random_bool(DROPOUT) || shadowed(&local_d) {
                continue;
            }
            let dw = rot * Vector3::new(local_d[0], local_d[1], local_d[2]);
            let d = [dw.x, dw.y, dw.z];
            let mut best = f64::INFINITY;
            let mut hit: Option<(u16, u16, f64, f64)> = None;
            for &n in &candidates {
                let (i, ref pose, _, _) = near[n];
                let o = &scene.objects[i];
                if let Some((s, normal)) = o.hit(pose, &pos, &d) {
                    if s < best {
                        best = s;
                        let cos = -(normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2]);
                        hit = Some((o.label, o.instance, o.intensity, cos.abs()));
                    }
                }
            }
            if let Some((s, g, cos)) = ground_hit(world, &pos, &d) {
                if s < best {
                    best = s;
                    hit = Some((g.label, 0, g.intensity, cos.abs()));
                }
            }
            let Some((lab, instance, reflectivity, cos)) = hit else {
                previous[b] = f64::NAN;
                continue;
            };
            if !(MIN_RANGE..MAX_RANGE).contains(&best) {
                previous[b] = f64::NAN;
                continue;
            }
            // No return: far away, at grazing incidence, on dark surfaces.
            let drop = 0.1 * (best / 90.0).powi(2)
                + 0.25 * (1.0 - cos / 0.15).max(0.0)
                + if reflectivity < 0.08 { 0.25 } else { 0.0 };
            if rng.random_bool(drop.min(0.9)) {
                continue;
            }
            let mut range = best + gaussian(&mut rng) * RANGE_NOISE_M;
            let before = previous[b];
            previous[b] = best;
            if (range - before).abs() > 1.0 && rng.random_bool(MIXED_POINTS) {
                range = before + rng.random_range(0.1..0.9) * (range - before);
            }
            let world_p = Vector3::new(
                pos[0] + range * d[0],
                pos[1] + range * d[1],
                pos[2] + range * d[2],
            );
            let local = inv * (world_p - Vector3::new(pos[0], pos[1], pos[2]));
            // Remission: reflectivity times the laser's gain, falling with the incidence and
            // beyond 15 m with range; a few points read 0.
            let falloff = 1.0 / (1.0 + ((best - 15.0).max(0.0) / 22.0).powi(2));
            let remission = if rng.random_bool(0.03) {
                0.0
            } else {
                (reflectivity * gain * falloff * (0.6 + 0.4 * cos) * 1.35
                    + gaussian(&mut rng) * 0.035)
                    .clamp(0.0, 0.99)
            };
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ego_roof_shadows_the_lowest_beams_only() {
        let cfg = SimConfig::default();
        let (_, _, rings) = generate_scan_with_rings(&cfg, 0);
        let mut per_ring = [0usize; BEAMS];
        for &r in &rings {
            per_ring[r as usize] += 1;
        }
        let typical = per_ring[40];
        assert!(
            per_ring[63] * 20 < typical,
            "lowest ring: {} points",
            per_ring[63]
        );
        assert!(
            per_ring[60] < typical * 3 / 4 && per_ring[60] > typical / 10,
            "{per_ring:?}"
        );
        assert!(per_ring[45] > typical * 9 / 10, "{per_ring:?}");
    }

    #[test]
    fn poses_tilt_with_the_ground_and_stay_rotations() {
        // Among a few seeds, some drive over slopes: their poses pitch or roll.
        let mut tilted = 0;
        for seed in 1..8 {
            let cfg = SimConfig {
                scans: 30,
                seed,
                ..Default::default()
            };
            let m = velodyne_pose(&cfg, 29);
            let r = m.fixed_view::<3, 3>(0, 0).into_owned();
            assert!((r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-9);
            assert!((r.determinant() - 1.0).abs() < 1e-9);
            // The z axis of scan 29 in scan 0's frame: off vertical where the slope changed.
            tilted += usize::from(r[(2, 2)] < (0.2f64.to_radians()).cos());
            // The car moved about 8 m/s * 2.9 s along the street.
            let d = m.fixed_view::<3, 1>(0, 3).norm();
            assert!((d - 23.2).abs() < 1.0, "seed {seed}: moved {d} m");
        }
        assert!(tilted >= 2, "{tilted} of 7 seeds tilt");
    }
}
