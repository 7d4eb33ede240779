//! The uniform (r, z) grid: cell centres, face areas and cell volumes.

use crate::params::Geometry;

/// A uniform grid of `nr` × `nz` cells on r ∈ [0, R] (or x ∈ [0, width]), z ∈ [0, height].
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    pub geometry: Geometry,
    pub nr: usize,
    pub nz: usize,
    pub dr: f64,
    pub dz: f64,
    /// Cell-centre radii (or x), length `nr`.
    pub r: Vec<f64>,
    /// Cell-centre heights, length `nz`.
    pub z: Vec<f64>,
    /// Face areas per unit angle (r) or per unit depth (1) at r faces, length `nr + 1`.
    pub area: Vec<f64>,
    /// 1 / (cell volume per unit angle or depth, per unit height), length `nr`.
    pub inv_vol: Vec<f64>,
    /// Physical cell volume (2π r Δr Δz or Δx Δz per unit depth), length `nr`.
    pub cell_volume: Vec<f64>,
    /// 1/r_i for the geometric terms of the predictor (0 in planar geometry), length `nr`.
    pub inv_r: Vec<f64>,
}

impl Grid {
    pub fn new(geometry: Geometry, nr: usize, nz: usize, radius: f64, height: f64) -> Self {
        let dr = radius / nr as f64;
        let dz = height / nz as f64;
        let r: Vec<f64> = (0..nr).map(|i| (i as f64 + 0.5) * dr).collect();
        let z = (0..nz).map(|j| (j as f64 + 0.5) * dz).collect();
        let (area, inv_vol, cell_volume) = match geometry {
            Geometry::Cylindrical => (
                (0..=nr).map(|i| i as f64 * dr).collect(),
                r.iter().map(|ri| 1.0 / (ri * dr)).collect(),
                r.iter()
                    .map(|ri| 2.0 * std::f64::consts::PI * ri * dr * dz)
                    .collect(),
            ),
            Geometry::Planar => (vec![1.0; nr + 1], vec![1.0 / dr; nr], vec![dr * dz; nr]),
        };
        let inv_r = match geometry {
            Geometry::Cylindrical => r.iter().map(|ri| 1.0 / ri).collect(),
            Geometry::Planar => vec![0.0; nr],
        };
        Self {
            inv_r,
            geometry,
            nr,
            nz,
            dr,
            dz,
            r,
            z,
            area,
            inv_vol,
            cell_volume,
        }
    }

    pub fn cylindrical(&self) -> bool {
        self.geometry == Geometry::Cylindrical
    }
}
