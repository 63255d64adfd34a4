//! Elementary functions on the model's step, where the C library's are the step's main cost.

use crate::Scalar;

/// Above this |x|, `tanh(x)` is ±1 in `f64` (1 − tanh(19.1) < 2⁻⁵⁴).
const SATURATED: Scalar = 20.0;

/// From this |x| up, `tanh(x) = 1 − 2u/(1 + u)` with `u = e^{−2|x|} ≤ 5.6·10⁻⁴` is taken as
/// `1 − 2u·(1 − u·(1 − u))`: the first term left out, `2u⁴`, is under 2·10⁻¹³, and there is
/// no division. As `u` only moves the result by `2u`, it needs only 10⁻⁹ of its own precision
/// ([`exp_coarse`]). The regularised frictions mostly sit here (a wheel at cruise speed: 4–10;
/// omni4's rolling resistance at cruise sits at 5, which is why the line is not drawn there).
const LARGE: Scalar = 3.75;

/// Below this |x| the series `x − x³/3 + 2x⁵/15 − 17x⁷/315` is used: its first term left out
/// is `62x⁹/2835`, under 10⁻²⁰ of x here. Above it `1 − 2/(e^{2x} + 1)` cancels at most
/// log₂(1/SMALL) ≈ 10 bits, a relative error under 10⁻¹² (the tolerance this function keeps).
const SMALL: Scalar = 1e-3;

/// `tanh(x)` within 10⁻¹² relative of the C library's (a few ulp for 0.25 ≤ |x| < 3.75, under
/// 3·10⁻¹³ from 3.75 up), cheaper than it on the regularised frictions of the model: an inlined
/// [`exp`] instead of `tanh`'s `expm1`, no division and a coarser `exp` from |x| = 3.75 up, a
/// short series near zero (a wheel not sliding sideways, a wheel at rest) and no call at all
/// once saturated (the speeds are often far past their regularising speed, where it is ±1).
#[inline(always)]
pub fn tanh(x: Scalar) -> Scalar {
    let a = x.abs();
    if a >= SATURATED {
        1.0_f64.copysign(x)
    } else if a >= LARGE {
        let u = exp_coarse(-2.0 * a);
        (1.0 - 2.0 * u * (1.0 - u * (1.0 - u))).copysign(x)
    } else if a >= SMALL {
        (1.0 - 2.0 / (exp(2.0 * a) + 1.0)).copysign(x)
    } else {
        let x2 = x * x;
        x * (1.0 - x2 * (1.0 / 3.0 - x2 * (2.0 / 15.0 - x2 * (17.0 / 315.0))))
    }
}

/// `e^x` for |x| ≤ 700, within an ulp of the C library's, inlined: the step calls it a few
/// times per wheel, and a library call (its wrapper, and the spilling of every register around
/// it) cost as much as the arithmetic. `x = (64k + j)·ln2/64 + r` with |r| ≤ ln2/128, so
/// `e^x = 2^k · 2^{j/64} · e^r`: the power of two is put in the exponent bits, `2^{j/64}` read
/// from a table (correctly rounded), and `e^r − 1` is its Taylor series to r⁵ (the term left out,
/// r⁶/720, is under 4·10⁻¹⁷). The rounding to the nearest `64k + j` adds and subtracts
/// 1.5·2⁵², so that it needs no `round` (a library call without SSE4.1).
#[inline(always)]
fn exp(x: Scalar) -> Scalar {
    let (nearest, k) = reduce(x);
    // ln2/64 in two parts: the first has 32 significant bits, so `nearest · LN2_64_HI` is exact.
    let r = (x - nearest * LN2_64_HI) - nearest * LN2_64_LO;
    let r2 = r * r;
    let expm1_r = r + r2 * ((0.5 + r * (1.0 / 6.0)) + r2 * (1.0 / 24.0 + r * (1.0 / 120.0)));
    rebuild(k, expm1_r)
}

/// The integer `64k + j` nearest `x·64/ln2`, as a float and as an integer.
#[inline(always)]
fn reduce(x: Scalar) -> (Scalar, i32) {
    const SHIFT: Scalar = 6_755_399_441_055_744.0;
    let shifted = x * INV_LN2_64 + SHIFT;
    // The integer is the low bits of the shifted value's mantissa (two's complement).
    (shifted - SHIFT, shifted.to_bits() as i32)
}

/// `2^k · 2^{j/64} · (1 + expm1_r)` for the integer `64k + j` of [`reduce`].
#[inline(always)]
fn rebuild(k: i32, expm1_r: Scalar) -> Scalar {
    let t = Scalar::from_bits(EXP_TABLE_BITS[(k & 63) as usize]);
    let scale = Scalar::from_bits((((k >> 6) + 1023) as u64) << 52);
    (t + t * expm1_r) * scale
}

/// `e^x` for −40 ≤ x ≤ −7.5 within 4·10⁻¹¹ relative: [`exp`]'s reduction with `ln2/64` in one
/// part (`64k + j` is at most 3 700 here, so the rounding of `(64k + j)·ln2/64` is under
/// 10⁻¹⁴ of `r`'s range) and `e^r − 1` to r³ (the term left out, r⁴/24, is under 4·10⁻¹¹).
/// [`tanh`] calls it where a relative error of 10⁻⁹ would still do.
#[inline(always)]
fn exp_coarse(x: Scalar) -> Scalar {
    let (nearest, k) = reduce(x);
    let r = x - nearest * LN2_64;
    rebuild(k, r + r * r * (0.5 + r * (1.0 / 6.0)))
}

/// `2^{j/64}` for j = 0…63, correctly rounded (from 60-digit decimal arithmetic), as bits.
#[rustfmt::skip]
const EXP_TABLE_BITS: [u64; 64] = [
    0x3ff0000000000000, 0x3ff02c9a3e778061, 0x3ff059b0d3158574, 0x3ff0874518759bc8,
    0x3ff0b5586cf9890f, 0x3ff0e3ec32d3d1a2, 0x3ff11301d0125b51, 0x3ff1429aaea92de0,
    0x3ff172b83c7d517b, 0x3ff1a35beb6fcb75, 0x3ff1d4873168b9aa, 0x3ff2063b88628cd6,
    0x3ff2387a6e756238, 0x3ff26b4565e27cdd, 0x3ff29e9df51fdee1, 0x3ff2d285a6e4030b,
    0x3ff306fe0a31b715, 0x3ff33c08b26416ff, 0x3ff371a7373aa9cb, 0x3ff3a7db34e59ff7,
    0x3ff3dea64c123422, 0x3ff4160a21f72e2a, 0x3ff44e086061892d, 0x3ff486a2b5c13cd0,
    0x3ff4bfdad5362a27, 0x3ff4f9b2769d2ca7, 0x3ff5342b569d4f82, 0x3ff56f4736b527da,
    0x3ff5ab07dd485429, 0x3ff5e76f15ad2148, 0x3ff6247eb03a5585, 0x3ff6623882552225,
    0x3ff6a09e667f3bcd, 0x3ff6dfb23c651a2f, 0x3ff71f75e8ec5f74, 0x3ff75feb564267c9,
    0x3ff7a11473eb0187, 0x3ff7e2f336cf4e62, 0x3ff82589994cce13, 0x3ff868d99b4492ed,
    0x3ff8ace5422aa0db, 0x3ff8f1ae99157736, 0x3ff93737b0cdc5e5, 0x3ff97d829fde4e50,
    0x3ff9c49182a3f090, 0x3ffa0c667b5de565, 0x3ffa5503b23e255d, 0x3ffa9e6b5579fdbf,
    0x3ffae89f995ad3ad, 0x3ffb33a2b84f15fb, 0x3ffb7f76f2fb5e47, 0x3ffbcc1e904bc1d2,
    0x3ffc199bdd85529c, 0x3ffc67f12e57d14b, 0x3ffcb720dcef9069, 0x3ffd072d4a07897c,
    0x3ffd5818dcfba487, 0x3ffda9e603db3285, 0x3ffdfc97337b9b5f, 0x3ffe502ee78b3ff6,
    0x3ffea4afa2a490da, 0x3ffefa1bee615a27, 0x3fff50765b6e4540, 0x3fffa7c1819e90d8,
];
/// ln2/64, its first 32 significant bits.
const LN2_64_HI: f64 = 0.010830424695086549;
/// ln2/64 − [`LN2_64_HI`].
const LN2_64_LO: f64 = 1.162596423439437e-12;
/// ln2/64.
const LN2_64: f64 = LN2_64_HI + LN2_64_LO;
/// 64/ln2.
const INV_LN2_64: f64 = 92.33248261689366;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_is_the_c_library_s_within_1e_12() {
        let worst_over = |from: Scalar, to: Scalar, n: i32| -> Scalar {
            let mut worst: Scalar = 0.0;
            for k in -n..=n {
                let x = k as Scalar * (to / n as Scalar);
                let (fast, exact) = (tanh(x), x.tanh());
                if x.abs() < from {
                    continue;
                }
                if exact != 0.0 {
                    worst = worst.max(((fast - exact) / exact).abs());
                } else {
                    assert_eq!(fast, 0.0);
                }
            }
            worst
        };
        // −24.4 … 24.4 across every threshold; the cancellation's worst is just above SMALL.
        let everywhere = worst_over(0.0, 24.4, 400_000);
        assert!(everywhere < 1e-12, "worst relative error {everywhere:e}");
        let near_small = worst_over(0.0, 4.0 * SMALL, 400_000);
        assert!(near_small < 1e-12, "worst relative error {near_small:e}");
        // From a quarter to LARGE, a few ulp; from LARGE up, the terms left out.
        let middle = worst_over(0.25, LARGE * (1.0 - 1e-16), 400_000);
        assert!(middle < 1e-15, "worst relative error {middle:e}");
        let large = worst_over(LARGE, 24.4, 400_000);
        assert!(large < 3e-13, "worst relative error {large:e}");
        for x in [
            SMALL,
            0.999 * SMALL,
            LARGE,
            LARGE * (1.0 - 1e-16),
            SATURATED,
            19.0,
            1e-300,
            5e-324,
            1e300,
        ] {
            assert!(((tanh(x) - x.tanh()) / x.tanh()).abs() < 1e-12, "{x:e}");
            assert_eq!(tanh(-x), -tanh(x));
        }
        assert_eq!(tanh(0.0), 0.0);
        assert!(tanh(Scalar::NAN).is_nan());
        assert_eq!(tanh(Scalar::INFINITY), 1.0);
    }

    #[test]
    fn the_coarse_exp_is_within_4e_11_where_tanh_uses_it() {
        let n = 400_000;
        let mut worst: Scalar = 0.0;
        for k in 0..=n {
            let x = -7.5 - 32.5 * k as Scalar / n as Scalar;
            worst = worst.max(((exp_coarse(x) - x.exp()) / x.exp()).abs());
        }
        assert!(worst < 4e-11, "worst relative error {worst:e}");
        // Coarser than exp, but not by more than it needs to be.
        assert!(worst > 1e-13, "worst relative error {worst:e}");
    }

    #[test]
    fn exp_is_the_c_library_s_within_an_ulp() {
        let ulps = |x: Scalar| ((exp(x) - x.exp()) / x.exp()).abs() / Scalar::EPSILON;
        let n = 400_000;
        // Where tanh uses it (±40), densely, then out to ±700.
        let mut worst: Scalar = 0.0;
        for k in -n..=n {
            let x = k as Scalar * (41.0 / n as Scalar) + 1e-9 * (k % 97) as Scalar;
            worst = worst.max(ulps(x));
        }
        assert!(worst <= 1.0, "worst {worst} ulp");
        for k in -1000..=1000 {
            let x = k as Scalar * 0.7 + 0.123;
            assert!(ulps(x) <= 1.0, "{x}: {} vs {}", exp(x), x.exp());
        }
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert!(exp(Scalar::NAN).is_nan());
    }
}
