//! The simulated street: its layout drawn from the seed, and the objects on it, each a shape with
//! a label and an instance id, moving or not.

use super::*;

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
    pub(super) fn kerb_y(&self) -> f64 {
        self.road_half_width + self.parking_width
    }

    /// Where the sidewalk ends.
    pub(super) fn sidewalk_outer_y(&self) -> f64 {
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
    pub(super) fn cross_distance(&self, x: f64) -> f64 {
        self.cross_streets[..self.cross_street_count]
            .iter()
            .map(|c| (x - c).abs())
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether world x `[x0, x1]` overlaps a cross street with its sidewalks (where no
    /// building, fence, parked car or tree stands).
    pub(super) fn crosses_street(&self, x0: f64, x1: f64) -> bool {
        let half = self.cross_half_width + self.sidewalk_width;
        self.cross_streets[..self.cross_street_count]
            .iter()
            .any(|c| x1 > c - half && x0 < c + half)
    }
}

#[derive(Clone, Copy, Debug)]
pub(super) enum Shape {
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
pub(super) struct Object {
    pub(super) shape: Shape,
    pub(super) label: u16,
    pub(super) instance: u16,
    pub(super) intensity: f64,
    /// Velocity along world x [m/s].
    pub(super) vx: f64,
}

impl Object {
    /// Bounding circle in the xy plane at time `t`.
    pub(super) fn bounds(&self, t: f64) -> ([f64; 2], f64) {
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
    pub(super) fn hit(&self, o: &[f64; 3], d: &[f64; 3], t: f64) -> Option<f64> {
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
pub(super) struct Ground {
    /// SemanticKITTI raw label.
    pub(super) label: u16,
    /// Surface height \[m\] above the road.
    pub(super) height: f64,
    /// Remission.
    pub(super) intensity: f64,
}

impl Layout {
    /// The ground at world `(x, y)`.
    pub(super) fn ground_at(&self, x: f64, y: f64) -> Ground {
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
pub(super) struct Scene {
    pub(super) layout: Layout,
    pub(super) objects: Vec<Object>,
}

/// Builds a scene's objects: one method per kind of thing along the street, all drawing from
/// one random stream so that a seed gives one scene.
pub(super) struct SceneBuilder {
    pub(super) layout: Layout,
    pub(super) rng: ChaCha8Rng,
    pub(super) objects: Vec<Object>,
    pub(super) next_instance: u16,
    pub(super) x_from: f64,
    pub(super) x_to: f64,
}

impl SceneBuilder {
    pub(super) fn instance(&mut self) -> u16 {
        let i = self.next_instance;
        self.next_instance = self.next_instance.wrapping_add(1).max(1);
        i
    }

    /// A static object without an instance (stuff classes).
    pub(super) fn stuff(&mut self, shape: Shape, label: u16, intensity: f64) {
        self.objects.push(Object {
            shape,
            label,
            instance: 0,
            intensity,
            vx: 0.0,
        });
    }

    /// A thing with its own instance id, moving along x at `vx` [m/s].
    pub(super) fn thing(&mut self, shape: Shape, label: u16, intensity: f64, vx: f64) {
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
    pub(super) fn buildings(&mut self, side: f64) {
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
    pub(super) fn poles(&mut self, side: f64) {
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
    pub(super) fn trees(&mut self, side: f64) {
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
    pub(super) fn parked_vehicles(&mut self, side: f64) {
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
    pub(super) fn people(&mut self, side: f64) {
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
    pub(super) fn cyclists(&mut self, side: f64) {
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
    pub(super) fn moving_cars(&mut self, side: f64) {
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
    pub(super) fn generate(seed: u64, x_from: f64, x_to: f64) -> Self {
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
