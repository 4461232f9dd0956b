//! An independent, deliberately simple reference for the five layers, written from the
//! definitions (not from gridcore): f64 throughout, one cell at a time.

use std::collections::HashMap;

pub const ROWS: i64 = 501;
pub const COLS: i64 = 1001;

/// Continuous grid coordinates `(u, v)`; the cell is `(floor(v), floor(u))`.
pub fn uv(x: f64, y: f64) -> (f64, f64) {
    ((x + 50.05) / 0.1, (25.05 - y) / 0.1)
}

pub fn cell(x: f32, y: f32) -> Option<(i64, i64)> {
    let (u, v) = uv(x as f64, y as f64);
    let (c, r) = (u.floor(), v.floor());
    (c >= 0.0 && c < COLS as f64 && r >= 0.0 && r < ROWS as f64).then_some((r as i64, c as i64))
}

#[derive(Clone, Debug, Default)]
pub struct SparseCell {
    pub n: usize,
    pub sum: f64,
    pub min_z: f64,
    pub max_z: f64,
}

/// Per-cell point statistics of the finite points.
pub fn sparse(points: &[[f32; 4]], offset: f32) -> HashMap<(i64, i64), SparseCell> {
    let mut m: HashMap<(i64, i64), SparseCell> = HashMap::new();
    for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
        if let Some(c) = cell(p[0], p[1]) {
            let z = offset as f64 + p[2] as f64;
            let e = m.entry(c).or_insert(SparseCell {
                n: 0,
                sum: 0.0,
                min_z: f64::INFINITY,
                max_z: f64::NEG_INFINITY,
            });
            e.n += 1;
            e.sum += p[3] as f64;
            e.min_z = e.min_z.min(z);
            e.max_z = e.max_z.max(z);
        }
    }
    m
}

/// Transmissions of one cell, counted two ways: `strict` counts rays that cross it with a
/// parameter length > EPS, `loose` those with length > -EPS (touching it within EPS); an exact
/// implementation must lie between. Heights likewise: the minimum over each set.
#[derive(Clone, Debug)]
pub struct DenseCell {
    pub strict: u32,
    pub loose: u32,
    pub min_h_strict: f64,
    pub min_h_loose: f64,
}

/// Parameter tolerance of "crosses with positive length" [cell units of t * |d|].
const EPS: f64 = 1e-9;

/// Clips the segment `o + t d`, t in [0, 1], to the unit square of cell `(r, c)`; returns the
/// parameter interval (possibly empty: t0 > t1).
fn clip(o: (f64, f64), d: (f64, f64), r: i64, c: i64) -> (f64, f64) {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, dp, lo, hi) in [
        (o.0, d.0, c as f64, (c + 1) as f64),
        (o.1, d.1, r as f64, (r + 1) as f64),
    ] {
        if dp == 0.0 {
            if p < lo || p > hi {
                return (1.0, 0.0);
            }
        } else {
            let (a, b) = ((lo - p) / dp, (hi - p) / dp);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    (t0, t1)
}

/// Dense layers of the finite points' rays.
pub fn dense(points: &[[f32; 4]], offset: f32) -> HashMap<(i64, i64), DenseCell> {
    let mut m: HashMap<(i64, i64), DenseCell> = HashMap::new();
    let o = uv(0.0, 0.0);
    for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
        let e = uv(p[0] as f64, p[1] as f64);
        let d = (e.0 - o.0, e.1 - o.1);
        // The segment's length in grid units; d_len scales the parameter tolerance.
        let d_len = (d.0 * d.0 + d.1 * d.1).sqrt();
        if d_len == 0.0 {
            continue;
        }
        let own = cell(p[0], p[1]);
        let z = p[2] as f64;
        let (c_lo, c_hi) = (o.0.min(e.0).floor() as i64, o.0.max(e.0).floor() as i64);
        for c in c_lo.max(0)..=c_hi.min(COLS - 1) {
            // Rows the segment can meet within this column, one cell of slack each side.
            let t_a = if d.0 == 0.0 {
                0.0
            } else {
                ((c as f64 - o.0) / d.0).clamp(0.0, 1.0)
            };
            let t_b = if d.0 == 0.0 {
                1.0
            } else {
                (((c + 1) as f64 - o.0) / d.0).clamp(0.0, 1.0)
            };
            let (va, vb) = (o.1 + t_a * d.1, o.1 + t_b * d.1);
            let (r_lo, r_hi) = (va.min(vb).floor() as i64 - 1, va.max(vb).floor() as i64 + 1);
            for r in r_lo.max(0)..=r_hi.min(ROWS - 1) {
                if own == Some((r, c)) {
                    continue;
                }
                let (t0, t1) = clip(o, d, r, c);
                let len = (t1 - t0) * d_len;
                if len <= -EPS {
                    continue;
                }
                let h = offset as f64 + z * if z < 0.0 { t1 } else { t0 };
                let entry = m.entry((r, c)).or_insert(DenseCell {
                    strict: 0,
                    loose: 0,
                    min_h_strict: f64::INFINITY,
                    min_h_loose: f64::INFINITY,
                });
                entry.loose += 1;
                entry.min_h_loose = entry.min_h_loose.min(h);
                if len > EPS {
                    entry.strict += 1;
                    entry.min_h_strict = entry.min_h_strict.min(h);
                }
            }
        }
    }
    m
}
