//! A second copy of the hot loops of both modes, compiled for AVX2, for callers to choose at run
//! time.
//!
//! A build for the x86-64 baseline (what `cargo build --release` and distribution packages make)
//! compiles every loop for SSE2 only. The polar mode's loops (the sparse layers, the ray ends, the
//! suffix pass and the remap) run about 40 % fewer instructions with AVX2, FMA and BMI1/2, as `-C
//! target-cpu=native` builds them; exact mode's (the azimuth sort and the ray walk) fewer too. On
//! x86-64 each of them therefore exists twice: as written, and as a `_avx2` copy with
//! `#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]` (`with_avx2_copy!`, below), up
//! to [`OwnedMapper::compute_avx2`](crate::OwnedMapper::compute_avx2),
//! [`GridMapper::compute_polar_avx2`](crate::GridMapper::compute_polar_avx2) and
//! [`GridMapper::compute_exact_avx2`](crate::GridMapper::compute_exact_avx2). Calling one of those
//! from code compiled without the features is `unsafe` (the CPU must have them), and gridcore has
//! no `unsafe` code: the std-side callers (the `semgrid` crate's mapper and the C ABI) check
//! [`avx2_available`] and make the call. Both copies compute the same bits: no fused multiply-add
//! is formed from a separate multiplication and addition (Rust does not contract floating-point
//! operations), and nothing else depends on the instruction set.

/// The target features of the `_avx2` copies, as `#[target_feature(enable = ..)]` takes them.
pub const AVX2_FEATURES: &str = "avx2,fma,bmi1,bmi2,lzcnt,popcnt";

/// Defines a function as written and, on x86-64, a copy of it under a second name compiled
/// with [`AVX2_FEATURES`] (a safe `#[target_feature]` function: callable without `unsafe`
/// from the other copies, with `unsafe` from anywhere else). In a build for a CPU with
/// AVX-512 (`-C target-cpu=native` on one), whose code needs it anyway, the copies also list
/// `avx512f`, so that they can call exact mode's eight-lane groups (`exact::group`); every
/// `_avx2` function elsewhere does the same. Closures in its body are
/// compiled with the features too; functions it calls are only where they are inlined (mark
/// them `#[inline(always)]`, or give them a copy of their own and call that from the copy).
macro_rules! with_avx2_copy {
    ($(#[$m:meta])* $v:vis fn $name:ident | $avx2:ident $($rest:tt)*) => {
        $(#[$m])*
        $v fn $name $($rest)*

        $(#[$m])*
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
        #[cfg_attr(target_feature = "avx512f", target_feature(enable = "avx512f"))]
        $v fn $avx2 $($rest)*
    };
}

/// Whether this CPU runs the `_avx2` copies ([`AVX2_FEATURES`]), and the environment does not
/// turn them off: `GRIDCORE_NO_AVX2` set (to anything) makes it false, to compare the two or
/// to rule the copies out when looking for a fault. Found out on the first call and kept for
/// the process (so that later calls neither read the environment nor allocate); false on
/// other architectures.
#[cfg(feature = "std")]
pub fn avx2_available() -> bool {
    static AVAILABLE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AVAILABLE.get_or_init(|| std::env::var_os("GRIDCORE_NO_AVX2").is_none() && cpu_has_avx2())
}

#[cfg(all(feature = "std", target_arch = "x86_64"))]
fn cpu_has_avx2() -> bool {
    std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
        && std::is_x86_feature_detected!("bmi1")
        && std::is_x86_feature_detected!("bmi2")
        && std::is_x86_feature_detected!("lzcnt")
        && std::is_x86_feature_detected!("popcnt")
}

#[cfg(all(feature = "std", not(target_arch = "x86_64")))]
fn cpu_has_avx2() -> bool {
    false
}
