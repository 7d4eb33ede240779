//! The scene projector behind the `project` stage: lifted sequence + perturbations →
//! `[t, view, v, u]`, taking the cheapest exact-enough path per frame.

use ndarray::Array4;
use rayon::prelude::*;
use sdt_volume::{FramePerturbation, LiftedSequence, ProfileView, materialize_perturbed};
use serde::{Deserialize, Serialize};

use crate::abel::AbelOperator;
use crate::error::XrayError;
use crate::geometry::{Geometry, Ray};
use crate::noise::{NoiseRecord, apply_detector, stream_seed};
use crate::operator::LinearOperator;
use crate::params::{Method, NoiseModel, Output, ProjectParams};
use crate::projector::VolumeProjector;

/// How a frame's projections were computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProjectionPath {
    /// Symmetric, parallel beam: the exact Abel projection, one view for all angles.
    Abel,
    /// Symmetric, cone beam: the profile integrated along the rays of one view, for all angles.
    ProfileMarch,
    /// Symmetric base plus each sphere's exact chord (non-overlapping spheres only).
    Superposition,
    /// Symmetric base plus the difference ray-marched over the perturbation's (local) support.
    LocalRayMarch,
    /// Symmetric base plus the voxelised difference (global deformation or noise) projected with
    /// Joseph's method, plus exact sphere chords.
    DeltaVoxel,
    /// The whole lazy volume ray-marched along every ray (`method = "ray_march"`).
    RayMarch,
    /// Voxelised and projected with Joseph's method (`method = "voxel"`).
    Voxel,
}

/// What was done to one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// Frame index.
    pub frame: usize,
    /// The path taken.
    pub path: ProjectionPath,
    /// Ray segments that were marched numerically.
    pub marched_segments: u64,
    /// Noise realised (absent when noise-free line integrals were asked for).
    pub noise: Option<NoiseRecord>,
}

/// A serialisable record of a projection run: enough to describe the output's attributes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProjectionRecord {
    /// The resolved geometry (angles in radians).
    pub geometry: Geometry,
    /// The view angles in degrees.
    pub angles_deg: Vec<f64>,
    /// κ.
    pub attenuation: f64,
    /// The output quantity.
    pub output: Output,
    /// The ray-march step used.
    pub step: f64,
    /// The stage seed (mixed with `params.seed`).
    pub seed: u64,
    /// Per frame.
    pub frames: Vec<FrameRecord>,
}

/// The `t` interval of a ray inside a ball.
fn ball_segment(r: &Ray, c: [f64; 3], radius: f64) -> Option<(f64, f64)> {
    let w = [c[0] - r.origin[0], c[1] - r.origin[1], c[2] - r.origin[2]];
    let tc = w[0] * r.direction[0] + w[1] * r.direction[1] + w[2] * r.direction[2];
    let d2 = (w[0] - tc * r.direction[0]).powi(2)
        + (w[1] - tc * r.direction[1]).powi(2)
        + (w[2] - tc * r.direction[2]).powi(2);
    let h2 = radius * radius - d2;
    (h2 > 0.0).then(|| {
        let h = h2.sqrt();
        (tc - h, tc + h)
    })
}

/// Midpoint rule on `[t0, t1]` with steps no longer than `step`.
#[inline]
fn march(r: &Ray, t0: f64, t1: f64, step: f64, f: impl Fn([f64; 3]) -> f64) -> f64 {
    let n = ((t1 - t0) / step).ceil().max(1.0);
    let h = (t1 - t0) / n;
    let mut acc = 0.0;
    for i in 0..n as usize {
        acc += f(r.at(t0 + (i as f64 + 0.5) * h));
    }
    acc * h
}

/// Sorts and merges overlapping intervals.
fn merge(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(v.len());
    for (a, b) in v {
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

/// Projects a lifted sequence with per-frame perturbations.
#[derive(Debug)]
pub struct SceneProjector<'a> {
    seq: &'a LiftedSequence,
    geometry: Geometry,
    params: ProjectParams,
    step: f64,
    abel: Option<AbelOperator>,
}

impl<'a> SceneProjector<'a> {
    /// Prepares the projector (builds the Abel matrix for parallel beams).
    ///
    /// # Errors
    /// Bad parameters.
    pub fn new(seq: &'a LiftedSequence, params: &ProjectParams) -> Result<Self, XrayError> {
        let geometry = params.geometry(&seq.grid)?;
        let abel = match &geometry {
            Geometry::Parallel(p) => Some(AbelOperator::new(
                &seq.grid,
                seq.num_radial(),
                seq.dr,
                &p.detector,
            )?),
            Geometry::Cone(_) => None,
        };
        Ok(Self {
            seq,
            geometry,
            params: params.clone(),
            step: params.step_on(&seq.grid),
            abel,
        })
    }

    /// The resolved geometry.
    #[must_use]
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }

    /// Noise-free line integrals of the perturbed density (not yet scaled by κ) for frame `t`
    /// into `out` (`[view, v, u]`), returning the path and the number of marched segments.
    ///
    /// # Errors
    /// A frame index out of range.
    pub fn line_integrals(
        &self,
        t: usize,
        pert: &FramePerturbation,
        out: &mut [f32],
    ) -> Result<(ProjectionPath, u64), XrayError> {
        self.seq.check_frame(t)?;
        let [nviews, nv, nu] = self.geometry.shape();
        assert_eq!(out.len(), nviews * nv * nu);
        let prof = self.seq.profile(t);
        let zlo = self.seq.grid.z0;
        let zhi = zlo + self.seq.grid.nz as f64 * self.seq.grid.dz;
        let radius = self.seq.radius;
        let step = self.step;
        let rows = |f: &(dyn Fn(usize, usize, usize) -> (f64, u64) + Sync),
                    out: &mut [f32],
                    views: usize|
         -> u64 {
            out[..views * nv * nu]
                .par_chunks_mut(nu)
                .enumerate()
                .map(|(row, yr)| {
                    let (view, iv) = (row / nv, row % nv);
                    let mut segs = 0;
                    for (iu, y) in yr.iter_mut().enumerate() {
                        let (v, s) = f(view, iv, iu);
                        *y += v as f32;
                        segs += s;
                    }
                    segs
                })
                .sum()
        };
        out.fill(0.0);
        match self.params.method {
            Method::Voxel => {
                let vol = materialize_perturbed(self.seq, std::slice::from_ref(pert), t)?;
                let a = VolumeProjector::new(self.seq.grid, &self.geometry)?;
                let x = vol.as_slice().expect("materialised volumes are contiguous");
                a.forward(x, out);
                return Ok((ProjectionPath::Voxel, 0));
            }
            Method::RayMarch => {
                let f = |view, iv, iu| {
                    let r = self.geometry.ray(view, iv, iu);
                    let mut segs: Vec<(f64, f64)> =
                        r.clip_cylinder(radius, zlo, zhi).into_iter().collect();
                    segs.extend(
                        pert.spheres
                            .iter()
                            .filter_map(|s| ball_segment(&r, s.centre, s.radius)),
                    );
                    let segs = merge(segs);
                    let v: f64 = segs
                        .iter()
                        .map(|&(a, b)| march(&r, a, b, step, |p| pert.density(&prof, p)))
                        .sum();
                    (v, segs.len() as u64)
                };
                let n = rows(&f, out, nviews);
                return Ok((ProjectionPath::RayMarch, n));
            }
            Method::Auto => {}
        }
        // The symmetric base: one view, copied to all (the rotation axis is the symmetry axis).
        let view_len = nv * nu;
        let (base_path, mut segments) = match &self.abel {
            Some(abel) => {
                let owned;
                let x = if let Some(s) = prof.values.as_slice() {
                    s
                } else {
                    owned = prof.values.to_owned();
                    owned.as_slice().expect("owned arrays are contiguous")
                };
                abel.forward(x, &mut out[..view_len]);
                (ProjectionPath::Abel, 0)
            }
            None => {
                let f = |view, iv, iu| {
                    let r = self.geometry.ray(view, iv, iu);
                    r.clip_cylinder(radius, zlo, zhi)
                        .map_or((0.0, 0), |(a, b)| {
                            (march(&r, a, b, step, |p| prof.eval(p)), 1)
                        })
                };
                (ProjectionPath::ProfileMarch, rows(&f, out, 1))
            }
        };
        let (first, rest) = out.split_at_mut(view_len);
        rest.par_chunks_mut(view_len)
            .for_each(|c| c.copy_from_slice(first));
        if pert.is_identity() {
            return Ok((base_path, segments));
        }
        let disjoint = pert.spheres.iter().enumerate().all(|(i, a)| {
            pert.spheres[i + 1..]
                .iter()
                .all(|b| a.ball().dist2(b.centre).sqrt() >= a.radius + b.radius)
        });
        if pert.spheres_only() && disjoint {
            // Exact chords: replace the base inside each sphere by its density.
            let f = |view, iv, iu| {
                let r = self.geometry.ray(view, iv, iu);
                let mut v = 0.0;
                let mut n = 0;
                for s in &pert.spheres {
                    if let Some((a, b)) = ball_segment(&r, s.centre, s.radius) {
                        v += s.density * (b - a) - march(&r, a, b, step, |p| prof.eval(p));
                        n += 1;
                    }
                }
                (v, n)
            };
            segments += rows(&f, out, nviews);
            return Ok((ProjectionPath::Superposition, segments));
        }
        let global = pert.support() == sdt_volume::Support::Global;
        if global {
            // The difference is everywhere: voxelise it (without the spheres) and project it.
            let smooth = FramePerturbation {
                spheres: Vec::new(),
                ..pert.clone()
            };
            let g = self.seq.grid;
            let mut delta = vec![0.0f32; g.len()];
            delta
                .par_chunks_mut(g.nx * g.ny)
                .enumerate()
                .for_each(|(k, slice)| {
                    for j in 0..g.ny {
                        for i in 0..g.nx {
                            let p = [g.x_centre(i), g.y_centre(j), g.z_centre(k)];
                            slice[j * g.nx + i] = (smooth.density(&prof, p) - prof.eval(p)) as f32;
                        }
                    }
                });
            let a = VolumeProjector::new(g, &self.geometry)?;
            let mut dp = vec![0.0f32; out.len()];
            a.forward(&delta, &mut dp);
            out.par_iter_mut().zip(&dp).for_each(|(o, d)| *o += d);
            let f = |view, iv, iu| {
                let r = self.geometry.ray(view, iv, iu);
                let mut v = 0.0;
                let mut n = 0;
                for s in &pert.spheres {
                    if let Some((a, b)) = ball_segment(&r, s.centre, s.radius) {
                        v += s.density * (b - a)
                            - march(&r, a, b, step, |p| smooth.density(&prof, p));
                        n += 1;
                    }
                }
                (v, n)
            };
            if !pert.spheres.is_empty() {
                segments += rows(&f, out, nviews);
            }
            return Ok((ProjectionPath::DeltaVoxel, segments));
        }
        // Ray-march the difference only where it can be non-zero.
        let balls = pert.support_balls();
        let f = |view, iv, iu| {
            let r = self.geometry.ray(view, iv, iu);
            let segs = merge(
                balls
                    .iter()
                    .filter_map(|b| ball_segment(&r, b.centre, b.radius))
                    .collect(),
            );
            let v: f64 = segs
                .iter()
                .map(|&(a, b)| march(&r, a, b, step, |p| pert.density(&prof, p) - prof.eval(p)))
                .sum();
            (v, segs.len() as u64)
        };
        segments += rows(&f, out, nviews);
        Ok((ProjectionPath::LocalRayMarch, segments))
    }

    /// Projects every frame: `[t, view, v, u]` and the record.
    ///
    /// # Errors
    /// A perturbation list that names a frame beyond the sequence.
    pub fn project(
        &self,
        perts: &[FramePerturbation],
        seed: u64,
    ) -> Result<(Array4<f32>, ProjectionRecord), XrayError> {
        let nt = self.seq.num_frames();
        if let Some(p) = perts.iter().find(|p| p.frame >= nt) {
            return Err(sdt_volume::VolumeError::FrameOutOfRange {
                t: p.frame,
                frames: nt,
            }
            .into());
        }
        let [nviews, nv, nu] = self.geometry.shape();
        let mut out = Array4::<f32>::zeros((nt, nviews, nv, nu));
        let stage_seed = seed ^ self.params.seed;
        let p = &self.params;
        let noisy = p.noise != NoiseModel::None || p.blur > 0.0 || p.output == Output::Intensity;
        let mut frames = Vec::with_capacity(nt);
        for (t, mut frame) in out.outer_iter_mut().enumerate() {
            let ident = FramePerturbation::identity(t);
            let pert = perts.iter().find(|q| q.frame == t).unwrap_or(&ident);
            let buf = frame.as_slice_mut().expect("fresh arrays are contiguous");
            let (path, marched_segments) = self.line_integrals(t, pert, buf)?;
            let kappa = p.attenuation as f32;
            buf.par_iter_mut().for_each(|v| *v *= kappa);
            let noise = noisy.then(|| {
                apply_detector(
                    buf,
                    nv,
                    nu,
                    p.noise,
                    p.blur,
                    p.output,
                    stream_seed(stage_seed, t as u64),
                )
            });
            frames.push(FrameRecord {
                frame: t,
                path,
                marched_segments,
                noise,
            });
        }
        let record = ProjectionRecord {
            angles_deg: self
                .geometry
                .angles()
                .iter()
                .map(|a| a.to_degrees())
                .collect(),
            geometry: self.geometry.clone(),
            attenuation: p.attenuation,
            output: p.output,
            step: self.step,
            seed: stage_seed,
            frames,
        };
        Ok((out, record))
    }
}

/// Projects a lifted sequence with its perturbations: `[t, view, v, u]` (f32) and a record of the
/// geometry, the path taken per frame and the noise realised.
///
/// # Errors
/// Bad parameters, or perturbations naming frames beyond the sequence.
pub fn project_scene(
    seq: &LiftedSequence,
    perts: &[FramePerturbation],
    params: &ProjectParams,
    seed: u64,
) -> Result<(Array4<f32>, ProjectionRecord), XrayError> {
    SceneProjector::new(seq, params)?.project(perts, seed)
}

/// Ray-marches the lazy symmetric field of `prof` along `ray` over the material (reference for
/// the Abel path).
#[must_use]
pub fn march_profile(prof: &ProfileView<'_>, ray: &Ray, step: f64) -> f64 {
    let g = prof.grid;
    ray.clip_cylinder(prof.radius(), g.z0, g.z0 + g.nz as f64 * g.dz)
        .map_or(0.0, |(a, b)| march(ray, a, b, step, |p| prof.eval(p)))
}
