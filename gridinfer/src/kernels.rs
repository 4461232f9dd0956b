//! The CPU kernels around a model run: the argmax and the softmax over the 12 logit planes, and
//! the `kernel!` macro that compiles a loop twice (for the build's target and for AVX2) and
//! picks one at run time.

use gridcore::{CELLS, CLASSES};

/// Defines a function whose body is compiled twice: as the build targets (for any x86-64: SSE2)
/// and for AVX2, which runs where this CPU has it (checked at run time; the check is one cached
/// load). The loops below vectorise only with AVX2's blends, gathers and wider registers (the
/// argmax runs about 9x faster with them). Both versions are the
/// same Rust code and give the same bits (no fused multiply-add or reassociation is enabled,
/// only wider vectors of the same operations).
/// `[vis] fn name / generic (args) body` defines `generic` (the body, for the build's target) and
/// `name`, which runs the AVX2 version where it can.
macro_rules! kernel {
    ($(#[$m:meta])* $vis:vis fn $name:ident / $generic:ident($($a:ident: $t:ty),*) $body:block) => {
        #[inline(always)]
        $vis fn $generic($($a: $t),*) $body

        $(#[$m])*
        $vis fn $name($($a: $t),*) {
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
    pub(crate) fn softmax_cells / softmax_cells_generic(logits: &[f32], out: &mut [f32]) {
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
    pub(crate) fn argmax_cells / argmax_cells_generic(logits: &[f32], out: &mut [u8]) {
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
