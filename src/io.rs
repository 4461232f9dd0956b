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

/// The host name as temporary-file names carry it: `[A-Za-z0-9-]` only, at most 64 bytes.
fn host_tag() -> String {
    let raw = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_default();
    let tag: String = raw
        .trim()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .take(64)
        .collect();
    if tag.is_empty() {
        "host".to_string()
    } else {
        tag
    }
}

/// Prefix of this process's temporary files: `.semgrid-<pid>@<host>.` (then random characters
/// and `.part`), so that a later run can tell a dead run's leftovers from a live one's.
fn temp_prefix() -> &'static str {
    static PREFIX: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    PREFIX.get_or_init(|| format!(".semgrid-{}@{}.", std::process::id(), host_tag()))
}

/// The process id and host a temporary file name of [`write_atomic`] names, if it is one.
fn temp_owner(name: &str) -> Option<(u32, &str)> {
    let rest = name.strip_prefix(".semgrid-")?.strip_suffix(".part")?;
    let (pid, rest) = rest.split_once('@')?;
    let (host, _random) = rest.rsplit_once('.')?;
    Some((pid.parse().ok()?, host))
}

/// Whether process `pid` runs on this machine (any process, ours or not).
fn process_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            return false;
        };
        // SAFETY: kill(2) with signal 0 only checks whether the process exists.
        let r = unsafe { libc::kill(pid, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
    }
    #[cfg(not(unix))]
    {
        // No way to tell here: never take another run's file for a dead one.
        let _ = pid;
        true
    }
}

/// Removes, under `root` (recursively), the temporary files of [`write_atomic`] left by runs
/// that were killed before they could rename them: those whose process, on this host, no longer
/// exists. Files of a live process (another `--shard` writing into the same folder), of another
/// host (a shared file system) or without an owner in their name are left alone. Returns the
/// paths removed.
pub fn remove_dead_temp_files(root: &Path) -> Result<Vec<PathBuf>> {
    let host = host_tag();
    let mut removed = Vec::new();
    let mut dirs = vec![root.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(e).with_context(|| format!("{}: cannot list", dir.display())),
        };
        for entry in entries {
            let entry = entry.with_context(|| format!("{}: cannot list", dir.display()))?;
            let path = entry.path();
            let kind = entry
                .file_type()
                .with_context(|| format!("{}: cannot stat", path.display()))?;
            if kind.is_dir() {
                dirs.push(path);
                continue;
            }
            let name = entry.file_name();
            let Some((pid, owner_host)) = name.to_str().and_then(temp_owner) else {
                continue;
            };
            if owner_host != host || pid == std::process::id() || process_alive(pid) {
                continue;
            }
            match std::fs::remove_file(&path) {
                Ok(()) => removed.push(path),
                // Renamed or removed by its owner in the meantime.
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    return Err(e).with_context(|| format!("{}: cannot remove", path.display()))
                }
            }
        }
    }
    removed.sort();
    Ok(removed)
}

/// Writes a file through a temporary file in the same directory, renamed into place once
/// complete: a crash or error leaves either the old file or none, never a partial one. The
/// temporary file's name carries this process's id and host
/// (`.semgrid-<pid>@<host>.XXXXXX.part`): [`remove_dead_temp_files`] clears those of a killed
/// run.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create directory", dir.display()))?;
    let mut builder = tempfile::Builder::new();
    builder.prefix(temp_prefix()).suffix(".part");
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_carry_their_owner() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.npy");
        let mut seen = None;
        write_atomic(&path, |w| {
            // The temporary file exists while the writer runs.
            let names: Vec<String> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().into_string().unwrap())
                .collect();
            seen = names.into_iter().find(|n| n.ends_with(".part"));
            w.write_all(b"x")?;
            Ok(())
        })
        .unwrap();
        let name = seen.expect("a .part file while writing");
        let (pid, host) = temp_owner(&name).expect("an owner in the name");
        assert_eq!((pid, host), (std::process::id(), host_tag().as_str()));
        assert_eq!(
            temp_owner(".semgrid-12@a.b-c.X1y2Z3.part"),
            Some((12, "a.b-c"))
        );
        assert_eq!(temp_owner(".semgrid-abc123.part"), None);
        assert_eq!(temp_owner("layers.npy"), None);
    }
}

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
