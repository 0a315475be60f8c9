//! Loss functions of the reprojection error and their IRLS weights.
//!
//! A loss is a function `rho(z)` of a squared residual `z`. The refinement minimises
//! `(1/N) sum_i rho(z_i)` over the N correspondences, where `z_i` is either the squared norm of
//! the 2D residual of correspondence i ([`RobustForm::ResidualNorm`], as PoseLib and the paper's
//! `L(||Proj(X_i) - x_i||)`), or each of its two coordinates squared, summed
//! ([`RobustForm::PerCoordinate`], as scipy's `least_squares(loss=...)` applies `rho` to each
//! scalar residual). With scale `s` in pixels:
//!
//! - squared: `rho(z) = z`;
//! - Cauchy: `rho(z) = s^2 ln(1 + z / s^2)` (the paper's `ln(1 + x^2)` for `s = 1`);
//! - Huber: `rho(z) = z` for `z <= s^2`, else `2 s sqrt(z) - s^2`.
//!
//! The refinement weighs each residual by `rho'(z)` (iteratively reweighted least squares, the
//! exact gradient of the robust cost) and adds the loss's second-order term `rho''(z)` to the
//! Hessian model, as a Newton method on the loss would: IRLS alone converges only linearly in
//! the flat focal / depth valley where many residuals lie beyond the scale.

/// Default scale of the robust losses in pixels.
pub const DEFAULT_LOSS_SCALE_PX: f64 = 1.0;

/// Which residual a robust loss is applied to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum RobustForm {
    /// To the norm of each correspondence's 2D residual (PoseLib, the paper's formula).
    #[default]
    ResidualNorm,
    /// To each pixel coordinate of the residual separately (scipy `least_squares`).
    PerCoordinate,
}

/// The loss of the reprojection error.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[non_exhaustive]
pub enum Loss {
    /// `rho(z) = z`: least squares, solved by plain Levenberg-Marquardt.
    #[default]
    Squared,
    /// `rho(z) = s^2 ln(1 + z / s^2)`.
    Cauchy {
        /// The scale `s` in pixels: residuals well below it count as in least squares.
        scale_px: f64,
        /// What the loss is applied to.
        form: RobustForm,
    },
    /// `rho(z) = z` up to `z = s^2`, linear in `sqrt(z)` beyond.
    Huber {
        /// The scale `s` in pixels where the loss turns linear.
        scale_px: f64,
        /// What the loss is applied to.
        form: RobustForm,
    },
}

impl Loss {
    /// The Cauchy loss with scale `scale_px` on each residual's norm.
    pub fn cauchy(scale_px: f64) -> Self {
        Self::Cauchy {
            scale_px,
            form: RobustForm::ResidualNorm,
        }
    }

    /// The Huber loss with scale `scale_px` on each residual's norm.
    pub fn huber(scale_px: f64) -> Self {
        Self::Huber {
            scale_px,
            form: RobustForm::ResidualNorm,
        }
    }

    /// What the loss is applied to (`ResidualNorm` for the squared loss, where both agree).
    pub fn form(&self) -> RobustForm {
        match *self {
            Self::Squared => RobustForm::ResidualNorm,
            Self::Cauchy { form, .. } | Self::Huber { form, .. } => form,
        }
    }

    /// The scale in pixels, `None` for the squared loss.
    pub fn scale_px(&self) -> Option<f64> {
        match *self {
            Self::Squared => None,
            Self::Cauchy { scale_px, .. } | Self::Huber { scale_px, .. } => Some(scale_px),
        }
    }

    /// The same loss and form at another scale (the squared loss is unchanged).
    pub fn with_scale_px(&self, scale_px: f64) -> Self {
        match *self {
            Self::Squared => Self::Squared,
            Self::Cauchy { form, .. } => Self::Cauchy { scale_px, form },
            Self::Huber { form, .. } => Self::Huber { scale_px, form },
        }
    }

    /// `rho(z)` of a squared residual `z`.
    pub fn rho(&self, z: f64) -> f64 {
        match *self {
            Self::Squared => z,
            Self::Cauchy { scale_px, .. } => {
                let s2 = scale_px * scale_px;
                s2 * (z / s2).ln_1p()
            }
            Self::Huber { scale_px, .. } => {
                if z <= scale_px * scale_px {
                    z
                } else {
                    2.0 * scale_px * z.sqrt() - scale_px * scale_px
                }
            }
        }
    }

    /// The IRLS weight `rho'(z)` of a squared residual `z`, in (0, 1].
    pub fn weight(&self, z: f64) -> f64 {
        match *self {
            Self::Squared => 1.0,
            Self::Cauchy { scale_px, .. } => 1.0 / (1.0 + z / (scale_px * scale_px)),
            Self::Huber { scale_px, .. } => {
                if z <= scale_px * scale_px {
                    1.0
                } else {
                    scale_px / z.sqrt()
                }
            }
        }
    }

    /// `rho''(z)`: 0 for the squared loss and inside Huber's quadratic part, negative where
    /// the loss is concave in `z`.
    pub fn second_derivative(&self, z: f64) -> f64 {
        match *self {
            Self::Squared => 0.0,
            Self::Cauchy { scale_px, .. } => {
                let s2 = scale_px * scale_px;
                let w = 1.0 / (1.0 + z / s2);
                -w * w / s2
            }
            Self::Huber { scale_px, .. } => {
                if z <= scale_px * scale_px {
                    0.0
                } else {
                    -0.5 * scale_px / (z * z.sqrt())
                }
            }
        }
    }

    /// Whether the scale is a positive finite number (always true for the squared loss).
    pub fn is_valid(&self) -> bool {
        self.scale_px().is_none_or(|s| s.is_finite() && s > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rho'(z)` by central differences must match `weight(z)`.
    #[test]
    fn weights_are_derivatives_of_rho() {
        for loss in [Loss::Squared, Loss::cauchy(2.0), Loss::huber(1.5)] {
            for z in [0.01, 0.5, 1.0, 3.0, 50.0, 1e4] {
                let h = 1e-6 * z;
                let numeric = (loss.rho(z + h) - loss.rho(z - h)) / (2.0 * h);
                assert!(
                    (numeric - loss.weight(z)).abs() < 1e-6,
                    "{loss:?} at {z}: {numeric} vs {}",
                    loss.weight(z)
                );
            }
        }
    }

    /// `rho''(z)` by central differences of the weight must match `second_derivative(z)`.
    #[test]
    fn second_derivatives_are_derivatives_of_the_weights() {
        for loss in [Loss::Squared, Loss::cauchy(2.0), Loss::huber(1.5)] {
            for z in [0.01, 0.5, 3.0, 50.0, 1e4] {
                let h = 1e-6 * z;
                let numeric = (loss.weight(z + h) - loss.weight(z - h)) / (2.0 * h);
                let analytic = loss.second_derivative(z);
                assert!(
                    (numeric - analytic).abs() < 1e-6 * (1.0 + analytic.abs()),
                    "{loss:?} at {z}: {numeric} vs {analytic}"
                );
            }
        }
    }

    #[test]
    fn cauchy_with_unit_scale_is_the_papers_loss() {
        let x: f64 = 3.0;
        assert!((Loss::cauchy(1.0).rho(x * x) - (1.0 + x * x).ln()).abs() < 1e-15);
        // Small residuals behave as least squares.
        assert!((Loss::cauchy(10.0).rho(1e-4) - 1e-4).abs() < 1e-9);
        assert!(!Loss::cauchy(0.0).is_valid());
        assert!(Loss::Squared.is_valid());
    }
}
