//! Linear models about the equilibrium: the full 6-state model, the 3-state controller model
//! `[p, p_dot, e_dot]` and its integral augmentation.

use nalgebra::SMatrix;

use crate::{Plant, idx};

/// The 6-state linear model `x_dot = A x + B u`, `x = [p, p_dot, e, e_dot, lambda, lambda_dot]`,
/// `u = [V_s_tilde, V_d_tilde]` (V).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearModel {
    /// State matrix, 6x6.
    pub a: SMatrix<f64, 6, 6>,
    /// Input matrix, 6x2.
    pub b: SMatrix<f64, 6, 2>,
}

/// The 3-state controller model `x = [p, p_dot, e_dot]`, `u = [V_s_tilde, V_d]`, outputs
/// `y = [p, e_dot]` (the references `[p_c, e_dot_c]` track these).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerModel {
    /// 3x3.
    pub a: SMatrix<f64, 3, 3>,
    /// 3x2.
    pub b: SMatrix<f64, 3, 2>,
    /// 2x3, selects `p` and `e_dot`.
    pub c: SMatrix<f64, 2, 3>,
}

/// The 5-state model with integral action, `x = [p, p_dot, e_dot, gamma, zeta]`,
/// `gamma_dot = p - p_c`, `zeta_dot = e_dot - e_dot_c` (the report's sign, assignment v4.5):
/// `x_dot = A x + B u + F r`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegralModel {
    /// 5x5.
    pub a: SMatrix<f64, 5, 5>,
    /// 5x2.
    pub b: SMatrix<f64, 5, 2>,
    /// 5x2, the reference input: `-I` on the integrator rows.
    pub f: SMatrix<f64, 5, 2>,
}

impl Plant {
    /// The 3-state controller model, taken from the rows and columns of the 6-state
    /// linearisation for `p`, `p_dot`, `e_dot`.
    pub fn controller_model(&self) -> ControllerModel {
        let full = self.linearize();
        const KEEP: [usize; 3] = [idx::P, idx::P_DOT, idx::E_DOT];
        let a = SMatrix::<f64, 3, 3>::from_fn(|r, c| full.a[(KEEP[r], KEEP[c])]);
        let b = SMatrix::<f64, 3, 2>::from_fn(|r, c| full.b[(KEEP[r], c)]);
        let mut c = SMatrix::<f64, 2, 3>::zeros();
        c[(0, 0)] = 1.0;
        c[(1, 2)] = 1.0;
        ControllerModel { a, b, c }
    }

    /// The 5-state integral augmentation of [`Plant::controller_model`].
    pub fn integral_model(&self) -> IntegralModel {
        let m = self.controller_model();
        let mut a = SMatrix::<f64, 5, 5>::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&m.a);
        a.fixed_view_mut::<2, 3>(3, 0).copy_from(&m.c);
        let mut b = SMatrix::<f64, 5, 2>::zeros();
        b.fixed_view_mut::<3, 2>(0, 0).copy_from(&m.b);
        let mut f = SMatrix::<f64, 5, 2>::zeros();
        f[(3, 0)] = -1.0;
        f[(4, 1)] = -1.0;
        IntegralModel { a, b, f }
    }
}
