//! The native half of the Python module `semgrid` (`semgrid._native`): gridcore's layers, the
//! sparse ground truth and the project's checked readers over NumPy arrays.
//!
//! The Python half (`python/semgrid/__init__.py`) turns whatever array a user passes into the
//! C-contiguous float32 `(N, 4)` these functions take, and documents the module; this half
//! checks again (shape, contiguity, finiteness) and never panics on input. Every computation
//! runs with the GIL released, so DataLoader threads run side by side.

use gridcore::{
    ClassCounts, LabelMap, Layer, MapperConfig, Mode, PointLayout, Select, StridedPoints, CELLS,
    CLASSES, CLASS_NAMES, COLS, LAYERS_LEN, LAYER_COUNT, ROWS,
};
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use semgrid::mapper::{build_lut, Mapper, SharedLut};
use std::cell::RefCell;
use std::path::PathBuf;
use std::sync::OnceLock;

/// The polar lookup table, built once per process (about half a second) and shared by every
/// mapper; a failed build is kept as its message.
fn polar_table() -> PyResult<SharedLut> {
    static LUT: OnceLock<Result<SharedLut, String>> = OnceLock::new();
    LUT.get_or_init(|| build_lut(gridcore::PolarConfig::default()).map_err(|e| format!("{e:#}")))
        .clone()
        .map_err(PyRuntimeError::new_err)
}

fn parse_mode(mode: &str) -> PyResult<Mode> {
    mode.parse::<Mode>().map_err(|_| {
        PyValueError::new_err(format!("mode {mode:?}: expected \"polar\" or \"exact\""))
    })
}

fn config(height_offset: f32) -> PyResult<MapperConfig> {
    if !height_offset.is_finite() {
        return Err(PyValueError::new_err(format!(
            "height_offset {height_offset}: expected a finite number of metres"
        )));
    }
    Ok(MapperConfig::default().with_height_offset(height_offset))
}

/// An error of the project's readers: OSError where a file could not be read, ValueError where
/// its contents are wrong; the message names the file either way.
fn read_error(e: anyhow::Error) -> PyErr {
    let text = format!("{e:#}");
    if e.chain()
        .any(|c| c.downcast_ref::<std::io::Error>().is_some())
    {
        PyOSError::new_err(text)
    } else {
        PyValueError::new_err(text)
    }
}

/// The points of a C-contiguous float32 `(N, 4)` array, checked: every row finite unless
/// `skip_nonfinite` (then such rows are skipped, as `semgrid layers` does).
fn points_of<'a>(
    array: &'a PyReadonlyArray2<'_, f32>,
    skip_nonfinite: bool,
) -> PyResult<StridedPoints<'a>> {
    let shape = array.shape();
    if shape[1] != 4 {
        return Err(PyValueError::new_err(format!(
            "points of shape ({}, {}): expected (N, 4) columns x, y, z, remission",
            shape[0], shape[1]
        )));
    }
    let values = array.as_slice().map_err(|_| {
        PyValueError::new_err(
            "points: not C-contiguous (np.ascontiguousarray(points) makes a copy that is)",
        )
    })?;
    if !skip_nonfinite {
        if let Some(row) = values
            .chunks_exact(4)
            .position(|r| r.iter().any(|v| !v.is_finite()))
        {
            let bad = values[row * 4..row * 4 + 4].to_vec();
            let count = values
                .chunks_exact(4)
                .filter(|r| r.iter().any(|v| !v.is_finite()))
                .count();
            return Err(PyValueError::new_err(format!(
                "points: row {row} is not finite ({bad:?}), {count} such rows in all; drop them \
                 (points[np.isfinite(points).all(axis=1)]) or pass skip_nonfinite=True"
            )));
        }
    }
    // The values' bytes, read in place.
    let bytes: &[u8] = bytemuck::cast_slice(values);
    StridedPoints::new(bytes, shape[0], PointLayout::KITTI)
        .map_err(|e| PyValueError::new_err(format!("points: {e}")))
}

/// The layers array a compute writes into: a new one, or the caller's `out`, checked.
fn out_array<'py>(
    py: Python<'py>,
    out: Option<Bound<'py, PyArray3<f32>>>,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let Some(out) = out else {
        return Ok(PyArray3::zeros(py, [LAYER_COUNT, ROWS, COLS], false));
    };
    if out.shape() != [LAYER_COUNT, ROWS, COLS] || !out.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "out: expected a C-contiguous float32 array of shape ({LAYER_COUNT}, {ROWS}, {COLS}), got shape {:?}",
            out.shape()
        )));
    }
    Ok(out)
}

/// A grid mapper with its storage made once: see the Python class `semgrid.Mapper`.
#[pyclass(module = "semgrid._native", name = "Mapper")]
struct PyMapper {
    mapper: Mapper,
    threads: usize,
    pool: Option<rayon::ThreadPool>,
}

#[pymethods]
impl PyMapper {
    #[new]
    #[pyo3(signature = (mode = "polar", height_offset = 0.0, threads = 1))]
    fn new(mode: &str, height_offset: f32, threads: usize) -> PyResult<Self> {
        let mode = parse_mode(mode)?;
        let cfg = config(height_offset)?;
        if threads == 0 {
            return Err(PyValueError::new_err("threads 0: expected at least 1"));
        }
        let lut = match mode {
            Mode::Polar => Some(polar_table()?),
            Mode::Exact => None,
        };
        let mapper = Mapper::with_lut(mode, cfg, lut)
            .map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))?;
        let pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .map_err(|e| PyRuntimeError::new_err(format!("{threads} threads: {e}")))?,
            )
        } else {
            None
        };
        Ok(Self {
            mapper,
            threads,
            pool,
        })
    }

    /// The mode, "polar" or "exact".
    #[getter]
    fn mode(&self) -> &'static str {
        self.mapper.mode().name()
    }

    /// Threads one scan is split over.
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    /// Computes the layers of `points` into `out` (or a new array) and returns it with the
    /// scan's counts `(points, used, skipped_non_finite, outside_grid)`.
    #[pyo3(signature = (points, out = None, skip_nonfinite = false))]
    #[allow(clippy::type_complexity)]
    fn compute<'py>(
        &mut self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f32>,
        out: Option<Bound<'py, PyArray3<f32>>>,
        skip_nonfinite: bool,
    ) -> PyResult<(Bound<'py, PyArray3<f32>>, (usize, usize, usize, usize))> {
        let pts = points_of(&points, skip_nonfinite)?;
        let out = out_array(py, out)?;
        let mut dst = out
            .try_readwrite()
            .map_err(|e| PyValueError::new_err(format!("out: {e}")))?;
        let dst = dst
            .as_slice_mut()
            .map_err(|e| PyValueError::new_err(format!("out: {e}")))?;
        let (threads, mapper, pool) = (self.threads, &mut self.mapper, &self.pool);
        let stats = py
            .detach(|| -> anyhow::Result<gridcore::ScanStats> {
                let stats = match pool {
                    Some(pool) => pool.install(|| mapper.compute_parallel(&pts, threads))?,
                    None => mapper.compute(&pts)?,
                };
                dst.copy_from_slice(mapper.layers().as_slice());
                Ok(stats)
            })
            .map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))?;
        Ok((
            out,
            (
                stats.points,
                stats.used,
                stats.skipped_non_finite,
                stats.outside_grid,
            ),
        ))
    }
}

/// The sparse ground truth of one labelled scan (see the Python function `semgrid.encode`).
#[pyfunction]
#[pyo3(signature = (points, labels, label_map = None, skip_nonfinite = false))]
fn encode<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    labels: PyReadonlyArray1<'py, u32>,
    label_map: Option<PathBuf>,
    skip_nonfinite: bool,
) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let pts = points_of(&points, skip_nonfinite)?;
    let words = labels.as_slice().map_err(|_| {
        PyValueError::new_err("labels: not contiguous (np.ascontiguousarray(labels))")
    })?;
    if words.len() != pts.len() {
        return Err(PyValueError::new_err(format!(
            "{} labels for {} points: one SemanticKITTI label word per point",
            words.len(),
            pts.len()
        )));
    }
    let map: LabelMap =
        semgrid::labelconfig::label_map(label_map.as_deref()).map_err(read_error)?;
    let grid = PyArray2::<u8>::zeros(py, [ROWS, COLS], false);
    let mut dst = grid
        .try_readwrite()
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let dst = dst
        .as_slice_mut()
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    py.detach(|| sparse_ground_truth(&pts, words, &map, dst))
        .map_err(|e| PyRuntimeError::new_err(format!("sparse ground truth: {e}")))?;
    Ok(grid)
}

thread_local! {
    /// Each thread's class counts (12 MB), made once and left all zero after every use.
    static COUNTS: RefCell<Option<ClassCounts<Box<[u16]>>>> = const { RefCell::new(None) };
}

/// The sparse ground truth of `pts` into `out` (`CELLS` values): gridcore's counts of the
/// scan, encoded, in this thread's counts, which are zeroed again after (a fresh `ClassCounts`
/// every scan cost as much again in page faults).
fn sparse_ground_truth(
    pts: &StridedPoints<'_>,
    words: &[u32],
    map: &LabelMap,
    out: &mut [u8],
) -> Result<(), gridcore::Error> {
    COUNTS.with(|slot| {
        let mut slot = slot.borrow_mut();
        let counts = match &mut *slot {
            Some(c) => c,
            empty => empty.insert(ClassCounts::new_boxed()?),
        };
        let done = counts
            .add_points(pts, words, map, None, Select::All)
            .and_then(|_| counts.encode(out));
        counts.clear();
        done.map(|_| ())
    })
}

/// A KITTI `.bin` scan as float32 `(N, 4)`, read by the CLI's reader.
#[pyfunction]
fn read_scan<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let bytes = py
        .detach(|| semgrid::io::read_scan_bytes(&path))
        .map_err(read_error)?;
    // `read_scan_bytes` hands the records over in native byte order.
    points_array(
        py,
        bytes
            .chunks_exact(4)
            .map(|c| f32::from_ne_bytes([c[0], c[1], c[2], c[3]])),
    )
}

/// KITTI records' values (x, y, z, remission, point after point) as a float32 `(N, 4)` array.
fn points_array<'py>(
    py: Python<'py>,
    values: impl Iterator<Item = f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let values: Vec<f32> = values.collect();
    let n = values.len() / 4;
    PyArray1::from_vec(py, values)
        .reshape([n, 4])
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// A SemanticKITTI `.label` file as uint32 `(N,)`, read by the CLI's reader.
#[pyfunction]
fn read_labels<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray1<u32>>> {
    let words = py
        .detach(|| -> anyhow::Result<Vec<u32>> {
            let what = path.display().to_string();
            let bytes = std::fs::read(&path)
                .map_err(|e| anyhow::Error::new(e).context(format!("{what}: cannot read")))?;
            semgrid::kitti::parse_labels(&bytes, bytes.len() / 4, &what)
        })
        .map_err(read_error)?;
    Ok(PyArray1::from_vec(py, words))
}

/// Scan `index` of the simulated sequence `semgrid simulate --seed SEED --scans SCANS` writes,
/// in memory, with the laser ring of every point (which a `.bin` does not hold).
#[pyfunction]
#[pyo3(signature = (seed = 1, index = 0, scans = 10))]
#[allow(clippy::type_complexity)]
fn simulate_scan<'py>(
    py: Python<'py>,
    seed: u64,
    index: usize,
    scans: usize,
) -> PyResult<(
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray1<u32>>,
    Bound<'py, PyArray1<u8>>,
)> {
    if index >= scans {
        return Err(PyValueError::new_err(format!(
            "index {index}: the sequence has scans 0..{scans}"
        )));
    }
    let cfg = semgrid::simulate::SimConfig {
        scans,
        seed,
        ..Default::default()
    };
    let (bin, labels, rings) =
        py.detach(|| semgrid::simulate::generate_scan_with_rings(&cfg, index));
    // The simulator writes what a `.bin` and a `.label` file hold: little-endian words.
    let points = points_array(
        py,
        bin.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
    )?;
    let words = semgrid::kitti::parse_labels(&labels, bin.len() / 16, "simulated scan")
        .map_err(|e| PyRuntimeError::new_err(format!("{e:#}")))?;
    Ok((
        points,
        PyArray1::from_vec(py, words),
        PyArray1::from_vec(py, rings),
    ))
}

/// Builds the polar lookup table now (else the first polar mapper does).
#[pyfunction]
fn build_polar_table(py: Python<'_>) -> PyResult<usize> {
    let lut = py.detach(polar_table)?;
    Ok(lut.entries())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMapper>()?;
    m.add_function(wrap_pyfunction!(encode, m)?)?;
    m.add_function(wrap_pyfunction!(read_scan, m)?)?;
    m.add_function(wrap_pyfunction!(read_labels, m)?)?;
    m.add_function(wrap_pyfunction!(build_polar_table, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_scan, m)?)?;
    let layers: Vec<&str> = Layer::ALL.iter().map(|l| l.name()).collect();
    m.add("LAYER_NAMES", layers)?;
    m.add("CLASS_NAMES", CLASS_NAMES.to_vec())?;
    m.add("ROWS", ROWS)?;
    m.add("COLS", COLS)?;
    m.add("CELLS", CELLS)?;
    m.add("CLASSES", CLASSES)?;
    m.add("LAYERS_LEN", LAYERS_LEN)?;
    m.add("CELL_SIZE", gridcore::geometry::CELL_SIZE_M)?;
    m.add("X_MIN", gridcore::geometry::X_MIN_M)?;
    m.add("Y_MAX", gridcore::geometry::Y_MAX_M)?;
    m.add(
        "SENSOR_CELL",
        (gridcore::SENSOR_CELL.row, gridcore::SENSOR_CELL.col),
    )?;
    m.add("UNLABELED", gridcore::UNLABELED)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
