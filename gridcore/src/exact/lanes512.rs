//! A group's f64 lanes ([`super::group`]) in a build for a CPU with AVX-512 (`-C
//! target-cpu=native` on one, or `-C target-feature=+avx512f`): eight in one vector, a set
//! of them in a mask register. The same operations as the AVX2 lanes (`lanes.rs`), the same
//! bits lane by lane.

use core::arch::x86_64::{
    __m512d, __mmask8, _mm256_castpd256_pd128, _mm256_castps256_ps128, _mm256_extractf128_pd,
    _mm256_extractf128_ps, _mm512_add_pd, _mm512_cmp_pd_mask, _mm512_cvtpd_ps,
    _mm512_extractf64x4_pd, _mm512_mask_blend_pd, _mm512_max_pd, _mm512_min_pd, _mm512_mul_pd,
    _mm512_set1_pd, _mm512_setr_pd, _mm_cvtsd_f64, _mm_cvtss_f32, _mm_min_ps, _mm_min_ss,
    _mm_movehl_ps, _mm_shuffle_ps, _mm_unpackhi_pd, _CMP_LT_OQ,
};

/// Lanes in a group: the f64 lanes of an AVX-512 vector.
pub(super) const LANES: usize = 8;

/// [`LANES`] f64 values.
#[derive(Clone, Copy)]
pub(super) struct F64s(__m512d);

/// A set of lanes (bit `l` for lane `l`).
#[derive(Clone, Copy)]
pub(super) struct Mask(__mmask8);

impl F64s {
    /// `v` in every lane.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn splat(v: f64) -> Self {
        Self(_mm512_set1_pd(v))
    }

    /// `f(l)` in lane `l`.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn from_fn(f: impl Fn(usize) -> f64) -> Self {
        Self(_mm512_setr_pd(
            f(0),
            f(1),
            f(2),
            f(3),
            f(4),
            f(5),
            f(6),
            f(7),
        ))
    }

    /// Lane by lane `self + o`.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn add(self, o: Self) -> Self {
        Self(_mm512_add_pd(self.0, o.0))
    }

    /// Lane by lane `self * o`.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn mul(self, o: Self) -> Self {
        Self(_mm512_mul_pd(self.0, o.0))
    }

    /// Lane by lane the smaller of `self` and `o` (`o` where neither is less).
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn min(self, o: Self) -> Self {
        Self(_mm512_min_pd(self.0, o.0))
    }

    /// Lane by lane the larger of `self` and `o` (`o` where neither is greater).
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn max(self, o: Self) -> Self {
        Self(_mm512_max_pd(self.0, o.0))
    }

    /// The lanes where `self < o`.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn lt(self, o: Self) -> Mask {
        Mask(_mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, o.0))
    }

    /// Lane by lane `o` where `mask` has the lane, else `self`.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn select(self, o: Self, mask: Mask) -> Self {
        Self(_mm512_mask_blend_pd(mask.0, self.0, o.0))
    }

    /// The lowest of the lanes, each rounded to f32, taken as the walk takes them.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn lowest_f32(self) -> f32 {
        let h = _mm512_cvtpd_ps(self.0);
        // `minps` keeps its second operand unless the first is less: the walk's comparison.
        let m = _mm_min_ps(_mm256_extractf128_ps::<1>(h), _mm256_castps256_ps128(h));
        let m = _mm_min_ps(m, _mm_movehl_ps(m, m));
        _mm_cvtss_f32(_mm_min_ss(m, _mm_shuffle_ps::<0b01>(m, m)))
    }

    /// The lanes, lowest first.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn to_array(self) -> [f64; LANES] {
        let mut out = [0.0; LANES];
        let halves = [
            _mm512_extractf64x4_pd::<0>(self.0),
            _mm512_extractf64x4_pd::<1>(self.0),
        ];
        for (h, v) in halves.into_iter().enumerate() {
            let (lo, hi) = (_mm256_castpd256_pd128(v), _mm256_extractf128_pd::<1>(v));
            out[4 * h] = _mm_cvtsd_f64(lo);
            out[4 * h + 1] = _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo));
            out[4 * h + 2] = _mm_cvtsd_f64(hi);
            out[4 * h + 3] = _mm_cvtsd_f64(_mm_unpackhi_pd(hi, hi));
        }
        out
    }
}

impl Mask {
    /// The lanes `m` (bit `l` for lane `l`; those beyond [`LANES`] left out).
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn from_bits(m: u32) -> Self {
        Self(m as __mmask8)
    }

    /// The lanes, as bits (bit `l` for lane `l`).
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn bits(self) -> u32 {
        u32::from(self.0)
    }

    /// The lanes of `self` and those of `o`.
    #[target_feature(enable = "avx512f,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn or(self, o: Self) -> Self {
        Self(self.0 | o.0)
    }
}
