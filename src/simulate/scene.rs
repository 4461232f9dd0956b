//! The simulated city's scene: what stands and moves along its streets (world.rs), each object a
//! shape of objects.rs with a label and an instance id, placed by one builder from one random
//! stream per seed.

use super::*;
use std::f64::consts::FRAC_PI_2;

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

/// The procedural city around one drive.
pub(super) struct Scene {
    pub(super) world: World,
    pub(super) objects: Vec<Object>,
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
        let (from, to) = (st.s_from, st.s_to);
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
        let (from, to) = (st.s_from, st.s_to);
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
        let (from, to) = (st.s_from, st.s_to);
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
        let (from, to) = (st.s_from, st.s_to);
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
        let (from, to) = (st.s_from, st.s_to);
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
        let (from, to) = (st.s_from, st.s_to);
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
        let (from, to) = (st.s_from, st.s_to);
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
        let (from, to) = (st.s_from, st.s_to);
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
