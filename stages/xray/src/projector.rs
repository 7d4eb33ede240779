//! The volume projector for any geometry.

use crate::VolumeGrid;
use crate::cone::ConeProjector;
use crate::error::XrayError;
use crate::geometry::Geometry;
use crate::operator::LinearOperator;
use crate::parallel::ParallelProjector;

/// The 3D volume projector `[z, y, x] → [view, v, u]` for a parallel or cone geometry.
#[derive(Debug, Clone)]
pub enum VolumeProjector {
    /// Parallel beam (slice-separable Joseph).
    Parallel(ParallelProjector),
    /// Cone beam (3D Joseph).
    Cone(ConeProjector),
}

impl VolumeProjector {
    /// Builds the projector for `geometry` on `grid`.
    ///
    /// # Errors
    /// An invalid grid or geometry.
    pub fn new(grid: VolumeGrid, geometry: &Geometry) -> Result<Self, XrayError> {
        Ok(match geometry {
            Geometry::Parallel(p) => Self::Parallel(ParallelProjector::new(grid, p)?),
            Geometry::Cone(c) => Self::Cone(ConeProjector::new(grid, c)?),
        })
    }

    /// `A x` into a new vector.
    #[must_use]
    pub fn project(&self, x: &[f32]) -> Vec<f32> {
        let mut y = vec![0.0; self.range_len()];
        self.forward(x, &mut y);
        y
    }

    /// `Aᵀ y` into a new vector.
    #[must_use]
    pub fn backproject(&self, y: &[f32]) -> Vec<f32> {
        let mut x = vec![0.0; self.domain_len()];
        self.adjoint(y, &mut x);
        x
    }

    fn inner(&self) -> &dyn LinearOperator {
        match self {
            Self::Parallel(p) => p,
            Self::Cone(c) => c,
        }
    }
}

impl LinearOperator for VolumeProjector {
    fn domain_len(&self) -> usize {
        self.inner().domain_len()
    }
    fn range_len(&self) -> usize {
        self.inner().range_len()
    }
    fn forward(&self, x: &[f32], y: &mut [f32]) {
        self.inner().forward(x, y);
    }
    fn adjoint(&self, y: &[f32], x: &mut [f32]) {
        self.inner().adjoint(y, x);
    }
}
