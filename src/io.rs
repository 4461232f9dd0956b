//! File input and output: KITTI `.bin` scans, `.npy` and compressed `.npz` arrays, and atomic
//! writes that never leave a half-written file behind.
//!
//! An `.npz` written here is what `numpy.savez_compressed(path, array)` writes: a zip archive
//! holding one deflated `arr_0.npy`, so `np.load(path)["arr_0"]` reads it. Every reader here
//! takes either format, chosen by the file's extension.

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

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

/// The name of the one array in the `.npz` files written here (NumPy's name for a positional
/// array of `savez_compressed`).
pub const NPZ_ARRAY: &str = "arr_0.npy";

/// Array file formats: plain `.npy`, or `.npz` (zip, deflate level 1): about 4x smaller for
/// layers (mostly NaN) and 6-12x for ground truth (mostly 255).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArrayFormat {
    /// `.npy`.
    Npy,
    /// `.npz` holding one array.
    Npz,
}

impl ArrayFormat {
    /// The file extension, without the dot.
    pub fn ext(self) -> &'static str {
        match self {
            Self::Npy => "npy",
            Self::Npz => "npz",
        }
    }

    /// The format of `path` by its extension, if it is one of the two.
    pub fn of(path: &Path) -> Option<Self> {
        match path.extension()?.to_str()? {
            "npy" => Some(Self::Npy),
            "npz" => Some(Self::Npz),
            _ => None,
        }
    }
}

/// The array file under `dir` for `rel` whatever its extension: `rel` with `.npy` if that
/// exists, else with `.npz`, else `None`.
pub fn find_array(dir: &Path, rel: &Path) -> Option<PathBuf> {
    [ArrayFormat::Npy, ArrayFormat::Npz]
        .into_iter()
        .map(|f| dir.join(rel).with_extension(f.ext()))
        .find(|p| p.is_file())
}

/// `data` as the bytes of a C-order `.npy` array of `shape` (dtype from `T`).
fn npy_bytes<T: npyz::AutoSerialize + Copy>(shape: &[u64], data: &[T]) -> Result<Vec<u8>> {
    use npyz::WriterBuilder;
    let mut bytes = Vec::with_capacity(std::mem::size_of_val(data) + 128);
    let mut npy = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(&mut bytes)
        .begin_nd()?;
    npy.extend(data.iter().copied())?;
    npy.finish()?;
    Ok(bytes)
}

/// Writes `data` as a C-order array of `shape` (dtype from `T`: float32, uint8, ...),
/// atomically; `.npz` (compressed) when `path` ends in `.npz`, else `.npy`.
fn write_npy<T: npyz::AutoSerialize + Copy>(path: &Path, shape: &[u64], data: &[T]) -> Result<()> {
    debug_assert_eq!(shape.iter().product::<u64>() as usize, data.len());
    let npy = npy_bytes(shape, data)?;
    let bytes = match ArrayFormat::of(path) {
        Some(ArrayFormat::Npz) => {
            let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
            let options = zip::write::SimpleFileOptions::default()
                .compression_method(zip::CompressionMethod::Deflated)
                .compression_level(Some(1));
            zip.start_file(NPZ_ARRAY, options)?;
            zip.write_all(&npy)?;
            zip.finish()?.into_inner()
        }
        _ => npy,
    };
    write_atomic(path, |w| Ok(w.write_all(&bytes)?))
}

/// The `.npy` bytes of `path`: the file itself, or the one array inside an `.npz`.
fn read_array_bytes(path: &Path) -> Result<Vec<u8>> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    if ArrayFormat::of(path) != Some(ArrayFormat::Npz) {
        return Ok(bytes);
    }
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .with_context(|| format!("{}: not an .npz (zip) file", path.display()))?;
    let names: Vec<String> = zip
        .file_names()
        .map(|n| n.map(|n| n.into_owned()))
        .collect::<Result<_, _>>()
        .with_context(|| format!("{}: unreadable .npz entry names", path.display()))?;
    if names.len() != 1 || !names[0].ends_with(".npy") {
        bail!(
            "{}: an .npz with exactly one array expected, found entries {names:?}",
            path.display()
        );
    }
    let mut entry = zip
        .by_index(0)
        .with_context(|| format!("{}: cannot read {}", path.display(), names[0]))?;
    let mut npy = Vec::with_capacity(usize::try_from(entry.size()).unwrap_or(0));
    std::io::Read::read_to_end(&mut entry, &mut npy)
        .with_context(|| format!("{}: cannot decompress {}", path.display(), names[0]))?;
    Ok(npy)
}

/// Writes `data` as a C-order float32 array of `shape`, atomically (`.npy` or `.npz` by the
/// extension of `path`).
pub fn write_npy_f32(path: &Path, shape: &[u64], data: &[f32]) -> Result<()> {
    write_npy(path, shape, data)
}

/// Writes `data` as a C-order uint8 array of `shape`, atomically (`.npy` or `.npz` by the
/// extension of `path`).
pub fn write_npy_u8(path: &Path, shape: &[u64], data: &[u8]) -> Result<()> {
    write_npy(path, shape, data)
}

/// Reads an `.npy` (or single-array `.npz`) array of `T` and checks its shape; errors name
/// the file and what is wrong.
fn read_npy<T: npyz::Deserialize>(path: &Path, shape: &[u64], what: &str) -> Result<Vec<T>> {
    let bytes = read_array_bytes(path)?;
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

/// Reads a uint8 semantic grid of shape (501, 1001) (`.npy` or `.npz`).
pub fn read_grid_u8(path: &Path) -> Result<Vec<u8>> {
    read_npy(
        path,
        &[gridcore::ROWS as u64, gridcore::COLS as u64],
        "uint8 (501, 1001) class ids",
    )
}

/// Reads a float32 layers array of shape (5, 501, 1001) (`.npy` or `.npz`).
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
