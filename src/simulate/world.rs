//! The simulated city's streets and ground: the street network drawn from the seed (a main
//! street, straight or curving, with side streets joining it at any angle), each street's
//! cross-section, and the ground of every place (road, lane markings, parking, raised sidewalks,
//! verges of terrain and other ground) on rolling terrain with embankments.

use super::*;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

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
        let (mut best, mut shared) = ((0, Zone::Beyond, 0.0, f64::INFINITY), 0);
        for (i, st) in self.streets.iter().enumerate() {
            if let Some((z, s, l)) = st.place(x, y) {
                shared += usize::from(z <= Zone::Sidewalk);
                if z < best.1 || (z == best.1 && l.abs() < best.3.abs()) {
                    best = (i, z, s, l);
                }
            }
        }
        (best.0, best.1, best.2, best.3, shared)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::scene::label;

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
}
