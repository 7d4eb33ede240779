//! The per-sample metadata table: one row per (sequence, frame, view), as columns `[sample]`.
//!
//! Rows are ordered by sequence (release order), then frame `t`, then view, so that row
//! `Σ_{s'<s} T·V + t·V + view` is `projections/NAME[t, view]` of sequence `s`. Categorical
//! columns hold integer codes; their `categories` attribute lists the values by code.

use serde_json::{Map, Value as Json, json};

use super::inputs::{Inputs, Source};
use super::splits::ReleasedSplit;
use crate::Error;
use crate::schema::PhysicalParams;
use crate::schema::frames::Frames;
use crate::schema::projections::Projections;
use crate::schema::volume::Volume;
use sdt_volume::FramePerturbation;
use sdt_xray::{Geometry, NoiseModel, ProjectParams};

/// A column's values.
#[derive(Debug, Clone, PartialEq)]
pub enum Values {
    /// Small codes.
    U8(Vec<u8>),
    /// Indices and counts.
    U32(Vec<u32>),
    /// Physical quantities.
    F64(Vec<f64>),
}

impl Values {
    /// Number of rows.
    pub fn len(&self) -> usize {
        match self {
            Values::U8(v) => v.len(),
            Values::U32(v) => v.len(),
            Values::F64(v) => v.len(),
        }
    }
    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One column of the table.
#[derive(Debug, Clone)]
pub struct Column {
    /// Its array name under `samples/`.
    pub name: String,
    /// Values, one per sample.
    pub values: Values,
    /// Array attributes (`long_name`, `units`, `categories`).
    pub attrs: Map<String, Json>,
}

fn attrs(long_name: &str, units: Option<&str>) -> Map<String, Json> {
    let mut m = Map::new();
    m.insert("long_name".into(), json!(long_name));
    if let Some(u) = units {
        m.insert("units".into(), json!(u));
    }
    m
}

fn categorical(long_name: &str, categories: &[String]) -> Map<String, Json> {
    let mut m = attrs(long_name, None);
    m.insert("categories".into(), json!(categories));
    m
}

/// The geometry names, by code.
pub const GEOMETRIES: &[&str] = &["parallel", "cone"];
/// The noise model names, by code.
pub const NOISE_MODELS: &[&str] = &["none", "poisson", "gaussian"];

/// The projection-side facts of one sequence.
pub struct SequenceFacts {
    /// Frame times.
    pub time: Vec<f64>,
    /// View angles (radians).
    pub angles: Vec<f64>,
    /// (g, A, a0).
    pub physical: PhysicalParams,
    /// The resolved geometry.
    pub geometry: Geometry,
    /// The projection parameters.
    pub params: ProjectParams,
    /// The perturbation variant.
    pub variant: String,
}

impl SequenceFacts {
    /// Reads them from a `project` artifact.
    pub fn read(p: &Source) -> Result<Self, Error> {
        let proj = Projections::open(&p.artifact)?;
        let time = proj.time()?;
        let angles = proj.angles()?;
        let shape = proj.shape()?;
        if shape[0] != time.len() || shape[1] != angles.len() {
            return Err(Error::Failed(format!(
                "{}: projections of shape {shape:?} do not match {} times and {} angles",
                p.id,
                time.len(),
                angles.len()
            )));
        }
        let a = proj.attrs;
        Ok(Self {
            time,
            angles,
            physical: a.physical.ok_or_else(|| {
                Error::Failed(format!("{}: projections without `physical`", p.id))
            })?,
            geometry: a.geometry,
            params: a.project_params,
            variant: a.variant.unwrap_or_default(),
        })
    }

    /// The geometry's code in [`GEOMETRIES`].
    pub fn geometry_code(&self) -> u8 {
        match self.geometry {
            Geometry::Parallel(_) => 0,
            Geometry::Cone(_) => 1,
        }
    }

    /// The noise model's code in [`NOISE_MODELS`] and its level (`i0`, `sigma`, or 0).
    pub fn noise(&self) -> (u8, f64) {
        match self.params.noise {
            NoiseModel::None => (0, 0.0),
            NoiseModel::Poisson { i0 } => (1, i0),
            NoiseModel::Gaussian { sigma } => (2, sigma),
        }
    }
}

/// The index of `t` in `times`: exact, or within a relative 1e-9 (a lifted or imported time axis
/// that was recomputed rather than copied).
fn frame_index(times: &[f64], t: f64) -> Option<usize> {
    if let Some(i) = times.iter().position(|&x| x == t) {
        return Some(i);
    }
    let (i, d) = times
        .iter()
        .enumerate()
        .map(|(i, &x)| (i, (x - t).abs()))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    (d <= 1e-9 * t.abs().max(1.0)).then_some(i)
}

/// Builds the table. `facts[s]` belongs to `inputs.sequences[s]`; `split_names[k]` to `splits[k]`.
pub fn table(
    inputs: &Inputs,
    facts: &[SequenceFacts],
    splits: &[ReleasedSplit],
    split_names: &[String],
) -> Result<Vec<Column>, Error> {
    let mut variants: Vec<String> = facts.iter().map(|f| f.variant.clone()).collect();
    variants.sort();
    variants.dedup();
    let seq_names: Vec<String> = inputs
        .sequences
        .iter()
        .map(|s| s.projections.name.clone())
        .collect();
    let mut frames_keys: Vec<String> = inputs.frames.iter().map(|f| f.key.to_hex()).collect();
    // Sequences of imported voxel volumes have no 2D frames: their code is that of "none".
    let none_code = frames_keys.len() as u32;
    if inputs.sequences.iter().any(|s| s.frames.is_none()) {
        frames_keys.push("none".into());
    }

    let mut sequence = Vec::new();
    let mut t_col = Vec::new();
    let mut time = Vec::new();
    let mut frame = Vec::new();
    let mut frames_key = Vec::new();
    let mut view = Vec::new();
    let mut angle = Vec::new();
    let (mut gravity, mut atwood, mut amplitude) = (Vec::new(), Vec::new(), Vec::new());
    let (mut geometry, mut noise, mut noise_level, mut blur) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut variant = Vec::new();
    let (mut sphere_count, mut sphere_radius, mut sphere_density) =
        (Vec::new(), Vec::new(), Vec::new());
    let (mut deformation, mut density_noise) = (Vec::new(), Vec::new());
    let mut roles: Vec<Vec<u8>> = vec![Vec::new(); splits.len()];

    for (si, (seq, f)) in inputs.sequences.iter().zip(facts).enumerate() {
        let fr = seq.frames.map(|f| &inputs.frames[f]);
        let frame_times = match fr {
            Some(fr) => Some(Frames::time(&fr.artifact)?),
            None => None,
        };
        let perts: Vec<FramePerturbation> = match seq.volume {
            Some(v) => {
                Volume::open(&inputs.volumes[v].artifact)?
                    .attrs
                    .perturbations
            }
            None => Vec::new(),
        };
        let (ncode, nlevel) = f.noise();
        let vcode = variants
            .iter()
            .position(|v| *v == f.variant)
            .expect("listed") as u8;
        for (t, &tt) in f.time.iter().enumerate() {
            let fi = match (&frame_times, fr) {
                (Some(times), Some(fr)) => frame_index(times, tt).ok_or_else(|| {
                    Error::Failed(format!(
                        "{}: frame time {tt} (t = {t}) is not a time of its frames {}",
                        seq.projections.id, fr.id
                    ))
                })?,
                _ => t,
            };
            let p = perts.iter().find(|p| p.frame == t);
            let spheres = p.map_or(&[][..], |p| p.spheres.as_slice());
            for (v, &a) in f.angles.iter().enumerate() {
                sequence.push(si as u32);
                t_col.push(t as u32);
                time.push(tt);
                frame.push(fi as u32);
                frames_key.push(seq.frames.map_or(none_code, |f| f as u32));
                view.push(v as u32);
                angle.push(a);
                gravity.push(f.physical.gravity);
                atwood.push(f.physical.atwood);
                amplitude.push(f.physical.amplitude);
                geometry.push(f.geometry_code());
                noise.push(ncode);
                noise_level.push(nlevel);
                blur.push(f.params.blur);
                variant.push(vcode);
                sphere_count.push(spheres.len() as u32);
                sphere_radius.push(spheres.first().map_or(0.0, |s| s.radius));
                sphere_density.push(spheres.first().map_or(0.0, |s| s.density));
                deformation.push(
                    p.and_then(|p| p.deformation.as_ref())
                        .map_or(0.0, |d| d.amplitude),
                );
                density_noise.push(
                    p.and_then(|p| p.noise.as_ref())
                        .map_or(0.0, |n| n.amplitude),
                );
                for (k, s) in splits.iter().enumerate() {
                    let r = s.roles.get([si, t, v]).copied().unwrap_or(0);
                    roles[k].push(r);
                }
            }
        }
    }

    let names = |xs: &[&str]| -> Vec<String> { xs.iter().map(|s| s.to_string()).collect() };
    let mut cols = vec![
        col(
            "sequence",
            Values::U32(sequence),
            categorical("sequence (group name under projections/)", &seq_names),
        ),
        col(
            "t",
            Values::U32(t_col),
            attrs("frame index into projections/SEQUENCE", None),
        ),
        col(
            "time",
            Values::F64(time),
            attrs("physical time of the frame", Some("simulation time units")),
        ),
        col(
            "frame",
            Values::U32(frame),
            attrs(
                "frame index into frames/FRAMES (the 2D frame S_t; t for imported volumes)",
                None,
            ),
        ),
        col(
            "frames_key",
            Values::U32(frames_key),
            categorical(
                "key of the 2D-frame artifact S_t came from (code into categories; its group is in the manifest; none: an imported volume)",
                &frames_keys,
            ),
        ),
        col(
            "view",
            Values::U32(view),
            attrs("view index into projections/SEQUENCE", None),
        ),
        col(
            "angle",
            Values::F64(angle),
            attrs("view angle θ", Some("rad")),
        ),
        col(
            "gravity",
            Values::F64(gravity),
            attrs("gravity g", Some("simulation units")),
        ),
        col(
            "atwood",
            Values::F64(atwood),
            attrs("Atwood number A", Some("1")),
        ),
        col(
            "amplitude",
            Values::F64(amplitude),
            attrs(
                "initial interface amplitude a0",
                Some("domain length units"),
            ),
        ),
        col(
            "geometry",
            Values::U8(geometry),
            categorical("beam geometry", &names(GEOMETRIES)),
        ),
        col(
            "noise",
            Values::U8(noise),
            categorical("detector noise model", &names(NOISE_MODELS)),
        ),
        col(
            "noise_level",
            Values::F64(noise_level),
            attrs(
                "noise level: i0 (photons per pixel) for poisson, sigma for gaussian, 0 for none",
                None,
            ),
        ),
        col(
            "blur",
            Values::F64(blur),
            attrs(
                "detector blur (Gaussian standard deviation)",
                Some("pixels"),
            ),
        ),
        col(
            "variant",
            Values::U8(variant),
            categorical("perturbation variant", &variants),
        ),
        col(
            "sphere_count",
            Values::U32(sphere_count),
            attrs("embedded spheres in this frame", None),
        ),
        col(
            "sphere_radius",
            Values::F64(sphere_radius),
            attrs(
                "radius of the embedded spheres (0: none)",
                Some("domain length units"),
            ),
        ),
        col(
            "sphere_density",
            Values::F64(sphere_density),
            attrs(
                "density inside the embedded spheres (0: none)",
                Some("simulation density units"),
            ),
        ),
        col(
            "deformation_amplitude",
            Values::F64(deformation),
            attrs(
                "bound on the deformation displacement (0: none)",
                Some("domain length units"),
            ),
        ),
        col(
            "density_noise_amplitude",
            Values::F64(density_noise),
            attrs(
                "relative standard deviation of the density noise (0: none)",
                Some("1"),
            ),
        ),
    ];
    for ((s, name), r) in splits.iter().zip(split_names).zip(roles) {
        cols.push(col(
            &format!("role_{name}"),
            Values::U8(r),
            categorical(
                &format!("role in split `{name}` (splits/{name})"),
                &s.role_names,
            ),
        ));
    }
    Ok(cols)
}

fn col(name: &str, values: Values, attrs: Map<String, Json>) -> Column {
    Column {
        name: name.to_string(),
        values,
        attrs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_times_match_exactly_or_within_rounding() {
        let times = [0.0, 0.5, 1.0];
        assert_eq!(frame_index(&times, 0.5), Some(1));
        assert_eq!(frame_index(&times, 1.0 + 1e-12), Some(2));
        assert_eq!(frame_index(&times, 0.75), None);
        assert_eq!(frame_index(&[], 0.0), None);
    }
}
