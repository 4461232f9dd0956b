//! The simulated city's objects: shapes in their own frames, standing or moving along a street
//! or across one, and where a ray meets them.

use super::*;
use std::f64::consts::PI;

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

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
