//! Sines and cosines of all joint angles at once, in lanes that vectorise on plain x86-64
//! (SSE2) and every other target.
//!
//! The algorithm is Agner Fog's vector class library's `sincos` (Cephes coefficients, a
//! three-part Cody-Waite reduction by π/2, the same as the `wide` crate's `f64x4::sin_cos`),
//! written over `[f64; LANES]` arrays with the quadrant taken from the mantissa of a
//! magic-number rounding and the sign and swap done on the bits: no float-to-int conversion and
//! no lane comparison, which the `wide` crate emulates lane by lane without SSE4. On x86-64
//! CPUs with AVX2 the kernel runs from a second, AVX2 build of the same code (four lanes per
//! instruction), chosen at run time; the timings that chose it are in `docs/benchmarks.md`. A
//! fixed sequence of IEEE
//! operations without fused multiply-adds: the same bits on every platform and either build
//! (a test compares them).
//!
//! Angles beyond [`REDUCTION_LIMIT`] (and NaN or infinity) are handed to the C library.

// The coefficients keep Cephes' published digits (more than a double holds) verbatim.
#![allow(clippy::excessive_precision)]

/// Lanes per pass: one pass covers an arm of up to 8 joints.
pub(crate) const LANES: usize = 8;

/// Largest `|x|` the three-part reduction handles to within a few ulp (1e5 rad, 16 000 turns of
/// a continuous joint); larger angles use the C library's full-precision reduction.
pub(crate) const REDUCTION_LIMIT: f64 = 1.0e5;

const P0_SIN: f64 = -1.666_666_666_666_663_072_95E-1;
const P1_SIN: f64 = 8.333_333_333_322_118_588_78E-3;
const P2_SIN: f64 = -1.984_126_982_958_953_859_96E-4;
const P3_SIN: f64 = 2.755_731_362_138_572_452_13E-6;
const P4_SIN: f64 = -2.505_074_776_285_780_728_66E-8;
const P5_SIN: f64 = 1.589_623_015_765_465_680_60E-10;

const P0_COS: f64 = 4.166_666_666_666_659_292_18E-2;
const P1_COS: f64 = -1.388_888_888_887_305_641_16E-3;
const P2_COS: f64 = 2.480_158_728_885_170_453_48E-5;
const P3_COS: f64 = -2.755_731_417_929_673_881_12E-7;
const P4_COS: f64 = 2.087_570_084_197_473_167_78E-9;
const P5_COS: f64 = -1.135_853_652_138_768_173_00E-11;

/// π/2 in three parts; the first two have short mantissas so that `y · DP1` and `y · DP2` are
/// exact for the quotients below the reduction limit.
const DP1: f64 = 7.853_981_554_508_209_228_515_625E-1 * 2.0;
const DP2: f64 = 7.946_627_356_147_928_367_14E-9 * 2.0;
const DP3: f64 = 3.061_616_997_868_382_943_07E-17 * 2.0;

/// `1.5 · 2^52`: adding it rounds to the nearest integer and leaves that integer in the low
/// mantissa bits.
const MAGIC: f64 = 6_755_399_441_055_744.0;
const SIGN: u64 = 1 << 63;

/// `sin x[k]` into `s[k]` and `cos x[k]` into `c[k]` for every lane.
#[inline(always)]
pub(crate) fn sin_cos_lanes(x: &[f64; LANES], s: &mut [f64; LANES], c: &mut [f64; LANES]) {
    for k in 0..LANES {
        let xa = x[k].abs();
        let t = xa * std::f64::consts::FRAC_2_PI + MAGIC;
        let quadrant = t.to_bits();
        let y = t - MAGIC;
        let r = ((xa - y * DP1) - y * DP2) - y * DP3;
        let r2 = r * r;
        let ps =
            P0_SIN + r2 * (P1_SIN + r2 * (P2_SIN + r2 * (P3_SIN + r2 * (P4_SIN + r2 * P5_SIN))));
        let pc =
            P0_COS + r2 * (P1_COS + r2 * (P2_COS + r2 * (P3_COS + r2 * (P4_COS + r2 * P5_COS))));
        let sin_r = (r * r2 * ps + r).to_bits();
        let cos_r = (r2 * r2 * pc + (1.0 - 0.5 * r2)).to_bits();
        // Odd quadrants swap sine and cosine; quadrants 2-3 negate the sine, 1-2 the cosine.
        let swap = (quadrant & 1).wrapping_neg();
        let sin_bits = (cos_r & swap) | (sin_r & !swap);
        let cos_bits = (sin_r & swap) | (cos_r & !swap);
        let sin_sign = ((quadrant << 62) ^ x[k].to_bits()) & SIGN;
        let cos_sign = (quadrant.wrapping_add(1) << 62) & SIGN;
        s[k] = f64::from_bits(sin_bits ^ sin_sign);
        c[k] = f64::from_bits(cos_bits ^ cos_sign);
    }
    // One vector comparison for all lanes (`!(a <= b)` also catches NaN); the rare fix-up is
    // out of line.
    let mut beyond = false;
    for v in x {
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        let out_of_range = !(v.abs() <= REDUCTION_LIMIT);
        beyond |= out_of_range;
    }
    if beyond {
        libm_fix_up(x, s, c);
    }
}

/// Lanes beyond the reduction limit (or NaN, infinite) through the C library.
#[cold]
#[inline(never)]
fn libm_fix_up(x: &[f64; LANES], s: &mut [f64; LANES], c: &mut [f64; LANES]) {
    for k in 0..LANES {
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(x[k].abs() <= REDUCTION_LIMIT) {
            (s[k], c[k]) = x[k].sin_cos();
        }
    }
}

/// [`sin_cos_lanes`], compiled for AVX2 when the CPU has it (four lanes per instruction
/// instead of two; no FMA, so the same bits).
#[inline]
fn sin_cos_lanes_dispatch(x: &[f64; LANES], s: &mut [f64; LANES], c: &mut [f64; LANES]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        #[allow(unsafe_code)]
        unsafe {
            sin_cos_lanes_avx2(x, s, c)
        };
        return;
    }
    sin_cos_lanes(x, s, c);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,avx2")]
fn sin_cos_lanes_avx2(x: &[f64; LANES], s: &mut [f64; LANES], c: &mut [f64; LANES]) {
    sin_cos_lanes(x, s, c);
}

/// Lanes needed for `n` angles: `n` rounded up to whole passes.
pub(crate) fn padded_len(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// `sin q_i` into `sin[i]` and `cos q_i` into `cos[i]`, [`LANES`] at a time, straight into the
/// caller's buffers of [`padded_len`] entries (lanes past `q.len()` get `sin 0`, `cos 0`).
#[inline]
pub(crate) fn sin_cos_padded(q: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    debug_assert!(sin.len() == padded_len(q.len()) && cos.len() == sin.len());
    for ((qc, sc), cc) in q
        .chunks(LANES)
        .zip(sin.chunks_exact_mut(LANES))
        .zip(cos.chunks_exact_mut(LANES))
    {
        let mut x = [0.0; LANES];
        x[..qc.len()].copy_from_slice(qc);
        if let (Ok(s), Ok(c)) = (
            <&mut [f64; LANES]>::try_from(sc),
            <&mut [f64; LANES]>::try_from(cc),
        ) {
            sin_cos_lanes_dispatch(&x, s, c);
        }
    }
}

/// `(sin q_i, cos q_i)` of every angle, [`LANES`] at a time.
#[cfg(test)]
pub(crate) fn sin_cos_all(q: &[f64], out: &mut [(f64, f64)]) {
    let mut sin = vec![0.0; padded_len(q.len())];
    let mut cos = sin.clone();
    sin_cos_padded(q, &mut sin, &mut cos);
    for (o, (&s, &c)) in out.iter_mut().zip(sin.iter().zip(&cos)) {
        *o = (s, c);
    }
}

#[cfg(test)]
mod tests {
    use super::{LANES, REDUCTION_LIMIT, sin_cos_all, sin_cos_lanes};

    fn check(q: &[f64], ulps: f64) {
        let mut out = vec![(0.0, 0.0); q.len()];
        sin_cos_all(q, &mut out);
        for (&x, &(s, c)) in q.iter().zip(&out) {
            let (s0, c0) = x.sin_cos();
            if x.is_nan() || x.is_infinite() {
                assert!(s.is_nan() && c.is_nan(), "sin_cos({x}) = ({s}, {c})");
                continue;
            }
            assert!(
                (s - s0).abs() <= ulps * f64::EPSILON,
                "sin({x}) = {s}, libm {s0}"
            );
            assert!(
                (c - c0).abs() <= ulps * f64::EPSILON,
                "cos({x}) = {c}, libm {c0}"
            );
        }
    }

    /// Within 2 ulp (of 1) of libm over every joint range, at the quadrant boundaries and up to
    /// the reduction limit; beyond it, NaN and infinity exactly as libm.
    #[test]
    fn sin_cos_matches_libm() {
        let quarter = std::f64::consts::FRAC_PI_4;
        let mut q: Vec<f64> = (-40_000..=40_000)
            .map(|k| k as f64 * 1.0e-4 * 4.0 * quarter)
            .collect();
        for k in -16..=16 {
            let b = k as f64 * quarter;
            q.extend([b, b.next_up(), b.next_down()]);
        }
        q.extend((0..20_000).map(|k| (k as f64 * 0.618_033_988_749_895).sin() * REDUCTION_LIMIT));
        check(&q, 2.0);
        check(
            &[
                1e6,
                -3e9,
                1e300,
                f64::NAN,
                f64::INFINITY,
                f64::NEG_INFINITY,
                -1e5,
                1e5,
            ],
            1.0,
        );
    }

    /// The AVX2 build of the kernel (used when the CPU has it) gives the same bits as the
    /// SSE2 one: no fused multiply-adds, the same IEEE operations.
    #[test]
    fn avx2_and_sse2_paths_agree_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            for k in 0..2_000 {
                let x: [f64; LANES] =
                    std::array::from_fn(|l| ((k * LANES + l) as f64 * 0.754_877_666).sin() * 7.0);
                let (mut s1, mut c1, mut s2, mut c2) =
                    ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
                sin_cos_lanes(&x, &mut s1, &mut c1);
                // SAFETY: the CPU supports AVX2 (checked above).
                #[allow(unsafe_code)]
                unsafe {
                    super::sin_cos_lanes_avx2(&x, &mut s2, &mut c2)
                };
                for l in 0..LANES {
                    assert_eq!(s1[l].to_bits(), s2[l].to_bits(), "sin({})", x[l]);
                    assert_eq!(c1[l].to_bits(), c2[l].to_bits(), "cos({})", x[l]);
                }
            }
        }
    }

    /// Signed zeros, tiny angles and a chunk shorter than the lanes (n = 7) are exact.
    #[test]
    fn zeros_tiny_and_short_chunks() {
        let q = [0.0, -0.0, 1e-300, -1e-300, f64::MIN_POSITIVE, 0.3, -0.7];
        let mut out = [(9.0, 9.0); 7];
        sin_cos_all(&q, &mut out);
        assert_eq!(out[0].0.to_bits(), 0.0f64.to_bits());
        assert_eq!(out[1].0.to_bits(), (-0.0f64).to_bits());
        assert_eq!(
            (out[2].0, out[3].0, out[4].0),
            (1e-300, -1e-300, f64::MIN_POSITIVE)
        );
        assert!(out[..5].iter().all(|&(_, c)| c == 1.0));
        for (&x, &(s, c)) in q.iter().zip(&out).skip(5) {
            assert!((s - x.sin()).abs() < 2e-16 && (c - x.cos()).abs() < 2e-16);
        }
        // 17 joints: two full passes and a third with one lane.
        let q: Vec<f64> = (0..17).map(|k| 0.37 * k as f64 - 3.0).collect();
        let mut out = vec![(9.0, 9.0); 17];
        sin_cos_all(&q, &mut out);
        for (&x, &(s, c)) in q.iter().zip(&out) {
            assert!((s - x.sin()).abs() < 4e-16 && (c - x.cos()).abs() < 4e-16);
        }
    }
}
