//! A group's f64 lanes ([`super::group`]): four in one AVX2 vector, a set of them as a vector
//! mask. A build for a CPU with AVX-512 takes `lanes512.rs` instead: eight lanes, the same
//! operations, the same bits lane by lane.
//!
//! (Eight lanes in two AVX2 vectors ran more instructions than four in one: the group's
//! vectors no longer fit the 16 registers. `docs/performance-log.md`, "Groups across
//! corners".)

use core::arch::x86_64::{
    __m256d, _mm256_add_pd, _mm256_blendv_pd, _mm256_castpd256_pd128, _mm256_castsi256_pd,
    _mm256_cmp_pd, _mm256_cvtpd_ps, _mm256_extractf128_pd, _mm256_max_pd, _mm256_min_pd,
    _mm256_movemask_pd, _mm256_mul_pd, _mm256_or_pd, _mm256_set1_pd, _mm256_setr_epi64x,
    _mm256_setr_pd, _mm_cvtsd_f64, _mm_cvtss_f32, _mm_min_ps, _mm_min_ss, _mm_movehl_ps,
    _mm_shuffle_ps, _mm_unpackhi_pd, _CMP_LT_OQ,
};

/// Lanes in a group: the f64 lanes of an AVX2 vector.
pub(super) const LANES: usize = 4;

/// [`LANES`] f64 values.
#[derive(Clone, Copy)]
pub(super) struct F64s(__m256d);

/// A set of lanes: all bits set in a lane that is in it.
#[derive(Clone, Copy)]
pub(super) struct Mask(__m256d);

impl F64s {
    /// `v` in every lane.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn splat(v: f64) -> Self {
        Self(_mm256_set1_pd(v))
    }

    /// `f(l)` in lane `l`.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn from_fn(f: impl Fn(usize) -> f64) -> Self {
        Self(_mm256_setr_pd(f(0), f(1), f(2), f(3)))
    }

    /// Lane by lane `self + o`.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn add(self, o: Self) -> Self {
        Self(_mm256_add_pd(self.0, o.0))
    }

    /// Lane by lane `self * o`.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn mul(self, o: Self) -> Self {
        Self(_mm256_mul_pd(self.0, o.0))
    }

    /// Lane by lane the smaller of `self` and `o` (`o` where neither is less).
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn min(self, o: Self) -> Self {
        Self(_mm256_min_pd(self.0, o.0))
    }

    /// Lane by lane the larger of `self` and `o` (`o` where neither is greater).
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn max(self, o: Self) -> Self {
        Self(_mm256_max_pd(self.0, o.0))
    }

    /// The lanes where `self < o`.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn lt(self, o: Self) -> Mask {
        Mask(_mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0))
    }

    /// Lane by lane `o` where `mask` has the lane, else `self`.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn select(self, o: Self, mask: Mask) -> Self {
        Self(_mm256_blendv_pd(self.0, o.0, mask.0))
    }

    /// The lowest of the lanes, each rounded to f32, taken as the walk takes them.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn lowest_f32(self) -> f32 {
        let h = _mm256_cvtpd_ps(self.0);
        // `minps` keeps its second operand unless the first is less: the walk's comparison.
        let m = _mm_min_ps(h, _mm_movehl_ps(h, h));
        _mm_cvtss_f32(_mm_min_ss(m, _mm_shuffle_ps::<0b01>(m, m)))
    }

    /// The lanes, lowest first.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn to_array(self) -> [f64; LANES] {
        let (lo, hi) = (
            _mm256_castpd256_pd128(self.0),
            _mm256_extractf128_pd::<1>(self.0),
        );
        [
            _mm_cvtsd_f64(lo),
            _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo)),
            _mm_cvtsd_f64(hi),
            _mm_cvtsd_f64(_mm_unpackhi_pd(hi, hi)),
        ]
    }
}

impl Mask {
    /// The lanes `m` (bit `l` for lane `l`; those beyond [`LANES`] left out).
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn from_bits(m: u32) -> Self {
        let lane = |l: usize| -i64::from(m & (1 << l) != 0);
        let v = _mm256_setr_epi64x(lane(0), lane(1), lane(2), lane(3));
        Self(_mm256_castsi256_pd(v))
    }

    /// The lanes, as bits (bit `l` for lane `l`).
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn bits(self) -> u32 {
        _mm256_movemask_pd(self.0) as u32
    }

    /// The lanes of `self` and those of `o`.
    #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
    #[inline]
    pub(super) fn or(self, o: Self) -> Self {
        Self(_mm256_or_pd(self.0, o.0))
    }
}
