//! Requested closed-loop poles.

use crate::DesignError;
use nalgebra::Complex;

/// A requested pole: real, or a complex-conjugate pair given once as `re ± j·im` with `im > 0`.
///
/// Units are those of the eigenvalues of the model's `A` matrix (rad/s for the continuous
/// helicopter model).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pole {
    /// A real eigenvalue.
    Real(f64),
    /// The conjugate pair `re + j·im`, `re - j·im`; `im` must be strictly positive.
    Pair {
        /// Real part.
        re: f64,
        /// Imaginary part, `> 0`.
        im: f64,
    },
}

impl Pole {
    /// Number of eigenvalues this spec stands for (1 or 2).
    #[must_use]
    pub fn count(&self) -> usize {
        match self {
            Self::Real(_) => 1,
            Self::Pair { .. } => 2,
        }
    }
}

/// Expands pole specs to the eigenvalues they stand for (pairs give two: `re + j·im` then
/// `re - j·im`), in the given order.
///
/// # Errors
/// [`DesignError::BadPole`] for a non-finite value or a pair with `im <= 0`.
pub fn expand_poles(poles: &[Pole]) -> Result<Vec<Complex<f64>>, DesignError> {
    Ok(expand_indexed(poles)?.into_iter().map(|(z, _)| z).collect())
}

/// Like [`expand_poles`], also giving for every eigenvalue the index of its spec.
pub(crate) fn expand_indexed(poles: &[Pole]) -> Result<Vec<(Complex<f64>, usize)>, DesignError> {
    let mut out = Vec::with_capacity(2 * poles.len());
    for (index, p) in poles.iter().enumerate() {
        match *p {
            Pole::Real(x) => {
                if !x.is_finite() {
                    return Err(DesignError::BadPole {
                        index,
                        reason: "pole is not finite",
                    });
                }
                out.push((Complex::new(x, 0.0), index));
            }
            Pole::Pair { re, im } => {
                if !re.is_finite() || !im.is_finite() {
                    return Err(DesignError::BadPole {
                        index,
                        reason: "pole is not finite",
                    });
                }
                if im <= 0.0 {
                    return Err(DesignError::BadPole {
                        index,
                        reason: "a complex pair must be given once with im > 0 (use Pole::Real for real poles)",
                    });
                }
                out.push((Complex::new(re, im), index));
                out.push((Complex::new(re, -im), index));
            }
        }
    }
    Ok(out)
}

/// Expands and checks that exactly `n` eigenvalues result.
pub(crate) fn expand_exact(
    poles: &[Pole],
    n: usize,
) -> Result<Vec<(Complex<f64>, usize)>, DesignError> {
    let e = expand_indexed(poles)?;
    if e.len() != n {
        // Index of the first spec that overflows n, or one past the end when too few.
        let mut acc = 0;
        let mut index = poles.len();
        for (i, p) in poles.iter().enumerate() {
            acc += p.count();
            if acc > n {
                index = i;
                break;
            }
        }
        return Err(DesignError::BadPole {
            index,
            reason: "the number of poles (pairs count twice) must equal the state dimension",
        });
    }
    Ok(e)
}
