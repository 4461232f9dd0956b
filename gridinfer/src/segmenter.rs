//! The segmenter: a contract-v1 model in an ONNX Runtime session, fed gridcore's layers.

use crate::contract::{self, Contract, Port};
use crate::runtime::runtime;
use crate::Error;
use gridcore::{GridLayers, CELLS, CLASSES};
use ort::session::{RunOptions, Session};
use ort::value::{Tensor, TensorRef, ValueType};
use std::path::Path;

/// Defines a function whose body is compiled twice: as the build targets (for any x86-64: SSE2)
/// and for AVX2, which runs where this CPU has it (checked at run time; the check is one cached
/// load). The loops below vectorise only with AVX2's blends, gathers and wider registers: the
/// argmax took 14 ms for SSE2 and 1.5 ms for AVX2 on the development VM. Both versions are the
/// same Rust code and give the same bits (no fused multiply-add or reassociation is enabled,
/// only wider vectors of the same operations).
/// `fn name / generic (args) body` defines `generic` (the body, for the build's target) and
/// `name`, which runs the AVX2 version where it can.
macro_rules! kernel {
    ($(#[$m:meta])* fn $name:ident / $generic:ident($($a:ident: $t:ty),*) $body:block) => {
        #[inline(always)]
        fn $generic($($a: $t),*) $body

        $(#[$m])*
        fn $name($($a: $t),*) {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn avx2($($a: $t),*) {
                $generic($($a),*)
            }
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: `avx2` requires only that this CPU has AVX2, checked just above.
                return unsafe { avx2($($a),*) };
            }
            $generic($($a),*)
        }
    };
}

/// Whole counts up to this (exclusive) are looked up in a `log1p` channel (256 KB per channel).
const COUNT_TABLE: usize = 1 << 16;

/// Where the model runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Provider {
    /// ONNX Runtime's CPU execution provider.
    Cpu,
    /// NVIDIA CUDA (feature `cuda`, and an ONNX Runtime built with it: the `onnxruntime-gpu`
    /// wheel and the CUDA libraries).
    Cuda,
    /// NVIDIA TensorRT (feature `tensorrt`), with CUDA and the CPU behind it.
    TensorRt,
    /// The best this build and this ONNX Runtime offer (TensorRT, CUDA, CPU, in that order).
    Auto,
}

impl Provider {
    /// `cpu`, `cuda`, `tensorrt` or `auto`.
    pub fn name(self) -> &'static str {
        match self {
            Provider::Cpu => "cpu",
            Provider::Cuda => "cuda",
            Provider::TensorRt => "tensorrt",
            Provider::Auto => "auto",
        }
    }
}

impl std::str::FromStr for Provider {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s {
            "cpu" => Ok(Provider::Cpu),
            "auto" => Ok(Provider::Auto),
            "cuda" if cfg!(feature = "cuda") => Ok(Provider::Cuda),
            "tensorrt" if cfg!(feature = "tensorrt") => Ok(Provider::TensorRt),
            "cuda" | "tensorrt" => Err(Error::Provider(format!(
                "{s}: this build has no {s} support (build with the `{s}` feature); use cpu or auto"
            ))),
            _ => Err(Error::Provider(format!(
                "{s}: unknown execution provider (cpu, cuda, tensorrt, auto)"
            ))),
        }
    }
}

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
}

impl Default for SegmenterOptions {
    fn default() -> Self {
        Self {
            provider: Provider::Auto,
            intra_threads: 0,
            device_id: 0,
            require_gpu: false,
            tensorrt_cache: None,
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
}

type Builder = ort::session::builder::SessionBuilder;

/// What registering a GPU provider came to; each gives the builder back.
#[cfg_attr(
    not(any(feature = "cuda", feature = "tensorrt")),
    allow(dead_code) // without a GPU feature nothing registers
)]
enum Registered {
    /// The provider is set up.
    Yes(Builder),
    /// This build or this ONNX Runtime lacks it.
    Missing(Builder),
    /// ONNX Runtime refused it (e.g. CUDA libraries missing), for this reason.
    Failed(String, Builder),
}

/// Registers the GPU provider `p` (Cuda or TensorRt) on `builder`.
#[allow(unused_variables, unused_mut)]
fn register_gpu(p: Provider, options: &SegmenterOptions, builder: Builder) -> Registered {
    #[cfg(any(feature = "cuda", feature = "tensorrt"))]
    use ort::ep::ExecutionProvider;
    match p {
        #[cfg(feature = "cuda")]
        Provider::Cuda => {
            if !ort::ep::CUDA::is_available().unwrap_or(false) {
                return Registered::Missing(builder);
            }
            let ep = ort::ep::CUDA::default()
                .with_device_id(options.device_id)
                .build()
                .error_on_failure();
            match builder.with_execution_providers([ep]) {
                Ok(b) => Registered::Yes(b),
                Err(e) => Registered::Failed(e.to_string(), e.recover()),
            }
        }
        #[cfg(feature = "tensorrt")]
        Provider::TensorRt => {
            if !ort::ep::TensorRT::is_available().unwrap_or(false) {
                return Registered::Missing(builder);
            }
            let mut trt = ort::ep::TensorRT::default().with_device_id(options.device_id);
            if let Some(dir) = &options.tensorrt_cache {
                trt = trt
                    .with_engine_cache(true)
                    .with_engine_cache_path(dir.display().to_string());
            }
            match builder.with_execution_providers([trt.build().error_on_failure()]) {
                Ok(b) => Registered::Yes(b),
                Err(e) => Registered::Failed(e.to_string(), e.recover()),
            }
        }
        _ => Registered::Missing(builder),
    }
}

/// Sets up the provider asked for: a GPU one where this build and ONNX Runtime have it, else
/// the CPU with a warning on stderr (an error with `require_gpu`). Returns the provider in use.
fn choose_provider(
    options: &SegmenterOptions,
    mut builder: Builder,
    library: &Path,
) -> Result<(Builder, Provider), Error> {
    let wanted: &[Provider] = match options.provider {
        Provider::Cpu => &[],
        Provider::Cuda => &[Provider::Cuda],
        Provider::TensorRt => &[Provider::TensorRt],
        Provider::Auto => &[Provider::TensorRt, Provider::Cuda],
    };
    let mut why = Vec::new();
    for &p in wanted {
        let compiled = (p == Provider::Cuda && cfg!(feature = "cuda"))
            || (p == Provider::TensorRt && cfg!(feature = "tensorrt"));
        if !compiled {
            continue;
        }
        match register_gpu(p, options, builder) {
            Registered::Yes(b) => return Ok((b, p)),
            Registered::Missing(b) => {
                why.push(format!(
                    "{}: not in the ONNX Runtime at {} (the CPU-only onnxruntime wheel has no GPU providers; use onnxruntime-gpu through ORT_DYLIB_PATH)",
                    p.name(),
                    library.display()
                ));
                builder = b;
            }
            Registered::Failed(e, b) => {
                why.push(format!("{}: {e}", p.name()));
                builder = b;
            }
        }
    }
    if options.provider != Provider::Cpu && !why.is_empty() {
        let msg = why.join("; ");
        if options.require_gpu {
            return Err(Error::Provider(format!("{msg} (require_gpu is set)")));
        }
        eprintln!("gridinfer: warning: {msg}; running on the CPU");
    }
    Ok((builder, Provider::Cpu))
}

/// Runs a contract-v1 model on one scan's layers, or a batch of scans, at a time. The input
/// and output tensors are made once per batch size and reused, so after the first call of a
/// batch size a call allocates no buffer of grid size.
pub struct Segmenter {
    session: Session,
    contract: Contract,
    /// The normalised input, `[batch, C, 501, 1001]`, rewritten per call.
    input: Vec<f32>,
    /// Per channel: for a `log1p` channel (observability, a count of rays) the normalised value
    /// of every whole count below [`COUNT_TABLE`], computed once by the same `apply` (the
    /// logarithm is most of the normalisation's cost); empty for the other channels.
    counts: Vec<Vec<f32>>,
    /// The batch size `input` and `options` are made for.
    batch: usize,
    /// Run options holding the preallocated `logits` output, `[batch, 12, 501, 1001]`.
    options: RunOptions<ort::session::HasSelectedOutputs>,
    provider: Provider,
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
    if logits.len() != batch * CLASSES * CELLS {
        return Err(Error::Model(format!(
            "the model returned {} logits for {batch} scans, not {batch} x 12 x 501 x 1001",
            logits.len()
        )));
    }
    Ok(f(logits))
}

fn port(name: &str, ty: &ValueType) -> Port {
    Port {
        name: name.to_string(),
        f32: ty.tensor_type() == Some(ort::value::TensorElementType::Float32),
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
        let rt = runtime()?;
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
        let counts: Vec<Vec<f32>> = contract
            .normalisation
            .iter()
            .map(|n| {
                if n.log1p {
                    (0..COUNT_TABLE).map(|k| n.apply(k as f32)).collect()
                } else {
                    Vec::new()
                }
            })
            .collect();
        Ok(Self {
            session,
            contract,
            input: vec![0.0; c * CELLS],
            counts,
            batch: 1,
            options: run_options(1)?,
            provider,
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
            self.options = run_options(batch)?;
            self.input
                .resize(batch * self.contract.inputs.len() * CELLS, 0.0);
            self.batch = batch;
        }
        Ok(())
    }

    /// Normalises the contract's channels of each scan of `batch` into the reused input
    /// buffer, scan after scan.
    fn prepare_batch(&mut self, batch: &[GridLayers<'_>]) -> Result<(), Error> {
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

    /// Normalises the contract's channels of `layers` into the reused input buffer (one scan).
    pub fn prepare(&mut self, layers: &GridLayers<'_>) -> Result<(), Error> {
        self.prepare_batch(std::slice::from_ref(layers))
    }

    /// Runs the model on the prepared input; `f` gets the logits, `[batch, 12, 501, 1001]`.
    pub fn run_prepared<R>(&mut self, f: impl FnOnce(&[f32]) -> R) -> Result<R, Error> {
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
}

/// Per cell, the softmax of its 12 logits (`logits` is `[12, CELLS]`) into `out` (`[12,
/// CELLS]`): `exp(l_k - max) / sum_j exp(l_j - max)`, in f32, block by block. A cell with a
/// NaN or infinite logit gets NaN probabilities. Allocates nothing.
pub fn softmax(logits: &[f32], out: &mut [f32]) {
    if logits.len() < CLASSES * CELLS || out.len() < CLASSES * CELLS {
        return;
    }
    softmax_cells(logits, out);
}

kernel! {
    /// The loop of [`softmax`], on buffers of the right length.
    fn softmax_cells / softmax_cells_generic(logits: &[f32], out: &mut [f32]) {
    let mut max = [0f32; ARGMAX_BLOCK];
    let mut sum = [0f32; ARGMAX_BLOCK];
    for s in (0..CELLS).step_by(ARGMAX_BLOCK) {
        let n = ARGMAX_BLOCK.min(CELLS - s);
        let (max, sum) = (&mut max[..n], &mut sum[..n]);
        max.copy_from_slice(&logits[s..s + n]);
        for k in 1..CLASSES {
            for (m, &v) in max.iter_mut().zip(&logits[k * CELLS + s..][..n]) {
                // A NaN anywhere makes the maximum NaN, and with it every probability.
                *m = if v > *m || v.is_nan() { v } else { *m };
            }
        }
        sum.fill(0.0);
        for k in 0..CLASSES {
            let dst = &mut out[k * CELLS + s..][..n];
            for (((d, &v), &m), t) in dst
                .iter_mut()
                .zip(&logits[k * CELLS + s..][..n])
                .zip(max.iter())
                .zip(sum.iter_mut())
            {
                *d = (v - m).exp();
                *t += *d;
            }
        }
        for k in 0..CLASSES {
            for (d, &t) in out[k * CELLS + s..][..n].iter_mut().zip(sum.iter()) {
                *d /= t;
            }
        }
    }
}
}

/// Cells per block of the argmax: its running best logit and class (16 KB) stay in L1 while the
/// 12 planes stream past, one pass over the logits.
const ARGMAX_BLOCK: usize = 2048;

kernel! {
    /// The argmax of every cell into `out` (`CELLS` values), block by block.
    fn argmax_cells / argmax_cells_generic(logits: &[f32], out: &mut [u8]) {
        let mut best = [0f32; ARGMAX_BLOCK];
        let mut class = [0u8; ARGMAX_BLOCK];
        for (i, o_blk) in out.chunks_mut(ARGMAX_BLOCK).enumerate() {
            let s = i * ARGMAX_BLOCK;
            let n = o_blk.len();
            let (best, class) = (&mut best[..n], &mut class[..n]);
            best.copy_from_slice(&logits[s..s + n]);
            class.fill(0);
            for k in 1..CLASSES {
                let plane = &logits[k * CELLS + s..k * CELLS + s + n];
                let id = k as u8;
                for ((b, c), &v) in best.iter_mut().zip(class.iter_mut()).zip(plane) {
                    // Greater, or the first NaN after numbers; a NaN already held stays.
                    let take = (v > *b) | (v.is_nan() & !b.is_nan());
                    *b = if take { v } else { *b };
                    *c = if take { id } else { *c };
                }
            }
            o_blk.copy_from_slice(class);
        }
    }
}

/// Per cell, the class with the largest of its 12 logits (`logits` is `[12, 501, 1001]`), ties
/// to the lower class id; a NaN logit wins over numbers, the first NaN over later ones (as
/// NumPy's `argmax`, which the training package uses). Writes `CELLS` values into `out`;
/// allocates nothing. Compiled for AVX2 too, taken where the CPU has it (see `kernel!`).
pub fn argmax(logits: &[f32], out: &mut [u8]) {
    let Some(out) = out.get_mut(..CELLS) else {
        return;
    };
    if logits.len() < CLASSES * CELLS {
        return;
    }
    argmax_cells(logits, out);
}

#[cfg(test)]
mod tests {
    use super::*;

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
