//! Tests of the polar mode's parts.

use super::remap::round_rays;
use super::*;
use std::vec;

#[test]
fn rays_round_as_the_cast_does() {
    let mut cases = vec![
        0.0f32,
        0.49999997,
        0.5,
        1.5,
        2.5,
        8_388_607.5,
        8_388_608.0,
        3e9,
        1e30,
    ];
    cases.extend([f32::NAN, f32::INFINITY, -0.0, f32::MIN_POSITIVE]);
    let mut bits = 0u32;
    while bits < 0x7f80_0000 {
        cases.push(f32::from_bits(bits));
        bits += 4099;
    }
    for acc in cases {
        let want = (acc + 0.5) as i32 as f32;
        assert_eq!(
            round_rays(acc).to_bits(),
            want.to_bits(),
            "round_rays({acc:e})"
        );
    }
}

#[test]
fn every_grid_point_falls_into_a_kept_range_bin() {
    // The farthest points of the grid lie on its border: walk it in 1 mm steps (corners
    // included) for configurations with sectors of every width, and check that each point's
    // range bin is one its sector keeps, as the table and the scans rely on.
    let (xm, ym) = (-X_MIN_M as f32, Y_MAX_M as f32);
    for (azimuth_bins, range_bin_m) in
        [(1024, 0.1), (16, 1.0), (17, 0.5), (1000, 0.02), (4099, 0.3)]
    {
        let cfg = PolarConfig {
            azimuth_bins,
            range_bin_m,
        };
        cfg.check().unwrap();
        let rb = cfg.range_bins();
        let check = |x: f32, y: f32| {
            let r = sqrtf(x * x + y * y);
            let (a, j) = polar_bin(&cfg, rb, x, y, r);
            let reach = cfg.reach(a / SECTOR);
            assert!(
                j < reach,
                "{cfg:?}: ({x}, {y}) in range bin {j}, sector keeps {reach}"
            );
        };
        let steps = 100_100;
        for k in 0..=steps {
            let x = -xm + 2.0 * xm * k as f32 / steps as f32;
            let y = -ym + 2.0 * ym * k as f32 / steps as f32;
            for (px, py) in [(x, ym), (x, -ym), (xm, y), (-xm, y)] {
                check(px, py);
            }
        }
        let kept: usize = (0..cfg.sectors())
            .map(|s| SECTOR * (cfg.reach(s) + 1))
            .sum();
        assert_eq!(kept, cfg.bins());
        assert!(cfg.bins() <= cfg.full_bins());
    }
    // The default plane keeps 71 % of the full one.
    let cfg = PolarConfig::default();
    assert_eq!((cfg.bins(), cfg.full_bins()), (407_168, 575_488));
}

#[test]
fn a_scans_bin_values_are_those_of_a_plain_per_bin_count() {
    // Every kept bin's weight and lowest passing height after `add_scan`, against counting
    // for each bin the rays of its azimuth that end in a farther range bin. 1000 azimuth
    // bins leave a last sector of 8: its other lanes must not disturb the real ones.
    use std::vec::Vec;
    for (azimuth_bins, range_bin_m, offset) in [(1024, 0.1, 0.0), (1000, 0.3, 1.73)] {
        let cfg = PolarConfig {
            azimuth_bins,
            range_bin_m,
        };
        let mut grid = PolarGrid::new(
            vec![0.0f32; PolarGrid::<&mut [f32]>::required_len(cfg).unwrap()],
            cfg,
        )
        .unwrap();
        // Rings of points at every azimuth, near and far (past the grid too), and a few
        // that are not rays (at the sensor, not finite).
        let mut records: Vec<[f32; 4]> = Vec::new();
        for k in 0..3000 {
            let theta = k as f32 * 0.0021;
            let r = [2.3f32, 7.9, 19.4, 41.0, 75.0][k % 5] + (k % 7) as f32 * 0.11;
            let z = [-1.7f32, -0.4, 0.0, 0.9, 3.2][k % 3 + (k % 4) / 2];
            records.push([r * theta.cos(), r * theta.sin(), z, 0.5]);
        }
        records.push([0.0, 0.0, 1.0, 0.5]);
        records.push([f32::NAN, 1.0, 1.0, 0.5]);
        let bytes: Vec<u8> = records
            .iter()
            .flatten()
            .flat_map(|v| v.to_ne_bytes())
            .collect();
        let points = StridedPoints::from_kitti_bytes(&bytes).unwrap();
        grid.add_scan(&points, offset);
        let range_bins = cfg.range_bins();
        // Per azimuth bin: each ray's range bin and slope.
        let mut rays: Vec<Vec<(usize, f32)>> = vec![Vec::new(); azimuth_bins as usize];
        for p in &records {
            let r = sqrtf(p[0] * p[0] + p[1] * p[1]);
            if p.iter().all(|v| v.is_finite()) && r > 0.0 {
                let (a, j) = polar_bin(&cfg, range_bins, p[0], p[1], r);
                rays[a].push((j, p[2] / r));
            }
        }
        let Parts { bins, tables } = grid.parts();
        let mut start = 0;
        let mut checked = 0;
        for s in 0..cfg.sectors() {
            let reach = cfg.reach(s);
            for lane in 0..cfg.sector_width(s) {
                let a = s * SECTOR + lane;
                for j in 0..reach {
                    let passing: Vec<f32> = rays[a]
                        .iter()
                        .filter(|&&(end, _)| end > j)
                        .map(|&(_, slope)| slope)
                        .collect();
                    let steepest = passing.iter().copied().fold(f32::INFINITY, f32::min);
                    let weight =
                        passing.len() as f32 * tables.azimuth_factor[a] * tables.range_factor[j];
                    let r_in = j as f32 * range_bin_m;
                    let r = if steepest < 0.0 {
                        r_in + range_bin_m
                    } else {
                        r_in
                    };
                    let i = start + j * SECTOR + lane;
                    assert_eq!(
                        bins[2 * i].to_bits(),
                        weight.to_bits(),
                        "weight, bin ({a}, {j})"
                    );
                    if passing.is_empty() {
                        assert!(!bins[2 * i + 1].is_finite(), "height, bin ({a}, {j})");
                    } else {
                        let h = offset + steepest * r;
                        assert_eq!(bins[2 * i + 1].to_bits(), h.to_bits(), "height ({a}, {j})");
                        checked += 1;
                    }
                }
            }
            start += SECTOR * (reach + 1);
        }
        assert!(checked > 1000, "{checked} bins with rays");
    }
}

#[test]
fn the_blocked_remap_equals_a_plain_per_cell_remap() {
    // A coarse configuration keeps the table small; the bin values are made up, with heights
    // below every real one where a wrong padding would pick them up. As after a scan's
    // suffix pass, a bin without a passing ray (weight 0) has no height (+inf, or NaN at
    // range 0), and every other bin a finite one.
    let cfg = PolarConfig {
        azimuth_bins: 64,
        range_bin_m: 1.0,
    };
    let lut = PolarLut::build(
        vec![0u32; PolarLut::<&[u32]>::required_len(cfg).unwrap()],
        cfg,
    )
    .unwrap();
    let bins = cfg.bins();
    // The plane's pairs: bin k's weight at 2k, its height at 2k + 1.
    let mut values = vec![0.0f32; 2 * bins];
    for k in 0..bins {
        let h = (k * 7919 % 1000) as f32 / 100.0 - 5.0;
        values[2 * k] = (k % 13) as f32 * 0.37;
        values[2 * k + 1] = match (k % 13, k % 5) {
            (0, 0) => f32::NAN,
            (0, _) => f32::INFINITY,
            (_, 1) => -1000.0 - k as f32,
            _ => h,
        };
    }
    // Bin 0 (the padding of cells without entries) lowest of all.
    values[1] = -1e6;
    let mut obs = vec![0.0f32; CELLS];
    let mut minh = vec![0.0f32; CELLS];
    remap_cells(&lut, &values, 0, &mut obs, &mut minh);
    // The reference: every cell's entries as sampled, in order, one cell at a time.
    let mut scratch = CellScratch::new(&cfg);
    let mut padded = 0;
    for cell in 0..CELLS {
        let n = scratch.sample(&cfg, cell);
        let inv = 1.0 / scratch.samples as f64;
        let (mut acc, mut low) = (0.0f32, f32::NAN);
        for (&bin, &sum) in scratch.bins.iter().zip(scratch.sums.iter()).take(n) {
            let w = ((f64::from(sum) * inv * WEIGHT_SCALE + 0.5) as u32).min(WEIGHT_MASK);
            let i = bin as usize;
            acc += w as f32 * values[2 * i];
            low = low.min(values[2 * i + 1]);
        }
        let rays = (acc + 0.5) as i32 as f32;
        let h = if acc >= 0.5 { low } else { f32::NAN };
        assert_eq!(
            obs[cell].to_bits(),
            rays.to_bits(),
            "observability of cell {cell}"
        );
        assert_eq!(
            minh[cell].to_bits(),
            h.to_bits(),
            "min observed height of cell {cell}"
        );
        padded += n;
    }
    assert_eq!(lut.entries(), padded);
    // Blocks do pad: more slots than entries.
    assert!(lut.storage_len() - HEADER_LEN > padded);
}

#[test]
fn the_remaps_work_counts_every_slot_and_cell_once() {
    let cfg = PolarConfig {
        azimuth_bins: 1024,
        range_bin_m: 0.5,
    };
    let len = PolarLut::<&[u32]>::required_len(cfg).unwrap();
    let lut = PolarLut::build(vec![0u32; len], cfg).unwrap();
    assert_eq!(lut.work_before(0), 0);
    let slots = (lut.storage_len() - HEADER_LEN) as u64;
    let all = slots + (GROUPS * GROUP_CELLS) as u64;
    assert_eq!(lut.work_before(GROUPS), all);
    assert_eq!(lut.work_before(GROUPS + 7), all);
    for g in 0..GROUPS {
        // Each group's share: its cells and at least one slot of 8 entries per block.
        let own = lut.work_before(g + 1) - lut.work_before(g);
        assert!(
            own >= (GROUP_CELLS + GROUP_CELLS) as u64,
            "group {g}: {own}"
        );
    }
}

#[test]
fn the_table_pads_little_and_a_group_sampled_again_gives_the_same_slots() {
    // Groups whose entries do not fit the builder's cache are sampled again cell by cell;
    // no cache at all takes that path for every group, which the default configuration
    // takes for none of its groups.
    let cfg = PolarConfig {
        azimuth_bins: 1024,
        range_bin_m: 0.5,
    };
    let len = PolarLut::<&[u32]>::required_len(cfg).unwrap();
    let cached = PolarLut::build(vec![0u32; len], cfg).unwrap();
    let sampled = PolarLut::build_caching(vec![0u32; len], cfg, 0).unwrap();
    assert!(cached.entries() > 0);
    assert_eq!(cached.entries(), sampled.entries());
    // Blocks of cells with equal entry counts pad little (this configuration: 1.04 slots
    // per entry; blocks of 8 consecutive cells padded 1.32 in the default one).
    let slots = cached.storage_len() - HEADER_LEN;
    assert!(slots * 100 < cached.entries() * 105, "{slots} slots");
    assert!(cached.into_inner() == sampled.into_inner());
}

#[test]
fn std_and_libm_square_roots_give_the_same_bits() {
    // The `std` feature swaps libm's sqrtf for std's: both must be correctly rounded. Every
    // 97th f32 bit pattern of the non-negative finite range, and the edges.
    let mut bits = 0u32;
    while bits < 0x7f80_0000 {
        let x = f32::from_bits(bits);
        assert_eq!(x.sqrt().to_bits(), libm::sqrtf(x).to_bits(), "sqrt({x:e})");
        bits += 97;
    }
    for x in [0.0f32, -0.0, f32::MIN_POSITIVE, f32::MAX, 1.0, 2.0, 1e-45] {
        assert_eq!(x.sqrt().to_bits(), libm::sqrtf(x).to_bits(), "sqrt({x:e})");
    }
}

#[test]
fn remap_bands_are_whole_groups_of_shrinking_work() {
    let cfg = PolarConfig::default();
    let len = PolarLut::<&[u32]>::required_len(cfg).unwrap();
    let lut = PolarLut::build(vec![0u32; len], cfg).unwrap();
    let groups = CELLS.div_ceil(GROUP_CELLS);
    let work = |a: usize, b: usize| lut.work_before(b) - lut.work_before(a);
    // No border between whole groups can balance closer than the heaviest group.
    let heaviest = (0..groups).map(|g| work(g, g + 1)).max().unwrap();
    for n in [1, 2, 3, 8, 16] {
        for first in [0, groups / 16, groups / 8, groups - 3] {
            let cells = CELLS - first * GROUP_CELLS;
            let mut sizes = [0usize; 16];
            let b = n;
            lut.remap_bands(first, cells, &mut sizes[..b]);
            assert_eq!(
                sizes[..b].iter().sum::<usize>(),
                cells,
                "{n} bands from {first}"
            );
            let mut at = first;
            let mut works = vec::Vec::new();
            for (k, &size) in sizes[..b].iter().enumerate() {
                // Whole groups, but for the band that reaches the grid's last one.
                let next = at + size.div_ceil(GROUP_CELLS);
                let whole = size % GROUP_CELLS == 0;
                assert!(whole || next == groups, "band {k} of {n} from {first}");
                works.push(work(at, next));
                at = next;
            }
            assert_eq!(at, groups);
            // Band k's share of the work, (n - k) / (1 + 2 + ... + n), written from its
            // definition: the work of the bands before and of band k, each to within the
            // heaviest group (the borders are whole groups), or two for the band's two ends.
            let total = work(first, groups) as f64;
            let sum: usize = (1..=n).sum();
            let mut before = 0.0;
            for (k, &w) in works.iter().enumerate() {
                let want = total * (n - k) as f64 / sum as f64;
                assert!(
                    (w as f64 - want).abs() <= 2.0 * (heaviest + 1) as f64,
                    "band {k} of {n} from {first}: {w} against {want} ({heaviest})"
                );
                before += want;
                let done = works[..=k].iter().sum::<u64>() as f64;
                assert!(
                    (done - before).abs() <= (heaviest + 1) as f64,
                    "bands 0..={k} of {n} from {first}: {done} against {before}"
                );
            }
        }
    }
    // Bands of equal cells (the split before) were far apart: the densest of eight, after
    // the first sixteenth, held 1.7x the work of the lightest.
    let (first, n) = (groups / 16, 8);
    let rest = groups - first;
    let mut at = first;
    let equal: vec::Vec<u64> = (0..n)
        .map(|k| {
            let next = at + rest / n + usize::from(k < rest % n);
            let w = work(at, next);
            at = next;
            w
        })
        .collect();
    let (lo, hi) = (equal.iter().min().unwrap(), equal.iter().max().unwrap());
    assert!(hi * 10 > lo * 15, "equal cells: {equal:?}");
}
