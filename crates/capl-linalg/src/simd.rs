//! Clearing the upper SIMD register state that faer's matrix-product kernels leave behind.
//!
//! faer 0.24 multiplies larger matrices with generated AVX2/AVX-512 assembly
//! (`private-gemm-x86`) that returns without `vzeroupper`. Until the upper register halves
//! are cleared, every call into the C math library pays an SSE/AVX state-transition penalty,
//! and the state survives context switches: glibc's `exp`, `sin_cos` and `atan2` become about
//! ten times slower until the thread runs `vzeroupper` (`docs/benchmarks.md`). Receptive-field weights, forward kinematics and the controller step are built
//! on those calls, so they clear the state on entry, and the kernels of this crate clear it
//! before returning.

/// Clears the upper halves of the vector registers (`vzeroupper`) on x86-64 CPUs with AVX; a
/// no-op elsewhere. About one cycle, so hot paths that call `exp`, `sin` or `cos` call it on
/// entry (see the module docs for why).
#[inline]
pub fn clear_upper_simd_state() {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            zero_upper();
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[inline]
fn zero_upper() {
    // `_mm256_zeroupper` only zeroes register state the compiler does not rely on across
    // the call; it is safe inside a function with `avx` enabled.
    #[target_feature(enable = "avx")]
    fn vzeroupper() {
        std::arch::x86_64::_mm256_zeroupper();
    }
    // SAFETY: the caller checked at run time that the CPU supports AVX.
    unsafe { vzeroupper() }
}

/// Clears the upper SIMD state when dropped: the first statement of a kernel that runs faer
/// products, so the state is clean on every return path.
pub(crate) struct ClearOnDrop;

impl Drop for ClearOnDrop {
    #[inline]
    fn drop(&mut self) {
        clear_upper_simd_state();
    }
}
