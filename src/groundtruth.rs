//! Sparse and dense semantic ground truth of SemanticKITTI scans.
//!
//! Sparse: the scan's own labelled points, encoded per cell. Dense: every scan of the sequence
//! whose sensor position lies within `2 r` of the current one contributes its static points
//! (neither moving nor unlabeled), moved into the current scan's frame while they are counted;
//! then the cells holding any moving point of the current scan take the encoding of those
//! moving points.

use crate::kitti::{read_labels, ScanFiles, Sequence};
use anyhow::{anyhow, Context, Result};
use gridcore::nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use gridcore::{ClassCounts, LabelMap, Select, StridedPoints, CELLS};
use std::collections::HashMap;
use std::sync::Arc;

/// A scan and its labels, in memory.
pub struct LabelledScan {
    /// KITTI `.bin` bytes (native order).
    pub bytes: Vec<u8>,
    /// One SemanticKITTI label word per point.
    pub labels: Vec<u32>,
}

impl LabelledScan {
    /// Reads a scan and its labels; fails when the scan has no label file or the counts differ.
    pub fn read(files: &ScanFiles) -> Result<Self> {
        let bytes = crate::io::read_scan_bytes(&files.velodyne)?;
        let points = bytes.len() / 16;
        let label_path = files.labels.as_ref().with_context(|| {
            format!(
                "{}: no label file beside this scan",
                files.velodyne.display()
            )
        })?;
        let labels = read_labels(label_path, points)?;
        Ok(Self { bytes, labels })
    }

    /// The points, read in place.
    pub fn points(&self) -> StridedPoints<'_> {
        StridedPoints::from_kitti_bytes(&self.bytes)
            .expect("read_scan_bytes checked the length is a multiple of 16")
    }
}

/// The rigid transform of a 4 x 4 pose matrix (its rotation part made exactly orthonormal).
pub fn isometry(m: &Matrix4<f64>) -> Isometry3<f32> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rot = Rotation3::from_matrix(&r);
    let q = UnitQuaternion::from_rotation_matrix(&rot).cast::<f32>();
    Isometry3::from_parts(
        Translation3::new(m[(0, 3)] as f32, m[(1, 3)] as f32, m[(2, 3)] as f32),
        q,
    )
}

/// Per-frame facts of a dense ground truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DenseStats {
    /// Scans whose static points were aggregated (the current one included).
    pub aggregated: usize,
    /// Labelled cells of the result.
    pub labelled: usize,
    /// Cells taken by the current scan's moving points.
    pub moving_cells: usize,
}

/// Builds ground-truth grids, reusing its 12 MB of class counts from frame to frame.
pub struct GtBuilder {
    counts: ClassCounts<Box<[u16]>>,
    map: LabelMap,
    /// Maximum range `r` \[m\]: scans within `2 r` are aggregated.
    pub max_range: f64,
}

impl GtBuilder {
    /// A builder with the given label map and maximum range.
    pub fn new(map: LabelMap, max_range: f64) -> Result<Self> {
        if !(max_range.is_finite() && max_range > 0.0) {
            return Err(anyhow!(
                "maximum range must be a positive number of metres, got {max_range}"
            ));
        }
        let counts = ClassCounts::new_boxed().context("class counts")?;
        Ok(Self {
            counts,
            map,
            max_range,
        })
    }

    /// The sparse ground truth of one scan into `out` (`CELLS` values); returns labelled cells.
    pub fn sparse(&mut self, scan: &LabelledScan, out: &mut [u8]) -> Result<usize> {
        self.counts.clear();
        self.counts
            .add_points(&scan.points(), &scan.labels, &self.map, None, Select::All)?;
        Ok(self.counts.encode(out)?)
    }

    /// Positions (in `seq.scans`) of the scans within `2 r` of scan position `t`.
    pub fn neighbours(&self, seq: &Sequence, t: usize) -> Result<Vec<usize>> {
        let poses = seq.poses.as_ref().with_context(|| {
            format!(
                "{}: dense ground truth needs poses.txt and calib.txt",
                seq.dir.display()
            )
        })?;
        let pos = |k: usize| -> Option<[f64; 3]> {
            let m = poses.get(seq.scans.get(k)?.index)?;
            Some([m[(0, 3)], m[(1, 3)], m[(2, 3)]])
        };
        let here = pos(t)
            .with_context(|| format!("{}: no pose for scan position {t}", seq.dir.display()))?;
        let reach = 2.0 * self.max_range;
        Ok((0..seq.scans.len())
            .filter(|&k| {
                pos(k).is_some_and(|p| {
                    let d = [p[0] - here[0], p[1] - here[1], p[2] - here[2]];
                    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() <= reach
                })
            })
            .collect())
    }

    /// The dense ground truth of scan position `t` of `seq` into `out` (`CELLS` values), loading
    /// scans through `cache`.
    pub fn dense(
        &mut self,
        seq: &Sequence,
        t: usize,
        cache: &mut ScanCache,
        out: &mut [u8],
    ) -> Result<DenseStats> {
        let near = self.neighbours(seq, t)?;
        let poses = seq.poses.as_ref().context("poses")?;
        let pose = |k: usize| poses[seq.scans[k].index];
        let to_here = pose(t).try_inverse().with_context(|| {
            format!(
                "{}: pose of scan {} is singular",
                seq.dir.display(),
                seq.scans[t].index
            )
        })?;
        cache.keep_only(&near);
        self.counts.clear();
        for &k in &near {
            let scan = cache.get(seq, k)?;
            let iso = isometry(&(to_here * pose(k)));
            self.counts.add_points(
                &scan.points(),
                &scan.labels,
                &self.map,
                Some(&iso),
                Select::Static,
            )?;
        }
        self.counts.encode(out)?;
        let current = cache.get(seq, t)?;
        self.counts.clear();
        self.counts.add_points(
            &current.points(),
            &current.labels,
            &self.map,
            None,
            Select::Moving,
        )?;
        let moving_cells = self.counts.encode_over(out)?;
        let labelled = out
            .iter()
            .take(CELLS)
            .filter(|&&c| c != gridcore::UNLABELED)
            .count();
        Ok(DenseStats {
            aggregated: near.len(),
            labelled,
            moving_cells,
        })
    }
}

/// Labelled scans of one sequence kept in memory while a window of frames needs them.
#[derive(Default)]
pub struct ScanCache {
    scans: HashMap<usize, Arc<LabelledScan>>,
    /// Scans read from disk so far.
    pub loads: usize,
}

impl ScanCache {
    /// Scan position `k` of `seq`, read on first use.
    pub fn get(&mut self, seq: &Sequence, k: usize) -> Result<Arc<LabelledScan>> {
        if let Some(s) = self.scans.get(&k) {
            return Ok(s.clone());
        }
        let files = seq
            .scans
            .get(k)
            .with_context(|| format!("{}: no scan at position {k}", seq.dir.display()))?;
        let s = Arc::new(LabelledScan::read(files)?);
        self.loads += 1;
        self.scans.insert(k, s.clone());
        Ok(s)
    }

    /// Drops every scan not in `keep`.
    pub fn keep_only(&mut self, keep: &[usize]) {
        self.scans.retain(|k, _| keep.binary_search(k).is_ok());
    }
}
