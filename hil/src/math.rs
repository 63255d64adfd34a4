//! Elementary functions on the model's step, where the C library's are the step's main cost.

use crate::Scalar;

/// Above this |x|, `tanh(x)` is ±1 in `f64` (1 − tanh(19.1) < 2⁻⁵⁴).
const SATURATED: Scalar = 20.0;

/// Below this |x|, `1 − 2/(e^{2x} + 1)` cancels more than two bits; the C library's `tanh`
/// (through `expm1`) is used there.
const SMALL: Scalar = 0.25;

/// `tanh(x)` to within a few ulp of the C library's, about 2.5× faster on the regularised
/// frictions of the model: one `exp` instead of `tanh`'s `expm1`, and no call at all once
/// saturated (the speeds are usually far past their regularising speed, where it is ±1).
#[inline]
pub fn tanh(x: Scalar) -> Scalar {
    let a = x.abs();
    if a >= SATURATED {
        1.0_f64.copysign(x)
    } else if a >= SMALL {
        (1.0 - 2.0 / ((2.0 * a).exp() + 1.0)).copysign(x)
    } else {
        x.tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_is_the_c_library_s_to_a_few_ulp() {
        let mut worst: Scalar = 0.0;
        for k in -400_000..=400_000 {
            let x = k as Scalar * 6.1e-5; // −24.4 … 24.4, across both thresholds
            let (fast, exact) = (tanh(x), x.tanh());
            if exact != 0.0 {
                worst = worst.max(((fast - exact) / exact).abs());
            } else {
                assert_eq!(fast, 0.0);
            }
        }
        assert!(worst < 1e-15, "worst relative error {worst:e}");
        for x in [SMALL, SATURATED, 19.0, 1e-300, 5e-324, 1e300] {
            assert!(((tanh(x) - x.tanh()) / x.tanh()).abs() < 1e-15, "{x:e}");
            assert_eq!(tanh(-x), -tanh(x));
        }
        assert_eq!(tanh(0.0), 0.0);
        assert!(tanh(Scalar::NAN).is_nan());
        assert_eq!(tanh(Scalar::INFINITY), 1.0);
    }
}
