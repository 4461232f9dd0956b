//! File input and output: KITTI `.bin` scans, `.npy` arrays, and atomic writes that never
//! leave a half-written file behind.

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::Path;

/// Reads a KITTI / SemanticKITTI `.bin` scan (packed little-endian f32 x, y, z, remission).
/// Fails, naming the file, when it cannot be read or its size is not a multiple of 16 bytes.
pub fn read_scan_bytes(path: &Path) -> Result<Vec<u8>> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    if !bytes.len().is_multiple_of(16) {
        bail!(
            "{}: size {} bytes is not a multiple of 16 (4 f32 per point): not a KITTI .bin scan",
            path.display(),
            bytes.len()
        );
    }
    if cfg!(target_endian = "big") {
        // Records are read in native order: swap the little-endian file once.
        let mut swapped = bytes;
        for w in swapped.chunks_exact_mut(4) {
            w.reverse();
        }
        return Ok(swapped);
    }
    Ok(bytes)
}

/// Writes a file through a temporary file in the same directory, renamed into place once
/// complete: a crash or error leaves either the old file or none, never a partial one.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create directory", dir.display()))?;
    let mut builder = tempfile::Builder::new();
    builder.prefix(".semgrid-").suffix(".part");
    #[cfg(unix)]
    {
        // Finished files get the usual rw-r--r--, not the temporary file's private 0600.
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o644));
    }
    let tmp = builder
        .tempfile_in(dir)
        .with_context(|| format!("{}: cannot write in this directory", dir.display()))?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, tmp);
    write(&mut w).with_context(|| format!("{}: write failed", path.display()))?;
    let tmp = w
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("{}: write failed", path.display()))?;
    tmp.as_file()
        .sync_data()
        .with_context(|| format!("{}: write failed", path.display()))?;
    tmp.persist(path)
        .with_context(|| format!("{}: cannot move into place", path.display()))?;
    Ok(())
}

/// Writes `data` as a C-order `.npy` array of `shape` (dtype from `T`: float32, uint8, ...),
/// atomically.
fn write_npy<T: npyz::AutoSerialize + Copy>(path: &Path, shape: &[u64], data: &[T]) -> Result<()> {
    debug_assert_eq!(shape.iter().product::<u64>() as usize, data.len());
    write_atomic(path, |w| {
        use npyz::WriterBuilder;
        let mut npy = npyz::WriteOptions::new()
            .default_dtype()
            .shape(shape)
            .writer(w)
            .begin_nd()?;
        npy.extend(data.iter().copied())?;
        npy.finish()?;
        Ok(())
    })
}

/// Writes `data` as a C-order float32 `.npy` array of `shape`, atomically.
pub fn write_npy_f32(path: &Path, shape: &[u64], data: &[f32]) -> Result<()> {
    write_npy(path, shape, data)
}

/// Writes `data` as a C-order uint8 `.npy` array of `shape`, atomically.
pub fn write_npy_u8(path: &Path, shape: &[u64], data: &[u8]) -> Result<()> {
    write_npy(path, shape, data)
}

/// Reads an `.npy` array of `T` and checks its shape; errors name the file and what is wrong.
fn read_npy<T: npyz::Deserialize>(path: &Path, shape: &[u64], what: &str) -> Result<Vec<T>> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let npy = npyz::NpyFile::new(&bytes[..])
        .with_context(|| format!("{}: not an .npy file", path.display()))?;
    if npy.shape() != shape {
        bail!(
            "{}: shape {:?}, expected {:?} ({what})",
            path.display(),
            npy.shape(),
            shape
        );
    }
    if npy.order() != npyz::Order::C {
        bail!(
            "{}: Fortran order; expected a C-order array",
            path.display()
        );
    }
    npy.into_vec::<T>()
        .with_context(|| format!("{}: wrong element type, expected {what}", path.display()))
}

/// Reads a uint8 semantic grid `.npy` of shape (501, 1001).
pub fn read_grid_u8(path: &Path) -> Result<Vec<u8>> {
    read_npy(
        path,
        &[gridcore::ROWS as u64, gridcore::COLS as u64],
        "uint8 (501, 1001) class ids",
    )
}

/// Reads a float32 layers `.npy` of shape (5, 501, 1001).
pub fn read_layers_f32(path: &Path) -> Result<Vec<f32>> {
    read_npy(
        path,
        &[
            gridcore::LAYER_COUNT as u64,
            gridcore::ROWS as u64,
            gridcore::COLS as u64,
        ],
        "float32 (5, 501, 1001) layers",
    )
}
