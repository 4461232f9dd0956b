//! The segmenter: a contract-v1 or v2 model in an ONNX Runtime session, fed gridcore's layers.

use crate::contract::{self, Contract, Port};
use crate::kernels::{argmax_cells, softmax};
use crate::providers::{choose_provider, Provider};
use crate::runtime::runtime;
use crate::Error;
use gridcore::{GridLayers, CELLS, CLASSES, LAYERS_LEN};
use ort::session::{RunOptions, Session};
use ort::value::{Tensor, TensorRef, ValueType};
use std::path::Path;

/// Whole counts up to this (exclusive) are looked up in a `log1p` channel (256 KB per channel).
const COUNT_TABLE: usize = 1 << 16;

/// Settings of a [`Segmenter`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct SegmenterOptions {
    /// Where to run (default: auto).
    pub provider: Provider,
    /// ONNX Runtime's intra-op threads (default: 0, ONNX Runtime's choice: all cores).
    pub intra_threads: usize,
    /// The GPU to use (default 0).
    pub device_id: i32,
    /// Make it an error, instead of a warning and the CPU, when the GPU provider asked for
    /// cannot be used (default: false).
    pub require_gpu: bool,
    /// Where TensorRT keeps its built engines between runs (default: none, rebuilt each time).
    pub tensorrt_cache: Option<std::path::PathBuf>,
    /// The ONNX Runtime shared library to load (default: none, `ORT_DYLIB_PATH`). ONNX Runtime
    /// is loaded once per process, by the first segmenter made: later ones use that library
    /// whatever they name.
    pub runtime_library: Option<std::path::PathBuf>,
}

impl Default for SegmenterOptions {
    fn default() -> Self {
        Self {
            provider: Provider::Auto,
            intra_threads: 0,
            device_id: 0,
            require_gpu: false,
            tensorrt_cache: None,
            runtime_library: None,
        }
    }
}

impl SegmenterOptions {
    /// Sets the execution provider.
    pub fn with_provider(mut self, provider: Provider) -> Self {
        self.provider = provider;
        self
    }

    /// Sets ONNX Runtime's intra-op thread count (0: its default).
    pub fn with_intra_threads(mut self, threads: usize) -> Self {
        self.intra_threads = threads;
        self
    }

    /// Sets the GPU to use.
    pub fn with_device_id(mut self, device_id: i32) -> Self {
        self.device_id = device_id;
        self
    }

    /// Makes a fallback from a GPU provider to the CPU an error.
    pub fn with_require_gpu(mut self, require: bool) -> Self {
        self.require_gpu = require;
        self
    }

    /// Sets TensorRT's engine cache folder.
    pub fn with_tensorrt_cache(mut self, dir: impl Into<std::path::PathBuf>) -> Self {
        self.tensorrt_cache = Some(dir.into());
        self
    }

    /// Loads ONNX Runtime from `library` (a `libonnxruntime.so` of version 1.31 or newer)
    /// instead of `ORT_DYLIB_PATH`; see [`SegmenterOptions::runtime_library`].
    pub fn with_runtime_library(mut self, library: impl Into<std::path::PathBuf>) -> Self {
        self.runtime_library = Some(library.into());
        self
    }
}

/// Runs a contract-v1 or v2 model on one scan's layers, or a batch of scans, at a time. The input
/// and output tensors are made once per batch size and reused, so after the first call of a
/// batch size a call allocates no buffer of grid size.
pub struct Segmenter {
    session: Session,
    contract: Contract,
    /// The normalised input, `[batch, C, 501, 1001]`, rewritten per call (contract v1); for v2
    /// the layers of a batch of more than one scan, `[batch, 5, 501, 1001]` (one scan's layers
    /// are fed in place, without a copy), or of [`Segmenter::prepare`].
    input: Vec<f32>,
    /// Per channel: for a `log1p` channel (observability, a count of rays) the normalised value
    /// of every whole count below [`COUNT_TABLE`], computed once by the same `apply` (the
    /// logarithm is most of the normalisation's cost); empty for the other channels.
    counts: Vec<Vec<f32>>,
    /// The batch size `input` and `options` are made for.
    batch: usize,
    /// Run options holding the preallocated `logits` output, `[batch, 12, 501, 1001]` (contract
    /// v1), or the `classes` output, `[batch, 501, 1001]` (v2).
    options: RunOptions<ort::session::HasSelectedOutputs>,
    /// Contract v2: run options that fetch the logits too (made on the first call that wants
    /// them, per batch size).
    options_logits: Option<RunOptions<ort::session::HasSelectedOutputs>>,
    provider: Provider,
    /// Contract v2 on a GPU provider: page-locked host memory for the input, which the GPU
    /// reads by DMA (pageable memory goes through a staging copy of ONNX Runtime's); the
    /// layers are copied into it per call. None on the CPU, or where CUDA's pinned allocator
    /// is not available.
    pinned: Option<Pinned>,
}

/// A page-locked input tensor (`[batch, 5, 501, 1001]`) and the allocator it comes from.
struct Pinned {
    allocator: ort::memory::Allocator,
    input: Option<(usize, Tensor<f32>)>,
}

impl Pinned {
    /// CUDA's pinned allocator for `session` on device `device`, if ONNX Runtime has one.
    fn new(session: &Session, device: i32) -> Option<Self> {
        use ort::memory::{AllocationDevice, Allocator, AllocatorType, MemoryInfo, MemoryType};
        let info = MemoryInfo::new(
            AllocationDevice::CUDA_PINNED,
            device,
            AllocatorType::Device,
            MemoryType::CPUInput,
        );
        match info.and_then(|i| Allocator::new(session, i)) {
            Ok(allocator) => Some(Self {
                allocator,
                input: None,
            }),
            Err(e) => {
                log::warn!("no page-locked input memory ({e}): the GPU reads pageable memory");
                None
            }
        }
    }

    /// The input tensor for `batch` scans, the layers of `scans` copied in.
    fn fill(&mut self, scans: &[GridLayers<'_>]) -> Result<&Tensor<f32>, Error> {
        let batch = scans.len();
        if self.input.as_ref().map(|(b, _)| *b) != Some(batch) {
            let shape = [batch, gridcore::LAYER_COUNT, gridcore::ROWS, gridcore::COLS];
            self.input = Some((batch, Tensor::<f32>::new(&self.allocator, shape)?));
        }
        let Some((_, tensor)) = self.input.as_mut() else {
            return Err(Error::Model("no pinned input tensor".into()));
        };
        copy_layers(scans, tensor.extract_tensor_mut().1);
        Ok(tensor)
    }
}

/// The layers of `scans` into `dst`, scan after scan (`LAYERS_LEN` values each).
fn copy_layers(scans: &[GridLayers<'_>], dst: &mut [f32]) {
    for (layers, d) in scans.iter().zip(dst.chunks_exact_mut(LAYERS_LEN)) {
        d.copy_from_slice(layers.as_slice());
    }
}

/// One input channel while it is normalised: its raw layer, its normalisation and, for a
/// `log1p` channel, the looked-up values of whole counts.
struct Channel<'a> {
    src: &'a [f32],
    norm: &'a crate::Normalisation,
    table: &'a [f32],
}

impl Channel<'_> {
    /// Normalises the channel into `dst` (`CELLS` values).
    fn normalise(&self, dst: &mut [f32]) {
        normalise_channel(self, dst);
    }
}

kernel! {
    /// The loop of [`Channel::normalise`].
    fn normalise_channel / normalise_channel_generic(channel: &Channel<'_>, dst: &mut [f32]) {
        let (src, norm) = (channel.src, channel.norm);
        let Ok(table) = <&[f32; COUNT_TABLE]>::try_from(channel.table) else {
            for (d, &v) in dst.iter_mut().zip(src) {
                *d = norm.apply(v);
            }
            return;
        };
        // A whole count below the table's end: the value `apply` gave it, looked up (the index
        // clamped, so the loop has no branch and vectorises); a pass over the other values
        // (fractions, NaN, counts past the table) only where there are any.
        let last = COUNT_TABLE as i32 - 1;
        let mut other = false;
        for (d, &v) in dst.iter_mut().zip(src) {
            let n = (v as i32).clamp(0, last);
            other |= n as f32 != v;
            *d = table[n as usize];
        }
        if other {
            for (d, &v) in dst.iter_mut().zip(src) {
                let n = (v as i32).clamp(0, last);
                if n as f32 != v {
                    *d = norm.apply(v);
                }
            }
        }
    }
}

/// Run options whose preallocated `logits` output holds `batch` scans.
fn run_options(batch: usize) -> Result<RunOptions<ort::session::HasSelectedOutputs>, Error> {
    let logits = Tensor::<f32>::new(
        &ort::memory::Allocator::default(),
        [batch, CLASSES, gridcore::ROWS, gridcore::COLS],
    )?;
    Ok(RunOptions::new()?
        .with_outputs(ort::session::OutputSelector::default().preallocate("logits", logits)))
}

/// Run options of a contract-v2 model for `batch` scans: `classes` preallocated and fetched,
/// and with `logits`, those too (else ONNX Runtime does not hand them back).
fn run_options_v2(
    batch: usize,
    logits: bool,
) -> Result<RunOptions<ort::session::HasSelectedOutputs>, Error> {
    let allocator = ort::memory::Allocator::default();
    let classes = Tensor::<u8>::new(&allocator, [batch, gridcore::ROWS, gridcore::COLS])?;
    let mut outputs = ort::session::OutputSelector::no_default()
        .with("classes")
        .preallocate("classes", classes);
    if logits {
        let l = Tensor::<f32>::new(&allocator, [batch, CLASSES, gridcore::ROWS, gridcore::COLS])?;
        outputs = outputs.with("logits").preallocate("logits", l);
    }
    Ok(RunOptions::new()?.with_outputs(outputs))
}

/// The run options of a contract-v2 segmenter (`options`, `with_logits` as
/// `Segmenter::v2_batch` made them) that fetch the logits where `logits` asks for them.
fn v2_options<'a>(
    options: &'a RunOptions<ort::session::HasSelectedOutputs>,
    with_logits: &'a Option<RunOptions<ort::session::HasSelectedOutputs>>,
    logits: bool,
) -> Result<&'a RunOptions<ort::session::HasSelectedOutputs>, Error> {
    match (with_logits, logits) {
        (Some(o), true) => Ok(o),
        (None, true) => Err(Error::Model("no run options for the logits".into())),
        (_, false) => Ok(options),
    }
}

/// One run of a contract-v2 model on `input`, the five layers of `batch` scans (`[batch, 5,
/// 501, 1001]`, read in place), with the outputs `options` selects; `f` gets the class ids
/// (`[batch, 501, 1001]`) and the logits (`[batch, 12, 501, 1001]`, empty unless selected).
fn run_session_v2<R>(
    session: &mut Session,
    options: &RunOptions<ort::session::HasSelectedOutputs>,
    input: &[f32],
    batch: usize,
    f: impl FnOnce(&[u8], &[f32]) -> R,
) -> Result<R, Error> {
    let shape = [batch, gridcore::LAYER_COUNT, gridcore::ROWS, gridcore::COLS];
    let input = TensorRef::from_array_view((shape, input))?;
    run_v2_on(session, options, input.into(), batch, f)
}

/// [`run_session_v2`] on an input value already made (`[batch, 5, 501, 1001]`).
fn run_v2_on<R>(
    session: &mut Session,
    options: &RunOptions<ort::session::HasSelectedOutputs>,
    input: ort::session::SessionInputValue<'_>,
    batch: usize,
    f: impl FnOnce(&[u8], &[f32]) -> R,
) -> Result<R, Error> {
    let outputs = session.run_with_options(ort::inputs!["layers" => input], options)?;
    let (_, classes) = outputs["classes"].try_extract_tensor::<u8>()?;
    if classes.len() != batch * CELLS {
        return Err(Error::Model(format!(
            "the model returned {} class ids for {batch} scans, not {batch} x 501 x 1001",
            classes.len()
        )));
    }
    let logits = match outputs.get("logits") {
        Some(l) => checked_logits(l.try_extract_tensor::<f32>()?.1, batch)?,
        None => &[],
    };
    Ok(f(classes, logits))
}

/// `logits` if it holds `batch` scans' logits, `[batch, 12, 501, 1001]`.
fn checked_logits(logits: &[f32], batch: usize) -> Result<&[f32], Error> {
    if logits.len() != batch * CLASSES * CELLS {
        return Err(Error::Model(format!(
            "the model returned {} logits for {batch} scans, not {batch} x 12 x 501 x 1001",
            logits.len()
        )));
    }
    Ok(logits)
}

/// One run of `session` on `input` (`[batch, channels, 501, 1001]`) with the preallocated
/// output of `options`; `f` gets the logits, `[batch, 12, 501, 1001]`.
fn run_session<R>(
    session: &mut Session,
    options: &RunOptions<ort::session::HasSelectedOutputs>,
    input: &[f32],
    shape: [usize; 2],
    f: impl FnOnce(&[f32]) -> R,
) -> Result<R, Error> {
    let [batch, channels] = shape;
    let input =
        TensorRef::from_array_view(([batch, channels, gridcore::ROWS, gridcore::COLS], input))?;
    let outputs = session.run_with_options(ort::inputs!["grid" => input], options)?;
    let (_, logits) = outputs["logits"].try_extract_tensor::<f32>()?;
    Ok(f(checked_logits(logits, batch)?))
}

fn port(name: &str, ty: &ValueType) -> Port {
    Port {
        name: name.to_string(),
        f32: ty.tensor_type() == Some(ort::value::TensorElementType::Float32),
        u8: ty.tensor_type() == Some(ort::value::TensorElementType::Uint8),
        shape: ty.tensor_shape().map(|s| s.to_vec()).unwrap_or_default(),
    }
}

impl Segmenter {
    /// Loads the model at `path` and checks it against the contract (see [`contract`]); a file
    /// that breaks it is refused with an error naming what is wrong.
    pub fn try_new(path: &Path, options: SegmenterOptions) -> Result<Self, Error> {
        if !path.is_file() {
            return Err(Error::Model(format!("{}: no such file", path.display())));
        }
        let rt = runtime(options.runtime_library.as_deref())?;
        let device = options.device_id;
        let (mut builder, provider) =
            choose_provider(&options, Session::builder(&rt.env)?, &rt.library)?;
        if options.intra_threads > 0 {
            builder = builder
                .with_intra_threads(options.intra_threads)
                .map_err(ort::Error::from)?;
        }
        let session = builder
            .commit_from_file(path)
            .map_err(|e| Error::Model(format!("{}: {e}", path.display())))?;
        let inputs: Vec<Port> = session
            .inputs()
            .iter()
            .map(|o| port(o.name(), o.dtype()))
            .collect();
        let outputs: Vec<Port> = session
            .outputs()
            .iter()
            .map(|o| port(o.name(), o.dtype()))
            .collect();
        let contract = {
            let meta = session.metadata()?;
            contract::check(&inputs, &outputs, |k| meta.custom(k))
                .map_err(|why| Error::Contract(format!("{}: {why}", path.display())))?
        };
        let c = contract.inputs.len();
        // The count tables serve the v1 normalisation only (a v2 graph normalises itself).
        let counts: Vec<Vec<f32>> = contract
            .normalisation
            .iter()
            .map(|n| {
                if n.log1p && contract.version == 1 {
                    (0..COUNT_TABLE).map(|k| n.apply(k as f32)).collect()
                } else {
                    Vec::new()
                }
            })
            .collect();
        let (input, options) = match contract.version {
            1 => (vec![0.0; c * CELLS], run_options(1)?),
            _ => (Vec::new(), run_options_v2(1, false)?),
        };
        let pinned = match provider {
            Provider::Cuda | Provider::TensorRt if contract.version == 2 => {
                Pinned::new(&session, device)
            }
            _ => None,
        };
        Ok(Self {
            session,
            contract,
            input,
            counts,
            batch: 1,
            options,
            options_logits: None,
            provider,
            pinned,
        })
    }

    /// The model's contract.
    pub fn contract(&self) -> &Contract {
        &self.contract
    }

    /// The execution provider in use.
    pub fn provider(&self) -> Provider {
        self.provider
    }

    /// Makes the input and output tensors hold `batch` scans (allocates only when the batch
    /// size changes).
    fn set_batch(&mut self, batch: usize) -> Result<(), Error> {
        if batch != self.batch {
            if self.contract.version == 1 {
                self.options = run_options(batch)?;
                self.input
                    .resize(batch * self.contract.inputs.len() * CELLS, 0.0);
            } else {
                self.options = run_options_v2(batch, false)?;
                self.options_logits = None;
            }
            self.batch = batch;
        }
        Ok(())
    }

    /// Contract v2: for `batch` scans, makes the run options that fetch the logits too where
    /// `logits` asks for them and they are not there yet.
    fn v2_batch(&mut self, batch: usize, logits: bool) -> Result<(), Error> {
        self.set_batch(batch)?;
        if logits && self.options_logits.is_none() {
            self.options_logits = Some(run_options_v2(self.batch, true)?);
        }
        Ok(())
    }

    /// Contract v2: the layers of `batch` into the reused input buffer, scan after scan.
    fn copy_batch(&mut self, batch: &[GridLayers<'_>]) -> Result<(), Error> {
        self.set_batch(batch.len())?;
        self.input.resize(batch.len() * LAYERS_LEN, 0.0);
        copy_layers(batch, &mut self.input);
        Ok(())
    }

    /// Normalises the contract's channels of each scan of `batch` into the reused input
    /// buffer, scan after scan.
    fn prepare_batch(&mut self, batch: &[GridLayers<'_>]) -> Result<(), Error> {
        if self.contract.version != 1 {
            return self.copy_batch(batch);
        }
        self.set_batch(batch.len())?;
        let c = self.contract.inputs.len();
        for (layers, scan) in batch.iter().zip(self.input.chunks_exact_mut(c * CELLS)) {
            for (((&layer, norm), table), dst) in self
                .contract
                .inputs
                .iter()
                .zip(&self.contract.normalisation)
                .zip(&self.counts)
                .zip(scan.chunks_exact_mut(CELLS))
            {
                let channel = Channel {
                    src: layers.layer(layer),
                    norm,
                    table,
                };
                channel.normalise(dst);
            }
        }
        Ok(())
    }

    /// Normalises the contract's channels of `layers` into the reused input buffer (one scan);
    /// for a contract-v2 model, which normalises them itself, copies the layers there. (The
    /// calls that segment feed a v2 model the caller's layers in place; this is for timing a
    /// bare run, [`Segmenter::run_prepared`].)
    pub fn prepare(&mut self, layers: &GridLayers<'_>) -> Result<(), Error> {
        self.prepare_batch(std::slice::from_ref(layers))
    }

    /// Runs the model on the prepared input; `f` gets the logits, `[batch, 12, 501, 1001]` (a
    /// contract-v2 model fetches only its class ids here, and `f` gets an empty slice).
    pub fn run_prepared<R>(&mut self, f: impl FnOnce(&[f32]) -> R) -> Result<R, Error> {
        if self.contract.version != 1 {
            return run_session_v2(
                &mut self.session,
                &self.options,
                &self.input,
                self.batch,
                |_, l| f(l),
            );
        }
        run_session(
            &mut self.session,
            &self.options,
            &self.input,
            [self.batch, self.contract.inputs.len()],
            f,
        )
    }

    /// The logits of one scan, `[12, 501, 1001]` row-major, into `out` (`12 * CELLS` values).
    pub fn logits(&mut self, layers: &GridLayers<'_>, out: &mut [f32]) -> Result<(), Error> {
        let Some(out) = out.get_mut(..CLASSES * CELLS) else {
            return Err(Error::Buffer(format!(
                "logits buffer of {} values; 12 x 501 x 1001 are needed",
                out.len()
            )));
        };
        if self.contract.version != 1 {
            self.v2_batch(1, true)?;
            let options = v2_options(&self.options, &self.options_logits, true)?;
            return run_session_v2(&mut self.session, options, layers.as_slice(), 1, |_, l| {
                out.copy_from_slice(l)
            });
        }
        self.prepare(layers)?;
        self.run_prepared(|l| out.copy_from_slice(l))
    }

    /// The predicted class of every cell of one scan into `out` (`CELLS` values): the argmax of
    /// the 12 logits, ties to the lower class id.
    pub fn segment(&mut self, layers: &GridLayers<'_>, out: &mut [u8]) -> Result<(), Error> {
        self.segment_batch(std::slice::from_ref(layers), out, None)
    }

    /// The predicted classes of a batch of scans in one run of the model: scan `i`'s grid into
    /// `classes[i * CELLS..][..CELLS]`, and with `probabilities` its 12 per-class probabilities
    /// (the softmax of the logits; planes of `CELLS` values, class after class) into
    /// `probabilities[i * 12 * CELLS..][..12 * CELLS]`. An empty batch does nothing.
    pub fn segment_batch(
        &mut self,
        batch: &[GridLayers<'_>],
        classes: &mut [u8],
        probabilities: Option<&mut [f32]>,
    ) -> Result<(), Error> {
        let n = batch.len();
        if n == 0 {
            return Ok(());
        }
        let Some(classes) = classes.get_mut(..n * CELLS) else {
            return Err(Error::Buffer(format!(
                "class grid buffer of {} cells; {n} x 501 x 1001 are needed",
                classes.len()
            )));
        };
        let probabilities = match probabilities {
            None => None,
            Some(p) => match p.get_mut(..n * CLASSES * CELLS) {
                Some(p) => Some(p),
                None => {
                    return Err(Error::Buffer(format!(
                        "probability buffer of {} values; {n} x 12 x 501 x 1001 are needed",
                        p.len()
                    )))
                }
            },
        };
        if self.contract.version != 1 {
            return self.segment_batch_v2(batch, classes, probabilities);
        }
        self.prepare_batch(batch)?;
        self.run_prepared(|logits| {
            let scans = logits
                .chunks_exact(CLASSES * CELLS)
                .zip(classes.chunks_exact_mut(CELLS));
            match probabilities {
                None => scans.for_each(|(l, c)| argmax_cells(l, c)),
                Some(p) => {
                    scans
                        .zip(p.chunks_exact_mut(CLASSES * CELLS))
                        .for_each(|((l, c), p)| {
                            argmax_cells(l, c);
                            softmax(l, p);
                        })
                }
            }
        })
    }

    /// [`Segmenter::segment_batch`] of a contract-v2 model: one scan's layers fed in place (a
    /// tensor over the caller's memory), a batch of several copied into one input; the class
    /// ids from the model's own `classes` output, and its logits fetched only for
    /// probabilities.
    fn segment_batch_v2(
        &mut self,
        batch: &[GridLayers<'_>],
        classes: &mut [u8],
        probabilities: Option<&mut [f32]>,
    ) -> Result<(), Error> {
        let n = batch.len();
        if n > 1 && self.pinned.is_none() {
            self.copy_batch(batch)?;
        }
        let with_logits = probabilities.is_some();
        self.v2_batch(n, with_logits)?;
        let options = v2_options(&self.options, &self.options_logits, with_logits)?;
        if let Some(pinned) = self.pinned.as_mut() {
            let input = pinned.fill(batch)?;
            return run_v2_on(&mut self.session, options, input.into(), n, |c, l| {
                write_v2(c, l, classes, probabilities)
            });
        }
        let input: &[f32] = match batch {
            [one] => one.as_slice(),
            _ => &self.input,
        };
        run_session_v2(&mut self.session, options, input, n, |c, l| {
            write_v2(c, l, classes, probabilities)
        })
    }
}

/// A contract-v2 run's class ids `c` into `classes` and, when asked, the softmax of its logits
/// `l` into `probabilities`.
fn write_v2(c: &[u8], l: &[f32], classes: &mut [u8], probabilities: Option<&mut [f32]>) {
    classes.copy_from_slice(c);
    if let Some(p) = probabilities {
        for (l, p) in l
            .chunks_exact(CLASSES * CELLS)
            .zip(p.chunks_exact_mut(CLASSES * CELLS))
        {
            softmax(l, p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::{argmax, argmax_cells_generic, softmax_cells, softmax_cells_generic};

    #[test]
    fn argmax_takes_the_largest_logit_ties_to_the_lower_id_and_numpys_nan_rule() {
        let mut logits = vec![0f32; CLASSES * CELLS];
        let mut set = |cell: usize, class: usize, v: f32| logits[class * CELLS + cell] = v;
        set(1, 7, 2.0); // cell 1: class 7 is largest
        set(2, 3, 1.0); // cell 2: a tie between 3 and 9 goes to 3
        set(2, 9, 1.0);
        set(3, 5, f32::NAN); // cell 3: the first NaN wins (NumPy's argmax)
        set(3, 8, f32::NAN);
        set(3, 2, 5.0);
        set(4, 11, -1.0); // cell 4: all 0 but class 11: class 0
        let mut out = vec![99u8; CELLS];
        argmax(&logits, &mut out);
        assert_eq!(&out[..5], &[0, 7, 3, 5, 0]);
        assert!(out[5..].iter().all(|&c| c == 0));
    }

    #[test]
    fn the_avx2_kernels_give_the_bits_of_the_generic_ones() {
        if !cfg!(target_arch = "x86_64") || !std::arch::is_x86_feature_detected!("avx2") {
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr(),
                "NOTICE: no AVX2 here: only one version of the kernels runs"
            );
            return;
        }
        let mut x = 7u64;
        let mut next = move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            x >> 33
        };
        let logits: Vec<f32> = (0..CLASSES * CELLS)
            .map(|i| match next() % 1000 {
                0 => f32::NAN,
                1 => f32::INFINITY,
                2 => -0.0,
                r => (r as f32 - 500.0) / 37.0 + (i % 3) as f32,
            })
            .collect();
        let (mut a, mut b) = (vec![0u8; CELLS], vec![1u8; CELLS]);
        argmax_cells(&logits, &mut a);
        argmax_cells_generic(&logits, &mut b);
        assert!(a == b, "argmax");
        let (mut p, mut q) = (vec![0f32; CLASSES * CELLS], vec![1f32; CLASSES * CELLS]);
        softmax_cells(&logits, &mut p);
        softmax_cells_generic(&logits, &mut q);
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert!(bits(&p) == bits(&q), "softmax");
        // Whole counts, counts past the table, fractions, NaN, negatives, for a log1p channel;
        // heights for an identity channel.
        let src: Vec<f32> = (0..CELLS)
            .map(|_| match next() % 50 {
                0 => f32::NAN,
                1 => 70000.0,
                2 => 2.5,
                3 => -1.0,
                r => r as f32,
            })
            .collect();
        for norm in [
            crate::Normalisation {
                log1p: true,
                mean: 1.3,
                std: 0.7,
            },
            crate::Normalisation {
                log1p: false,
                mean: -0.2,
                std: 1.9,
            },
        ] {
            let table: Vec<f32> = if norm.log1p {
                (0..COUNT_TABLE).map(|k| norm.apply(k as f32)).collect()
            } else {
                Vec::new()
            };
            let channel = Channel {
                src: &src,
                norm: &norm,
                table: &table,
            };
            let (mut d, mut e) = (vec![0f32; CELLS], vec![1f32; CELLS]);
            normalise_channel(&channel, &mut d);
            normalise_channel_generic(&channel, &mut e);
            assert!(bits(&d) == bits(&e), "normalise");
            // And both are `apply`, value by value.
            let want: Vec<f32> = src.iter().map(|&v| norm.apply(v)).collect();
            assert!(bits(&d) == bits(&want), "normalise vs apply");
        }
    }
}
