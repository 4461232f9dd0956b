//! Finding and starting ONNX Runtime.
//!
//! gridinfer loads ONNX Runtime's shared library at run time (ort's `load-dynamic`), once per
//! process, from the first of:
//! 1. [`SegmenterOptions::with_runtime_library`](crate::SegmenterOptions::with_runtime_library)
//!    of the first segmenter made;
//! 2. `ORT_DYLIB_PATH`.
//!
//! It never fetches anything by itself. With the non-default feature `fetch`, [`fetch`] puts
//! `libonnxruntime.so.1.31.1` from the PyPI wheel `onnxruntime==1.31.1` into a folder the
//! caller names ([`default_cache_dir`] is the one the `semgrid` CLI uses), with
//! `python3 -m pip download`: the CLI calls it on first use and says so. Offline: download the
//! wheel elsewhere (`pip download onnxruntime==1.31.1 --no-deps --only-binary=:all:`), take
//! `onnxruntime/capi/libonnxruntime.so.1.31.1` out of it (a wheel is a zip file) and point
//! `ORT_DYLIB_PATH` at it.
//!
//! The library's version is read before ort uses it: ort's API level 31 needs ONNX Runtime
//! 1.31 or newer, and an older library is an error naming both versions, not a panic.

use crate::Error;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The ONNX Runtime version this crate is built and tested against (ort 2.0.0-rc.15, API 31).
pub const ORT_VERSION: &str = "1.31.1";
/// The oldest ONNX Runtime that serves ort's API level 31.
pub const ORT_MIN_VERSION: (u32, u32) = (1, 31);
/// The shared library's file name inside the wheel and in the cache.
const LIB_NAME: &str = "libonnxruntime.so.1.31.1";
/// Its path inside the wheel.
#[cfg(feature = "fetch")]
const WHEEL_LIB: &str = "onnxruntime/capi/libonnxruntime.so.1.31.1";

/// The file name of the shared library in the onnxruntime wheel (and in a fetch's folder).
pub const LIBRARY_FILE: &str = LIB_NAME;

/// The ONNX Runtime library to load: `explicit`, else `ORT_DYLIB_PATH`.
fn library_path(explicit: Option<&Path>) -> Result<PathBuf, Error> {
    let (p, what) = match explicit {
        Some(p) => (p.to_path_buf(), "the runtime library"),
        None => match std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
            Some(p) => (PathBuf::from(p), "ORT_DYLIB_PATH"),
            None => {
                return Err(Error::Runtime(format!(
                    "no ONNX Runtime: set ORT_DYLIB_PATH to an ONNX Runtime {ORT_VERSION} shared library ({LIB_NAME} from the onnxruntime wheel on PyPI; the semgrid CLI fetches it on first use)"
                )))
            }
        },
    };
    if !p.is_file() {
        return Err(Error::Runtime(format!(
            "{what} {}: no such file",
            p.display()
        )));
    }
    Ok(p)
}

/// The folder the `semgrid` CLI keeps the fetched library in: `SEMGRID_ORT_CACHE`, else
/// `$XDG_CACHE_HOME/semgrid/onnxruntime/1.31.1`, else `~/.cache/semgrid/onnxruntime/1.31.1`
/// (a machine-level cache, as the training environment's). Read from the environment when
/// called; `None` without any of these variables.
#[cfg(feature = "fetch")]
pub fn default_cache_dir() -> Option<PathBuf> {
    let var = |name: &str| {
        std::env::var_os(name)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(p) = var("SEMGRID_ORT_CACHE") {
        return Some(p);
    }
    let base = var("XDG_CACHE_HOME").or_else(|| var("HOME").map(|h| h.join(".cache")))?;
    Some(base.join("semgrid/onnxruntime").join(ORT_VERSION))
}

/// The library in `cache` (fetched there first when missing): the onnxruntime wheel from PyPI,
/// downloaded with pip and unpacked; the library is renamed into place whole, so concurrent or
/// killed fetches leave no half library. Prints nothing (pip runs quietly).
#[cfg(feature = "fetch")]
pub fn fetch(cache: &Path) -> Result<PathBuf, Error> {
    let lib = cache.join(LIB_NAME);
    if !lib.is_file() {
        fetch_into(cache)?;
    }
    Ok(lib)
}

/// Fetches the onnxruntime wheel from PyPI with pip and unpacks its shared library into
/// `cache`.
#[cfg(feature = "fetch")]
fn fetch_into(cache: &Path) -> Result<(), Error> {
    if !cfg!(all(target_os = "linux", target_arch = "x86_64")) {
        return Err(Error::Runtime(format!(
            "no ONNX Runtime found, and fetching it is only set up for Linux x86_64: set ORT_DYLIB_PATH to an ONNX Runtime {ORT_VERSION} shared library"
        )));
    }
    let io = |what: &str, e: std::io::Error| Error::Runtime(format!("{what}: {e}"));
    std::fs::create_dir_all(cache).map_err(|e| io(&cache.display().to_string(), e))?;
    let download = cache.join(format!(".download-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&download);
    let python = pip_python(cache)?;
    let out = std::process::Command::new(&python)
        .args([
            "-m",
            "pip",
            "download",
            "--no-deps",
            "--only-binary=:all:",
            "--disable-pip-version-check",
            "--quiet",
            "-d",
        ])
        .arg(&download)
        .arg(format!("onnxruntime=={ORT_VERSION}"))
        .output()
        .map_err(|e| {
            Error::Runtime(format!(
                "cannot run {} -m pip to fetch ONNX Runtime ({e}); install Python 3 with pip, or set ORT_DYLIB_PATH",
                python.display()
            ))
        })?;
    let result = (|| {
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let tail: Vec<&str> = err.lines().rev().take(3).collect();
            return Err(Error::Runtime(format!(
                "pip download onnxruntime=={ORT_VERSION} failed: {}; offline, put {LIB_NAME} from that wheel into {} or set ORT_DYLIB_PATH",
                tail.into_iter().rev().collect::<Vec<_>>().join(" / "),
                cache.display()
            )));
        }
        let wheel = std::fs::read_dir(&download)
            .map_err(|e| io(&download.display().to_string(), e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .find(|p| p.extension().is_some_and(|x| x == "whl"))
            .ok_or_else(|| Error::Runtime("pip downloaded no wheel".into()))?;
        unpack(&wheel, WHEEL_LIB, &cache.join(LIB_NAME))
    })();
    let _ = std::fs::remove_dir_all(&download);
    result
}

/// A Python that has pip: `SEMGRID_PYTHON` or `python3`, else (Debian's python3 comes without
/// pip) a virtual environment made in the cache with `python3 -m venv`, whose pip comes with
/// Python itself (ensurepip).
#[cfg(feature = "fetch")]
fn pip_python(cache: &Path) -> Result<PathBuf, Error> {
    let python =
        PathBuf::from(std::env::var_os("SEMGRID_PYTHON").unwrap_or_else(|| "python3".into()));
    let has_pip = |p: &Path| {
        std::process::Command::new(p)
            .args(["-m", "pip", "--version"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if has_pip(&python) {
        return Ok(python);
    }
    let venv = cache.join(".pip-venv");
    let venv_python = venv.join("bin/python3");
    if !has_pip(&venv_python) {
        let made = std::process::Command::new(&python)
            .args(["-m", "venv"])
            .arg(&venv)
            .output();
        if !made.is_ok_and(|o| o.status.success()) || !has_pip(&venv_python) {
            return Err(Error::Runtime(format!(
                "fetching ONNX Runtime needs Python 3 with pip ({} has none, nor could it make a venv with one: apt-get install python3-pip or python3-venv), or set ORT_DYLIB_PATH",
                python.display()
            )));
        }
    }
    Ok(venv_python)
}

/// Copies `member` of the zip file `wheel` to `dest`, through a temporary file renamed into
/// place (a killed fetch leaves no half library behind).
#[cfg(feature = "fetch")]
fn unpack(wheel: &Path, member: &str, dest: &Path) -> Result<(), Error> {
    let e = |what: String| Error::Runtime(format!("{}: {what}", wheel.display()));
    let file = std::fs::File::open(wheel).map_err(|x| e(x.to_string()))?;
    let mut zip = zip::ZipArchive::new(file).map_err(|x| e(x.to_string()))?;
    let mut entry = zip
        .by_name(member)
        .map_err(|x| e(format!("{member}: {x}")))?;
    let part = dest.with_extension(format!("part-{}", std::process::id()));
    let mut out = std::fs::File::create(&part).map_err(|x| e(x.to_string()))?;
    std::io::copy(&mut entry, &mut out).map_err(|x| e(x.to_string()))?;
    out.sync_all().map_err(|x| e(x.to_string()))?;
    std::fs::rename(&part, dest).map_err(|x| e(x.to_string()))?;
    Ok(())
}

/// The version string of the ONNX Runtime library at `path` (e.g. "1.31.1"), read through its
/// C entry point without ort.
pub fn library_version(path: &Path) -> Result<String, Error> {
    let fail = |what: String| Error::Runtime(format!("{}: {what}", path.display()));
    // SAFETY: loading a shared library runs its initialisers; this is the library the caller
    // asked for, about to be loaded by ort anyway. OrtGetApiBase takes no arguments and returns
    // a pointer to a static table whose GetVersionString returns a static NUL-terminated string
    // (ONNX Runtime's C API contract); both are used while `lib` is loaded.
    unsafe {
        let lib = libloading::Library::new(path)
            .map_err(|x| fail(format!("cannot load ONNX Runtime: {x}")))?;
        let get: libloading::Symbol<unsafe extern "C" fn() -> *const ort::sys::OrtApiBase> = lib
            .get(b"OrtGetApiBase\0")
            .map_err(|x| fail(format!("not an ONNX Runtime library: {x}")))?;
        let base = get();
        if base.is_null() {
            return Err(fail("OrtGetApiBase returned NULL".into()));
        }
        let v = ((*base).GetVersionString)();
        if v.is_null() {
            return Err(fail("no version string".into()));
        }
        Ok(std::ffi::CStr::from_ptr(v).to_string_lossy().into_owned())
    }
}

/// Whether `version` ("major.minor[.patch]") is at least [`ORT_MIN_VERSION`].
fn new_enough(version: &str) -> bool {
    let mut parts = version.split('.').map(|p| p.parse::<u32>().ok());
    match (parts.next().flatten(), parts.next().flatten()) {
        (Some(major), Some(minor)) => (major, minor) >= ORT_MIN_VERSION,
        _ => false,
    }
}

/// ONNX Runtime, loaded once per process: the library found, and the ort environment.
pub(crate) struct Runtime {
    pub(crate) env: ort::environment::Environment,
    pub(crate) library: PathBuf,
    pub(crate) version: String,
}

/// Loads ONNX Runtime once, from `explicit` or `ORT_DYLIB_PATH` (later calls return the same,
/// or the same error, whatever they name).
pub(crate) fn runtime(explicit: Option<&Path>) -> Result<&'static Runtime, Error> {
    static RT: OnceLock<Result<Runtime, String>> = OnceLock::new();
    RT.get_or_init(|| {
        let start = || -> Result<Runtime, Error> {
            let library = library_path(explicit)?;
            let version = library_version(&library)?;
            if !new_enough(&version) {
                return Err(Error::Runtime(format!(
                    "{} is ONNX Runtime {version}; gridinfer needs {}.{} or newer (built against {ORT_VERSION}); use ONNX Runtime {ORT_VERSION} (the onnxruntime wheel on PyPI)",
                    library.display(),
                    ORT_MIN_VERSION.0,
                    ORT_MIN_VERSION.1
                )));
            }
            let env = ort::init_from(&library)
                .map_err(|e| Error::Runtime(format!("{}: {e}", library.display())))?
                .with_name("gridinfer")
                .build()?;
            Ok(Runtime {
                env,
                library,
                version,
            })
        };
        start().map_err(|e| e.to_string())
    })
    .as_ref()
    .map_err(|e| Error::Runtime(e.clone()))
}

/// The ONNX Runtime this process uses: its library path and version (loading it first, from
/// `ORT_DYLIB_PATH`, when no segmenter has yet).
pub fn loaded() -> Result<(PathBuf, String), Error> {
    let rt = runtime(None)?;
    Ok((rt.library.clone(), rt.version.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_older_than_1_31_are_refused() {
        assert!(new_enough("1.31.1") && new_enough("1.31.0") && new_enough("1.32.0"));
        assert!(new_enough("2.0"));
        assert!(!new_enough("1.30.0") && !new_enough("1.9.9") && !new_enough("junk"));
    }
}
