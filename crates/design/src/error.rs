//! The crate's error type.

use std::fmt;

/// Why a design computation failed.
///
/// Every public function of this crate returns this instead of panicking.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum DesignError {
    /// A matrix argument has the wrong shape (`(rows, cols)`).
    DimensionMismatch {
        /// Which argument.
        what: &'static str,
        /// The shape that was required.
        expected: (usize, usize),
        /// The shape that was given.
        found: (usize, usize),
    },
    /// `(A, B)` has an uncontrollable mode that is not asymptotically stable, so no stabilising
    /// feedback (or no stabilising Riccati solution) exists.
    NotStabilizable,
    /// `(A, Q)` (or `(A, C)`) has an unobservable mode on the stability boundary, so no
    /// stabilising Riccati solution exists.
    NotDetectable,
    /// The controllability matrix has rank `rank < n`.
    NotControllable {
        /// Numerical rank of the controllability matrix.
        rank: usize,
        /// State dimension.
        n: usize,
    },
    /// The observability matrix has rank `rank < n`.
    NotObservable {
        /// Numerical rank of the observability matrix.
        rank: usize,
        /// State dimension.
        n: usize,
    },
    /// A matrix that must be positive (semi-)definite is not.
    NotPositiveDefinite {
        /// Which argument.
        what: &'static str,
    },
    /// A matrix that must be symmetric is not (beyond a small relative tolerance).
    NotSymmetric {
        /// Which argument.
        what: &'static str,
    },
    /// An iterative method hit its iteration cap or could not reach the required accuracy.
    NoConvergence {
        /// Which computation.
        what: &'static str,
        /// Iterations performed.
        iterations: usize,
        /// Relative residual (or mismatch) reached when giving up.
        residual: f64,
    },
    /// A requested pole list is invalid: non-finite value, complex pair with `im <= 0`,
    /// wrong number of poles, multiplicity larger than `rank(B)`.
    BadPole {
        /// Index into the given pole slice.
        index: usize,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A matrix that must be inverted is (numerically) singular.
    Singular {
        /// Which matrix.
        what: &'static str,
    },
    /// An input contains NaN or infinity, or a result overflowed.
    NonFinite {
        /// Which argument or result.
        what: &'static str,
    },
    /// A scalar parameter that must be strictly positive is not (e.g. the sample time).
    NotPositive {
        /// Which parameter.
        what: &'static str,
    },
}

impl fmt::Display for DesignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::DimensionMismatch {
                what,
                expected,
                found,
            } => write!(
                f,
                "matrix `{what}` has shape {}x{} but {}x{} is required",
                found.0, found.1, expected.0, expected.1
            ),
            Self::NotStabilizable => write!(
                f,
                "the system (A, B) is not stabilisable: an unstable mode cannot be influenced by the input"
            ),
            Self::NotDetectable => write!(
                f,
                "the pair (A, Q) or (A, C) is not detectable: a mode on the stability boundary is not seen by the weight/measurement"
            ),
            Self::NotControllable { rank, n } => write!(
                f,
                "the system is not controllable: controllability rank {rank} < state dimension {n}"
            ),
            Self::NotObservable { rank, n } => write!(
                f,
                "the system is not observable: observability rank {rank} < state dimension {n}"
            ),
            Self::NotPositiveDefinite { what } => {
                write!(
                    f,
                    "matrix `{what}` is not positive (semi-)definite as required"
                )
            }
            Self::NotSymmetric { what } => write!(f, "matrix `{what}` is not symmetric"),
            Self::NoConvergence {
                what,
                iterations,
                residual,
            } => write!(
                f,
                "{what} did not converge after {iterations} iterations (relative residual {residual:e})"
            ),
            Self::BadPole { index, reason } => write!(f, "pole #{index} is invalid: {reason}"),
            Self::Singular { what } => {
                write!(f, "matrix `{what}` is singular to working precision")
            }
            Self::NonFinite { what } => write!(f, "`{what}` contains NaN or infinite values"),
            Self::NotPositive { what } => {
                write!(f, "`{what}` must be finite and strictly positive")
            }
        }
    }
}

impl std::error::Error for DesignError {}
