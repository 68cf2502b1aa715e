//! The instruction set of the two hot kernels (the pair-contact kernel and the body pass),
//! chosen at run time.
//!
//! The workspace builds for baseline x86-64 (SSE2). On a processor with AVX2 the two kernels
//! run a second copy of the same source compiled with AVX2 enabled: the VEX three-operand forms
//! replace most register copies (about 16 % fewer instructions on a 5 k-sphere snow scene).
//! FMA is *not* enabled and no `mul_add` is written, and Rust never contracts a·b + c by itself,
//! so every operation is the same IEEE operation on the same operands in the same order: both
//! copies give the same bits (test `same_bits_with_the_avx2_and_the_baseline_kernels`).
//!
//! Hand-written dispatch (one `is_x86_feature_detected!` per solver, a `match` per chunk) rather
//! than a crate such as `multiversion`: the choice must be a value the caller can override
//! (tests compare both paths in one process; `SNOWPEN_DEM_KERNELS=baseline` forces the
//! baseline), and the kernels are generic closures over the contact law, which a
//! per-function dispatcher does not fit.

/// Which compiled copy of the hot kernels a [`super::Solver`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelIsa {
    /// The baseline build (x86-64 SSE2, or whatever the build target is).
    Baseline,
    /// The copy compiled with AVX2 (x86-64 only, when the processor has it).
    Avx2,
}

/// Environment variable that forces the baseline kernels when set to `baseline`.
pub const KERNELS_ENV: &str = "SNOWPEN_DEM_KERNELS";

impl KernelIsa {
    /// True if this processor can run the kernels compiled for `self`.
    pub fn available(self) -> bool {
        match self {
            KernelIsa::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            KernelIsa::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            KernelIsa::Avx2 => false,
        }
    }

    /// The best available copy, unless [`KERNELS_ENV`] is `baseline`.
    pub fn detect() -> Self {
        let forced = std::env::var(KERNELS_ENV).is_ok_and(|v| v.eq_ignore_ascii_case("baseline"));
        if !forced && KernelIsa::Avx2.available() {
            KernelIsa::Avx2
        } else {
            KernelIsa::Baseline
        }
    }

    /// Lower-case name (`baseline`, `avx2`).
    pub fn name(self) -> &'static str {
        match self {
            KernelIsa::Baseline => "baseline",
            KernelIsa::Avx2 => "avx2",
        }
    }
}
