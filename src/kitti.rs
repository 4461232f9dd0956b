//! SemanticKITTI on disk: sequences, scan / label pairing, poses (left-camera frame) with the
//! calibration's `Tr` to get velodyne poses, and times. Every error names the file, the line
//! or scan, and what is wrong.

use anyhow::{bail, Context, Result};
use nalgebra::Matrix4;
use std::path::{Path, PathBuf};

/// One scan of a sequence.
#[derive(Clone, Debug)]
pub struct ScanFiles {
    /// Scan index (the file stem, e.g. 42 for `000042.bin`).
    pub index: usize,
    /// `velodyne/NNNNNN.bin`.
    pub velodyne: PathBuf,
    /// `labels/NNNNNN.label`, when present.
    pub labels: Option<PathBuf>,
}

/// A SemanticKITTI sequence directory.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// Sequence name (`00`, ...).
    pub name: String,
    /// `ROOT/sequences/NAME`.
    pub dir: PathBuf,
    /// Scans sorted by index.
    pub scans: Vec<ScanFiles>,
    /// Velodyne poses relative to the first scan's camera frame origin (`Tr^-1 P Tr`), one per
    /// scan, when `poses.txt` and `calib.txt` are present.
    pub poses: Option<Vec<Matrix4<f64>>>,
}

/// Parses 12 numbers of a 3 x 4 row-major matrix into a homogeneous 4 x 4.
fn mat34(values: &[f64]) -> Matrix4<f64> {
    Matrix4::new(
        values[0], values[1], values[2], values[3], values[4], values[5], values[6], values[7],
        values[8], values[9], values[10], values[11], 0.0, 0.0, 0.0, 1.0,
    )
}

fn numbers(text: &str, what: &str, line_no: usize) -> Result<Vec<f64>> {
    text.split_whitespace()
        .enumerate()
        .map(|(k, w)| {
            w.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| {
                    format!(
                        "{what}: line {line_no}: value {} '{w}' is not a finite number",
                        k + 1
                    )
                })
        })
        .collect()
}

/// Parses a KITTI `poses.txt`: one 3 x 4 row-major matrix per line (blank lines at the end
/// allowed). `what` names the file in errors.
pub fn parse_poses(text: &str, what: &str) -> Result<Vec<Matrix4<f64>>> {
    let mut poses = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v = numbers(line, what, i + 1)?;
        if v.len() != 12 {
            bail!(
                "{what}: line {}: {} values, expected 12 (a 3 x 4 matrix)",
                i + 1,
                v.len()
            );
        }
        poses.push(mat34(&v));
    }
    Ok(poses)
}

/// Parses the `Tr:` line (velodyne -> left camera, 3 x 4) of a KITTI `calib.txt`.
pub fn parse_calib_tr(text: &str, what: &str) -> Result<Matrix4<f64>> {
    for (i, line) in text.lines().enumerate() {
        if let Some(rest) = line.trim_start().strip_prefix("Tr:") {
            let v = numbers(rest, what, i + 1)?;
            if v.len() != 12 {
                bail!(
                    "{what}: line {}: Tr has {} values, expected 12",
                    i + 1,
                    v.len()
                );
            }
            return Ok(mat34(&v));
        }
    }
    bail!("{what}: no 'Tr:' line (the velodyne-to-camera calibration)")
}

/// Velodyne poses from camera poses: `V = Tr^-1 P Tr`.
pub fn velodyne_poses(
    camera: &[Matrix4<f64>],
    tr: &Matrix4<f64>,
    what: &str,
) -> Result<Vec<Matrix4<f64>>> {
    let inv = tr
        .try_inverse()
        .with_context(|| format!("{what}: Tr is not invertible"))?;
    Ok(camera.iter().map(|p| inv * p * tr).collect())
}

/// Decodes a `.label` file: one little-endian u32 per point. Fails, naming the file and both
/// counts, when the count differs from the scan's `points`.
pub fn parse_labels(bytes: &[u8], points: usize, what: &str) -> Result<Vec<u32>> {
    if !bytes.len().is_multiple_of(4) {
        bail!(
            "{what}: size {} bytes is not a multiple of 4 (one u32 per point)",
            bytes.len()
        );
    }
    let n = bytes.len() / 4;
    if n != points {
        bail!("{what}: {n} labels, but the scan has {points} points");
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Reads a scan's `.label` file for a scan of `points` points.
pub fn read_labels(path: &Path, points: usize) -> Result<Vec<u32>> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    parse_labels(&bytes, points, &path.display().to_string())
}

fn scan_index(path: &Path) -> Option<usize> {
    path.file_stem()?.to_str()?.parse().ok()
}

impl Sequence {
    /// Opens `root/sequences/name`: lists `velodyne/*.bin`, pairs `labels/*.label`, reads
    /// `poses.txt` and `calib.txt` when present (`need_poses` makes them required).
    pub fn open(root: &Path, name: &str, need_poses: bool) -> Result<Self> {
        let dir = root.join("sequences").join(name);
        let velo_dir = dir.join("velodyne");
        let entries = std::fs::read_dir(&velo_dir)
            .with_context(|| format!("{}: cannot list scans", velo_dir.display()))?;
        let mut scans = Vec::new();
        for e in entries {
            let path = e
                .with_context(|| format!("{}: cannot list scans", velo_dir.display()))?
                .path();
            if path.extension().and_then(|x| x.to_str()) != Some("bin") {
                continue;
            }
            let index = scan_index(&path)
                .with_context(|| format!("{}: scan file name is not a number", path.display()))?;
            let label = dir.join("labels").join(format!(
                "{}.label",
                path.file_stem().and_then(|s| s.to_str()).unwrap_or("")
            ));
            scans.push(ScanFiles {
                index,
                velodyne: path,
                labels: label.exists().then_some(label),
            });
        }
        scans.sort_by_key(|s| s.index);
        if scans.is_empty() {
            bail!("{}: no .bin scans", velo_dir.display());
        }
        let poses_path = dir.join("poses.txt");
        let calib_path = dir.join("calib.txt");
        let poses = if poses_path.exists() || need_poses {
            let what = poses_path.display().to_string();
            let text = std::fs::read_to_string(&poses_path)
                .with_context(|| format!("{what}: cannot read"))?;
            let cam = parse_poses(&text, &what)?;
            let last = scans.last().map_or(0, |s| s.index);
            if cam.len() <= last {
                bail!(
                    "{what}: {} poses, but scans go up to index {last} ({} needed)",
                    cam.len(),
                    last + 1
                );
            }
            let cwhat = calib_path.display().to_string();
            let ctext = std::fs::read_to_string(&calib_path)
                .with_context(|| format!("{cwhat}: cannot read"))?;
            let tr = parse_calib_tr(&ctext, &cwhat)?;
            Some(velodyne_poses(&cam, &tr, &cwhat)?)
        } else {
            None
        };
        Ok(Self {
            name: name.to_string(),
            dir,
            scans,
            poses,
        })
    }

    /// The sequences under `root/sequences`, sorted.
    pub fn list(root: &Path) -> Result<Vec<String>> {
        let dir = root.join("sequences");
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .with_context(|| {
                format!(
                    "{}: cannot list sequences (is this a SemanticKITTI root?)",
                    dir.display()
                )
            })?
            .filter_map(|e| e.ok())
            .filter(|e| e.path().join("velodyne").is_dir())
            .filter_map(|e| e.file_name().to_str().map(str::to_string))
            .collect();
        names.sort();
        Ok(names)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velodyne_pose_from_a_hand_computed_camera_pose() {
        // Tr maps velodyne to camera: x_cam = -y_velo, y_cam = -z_velo, z_cam = x_velo, and the
        // camera sits 0.3 m behind the velodyne along its z (forward) axis.
        let tr = parse_calib_tr(
            "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 -0.3\n",
            "calib",
        )
        .unwrap();
        // The camera moved 2 m forward (its +z) and turned 90 deg left (yaw about its -y axis).
        // Camera frame: x right, y down, z forward. A left turn maps forward (z) to left (-x).
        let p = parse_poses("0 0 -1 0 0 1 0 0 1 0 0 2\n", "poses").unwrap();
        let v = velodyne_poses(&p, &tr, "calib").unwrap()[0];
        // In the velodyne frame: rotation of +90 deg about z, and the sensor moved along x
        // (forward) by 2 m, plus the lever arm's effect: the camera origin is at velodyne
        // x = 0.3, so turning about the camera moves the velodyne by (-0.3, -0.3)... computed:
        // V = Tr^-1 P Tr; a velodyne point at the origin goes to Tr -> (0, 0, -0.3) in camera,
        // then P -> (0.3, 0, 2), then Tr^-1 -> velodyne (2.3, -0.3, 0).
        let expect = Matrix4::new(
            0.0, -1.0, 0.0, 2.3, 1.0, 0.0, 0.0, -0.3, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        );
        assert!((v - expect).abs().max() < 1e-12, "{v}");
    }

    #[test]
    fn parse_errors_name_file_line_and_problem() {
        let e =
            parse_poses("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n", "p.txt").unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.txt: line 2: 11 values, expected 12 (a 3 x 4 matrix)"
        );
        let e = parse_poses("1 0 0 0 0 1 0 x 0 0 1 0\n", "p.txt").unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.txt: line 1: value 8 'x' is not a finite number"
        );
        let e = parse_calib_tr("P0: 1 2 3\n", "c.txt").unwrap_err();
        assert!(e.to_string().contains("no 'Tr:' line"));
        let e = parse_labels(&[0u8; 12], 4, "l.label").unwrap_err();
        assert_eq!(
            e.to_string(),
            "l.label: 3 labels, but the scan has 4 points"
        );
        assert_eq!(
            parse_labels(&[1, 0, 0, 0, 2, 0, 1, 0], 2, "l").unwrap(),
            vec![1, 65538]
        );
    }
}
