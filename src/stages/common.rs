//! What the data stages share: the sequence record every artifact carries, attribute and array
//! helpers, and the mapping of domain-crate parameter errors to the engine's.

use ndarray::{Array1, Array3, Array4, ArrayD, Dimension, Ix1};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::artifact::{ArtifactReader, Elem};
use crate::stage::{BoundInput, ParamError, StageContext, StageError};

/// The sequence an artifact belongs to (attribute `sequence`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SequenceInfo {
    /// The node's sweep coordinates, `"params=3,variant=1"` (`"0"` without axes).
    pub id: String,
    /// The node id of the 2D-frame artifact it came from.
    pub frames_node: String,
    /// That artifact's key (`None` on the frame artifact itself).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames_key: Option<String>,
    /// That artifact's content digest (`None` on the frame artifact itself).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames_digest: Option<String>,
}

/// The physical parameters of a sequence (attribute `physical`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Physical {
    /// Gravity g.
    pub gravity: f64,
    /// Atwood number A.
    pub atwood: f64,
    /// Initial amplitude a0.
    pub amplitude: f64,
}

/// What a 2D-frame artifact says about its frames (attribute `frames`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FramesInfo {
    /// Radius R of the cylinder (or the width in planar mode).
    pub radius: f64,
    /// Height of the domain.
    pub height: f64,
    /// `"cylindrical"` or `"planar"`.
    pub geometry: String,
    /// Light-fluid density.
    pub rho_light: f64,
    /// Heavy-fluid density.
    pub rho_heavy: f64,
    /// Height of the unperturbed interface.
    pub interface_height: f64,
}

/// The id of a sequence made by the node at `coords`.
pub fn sequence_id(coords: &[(String, usize)]) -> String {
    if coords.is_empty() {
        return "0".into();
    }
    coords
        .iter()
        .map(|(a, i)| format!("{a}={i}"))
        .collect::<Vec<_>>()
        .join(",")
}

/// A domain crate's parameter error as the engine's (the message names the parameter, the value
/// and what is allowed).
pub fn param_error(parameter: &str, message: impl std::fmt::Display) -> ParamError {
    ParamError::new(parameter, message.to_string())
}

/// A failure with context.
pub fn failed(context: &str, e: impl std::fmt::Display) -> StageError {
    StageError::failed(format!("{context}: {e}"))
}

/// Reads an attribute, with the artifact's node in the error.
pub fn attr<T: DeserializeOwned>(a: &ArtifactReader, key: &str) -> Result<T, StageError> {
    a.attr(key).map_err(|e| {
        StageError::failed(format!(
            "input {} has no usable attribute `{key}`: {e}",
            a.provenance().node
        ))
    })
}

/// Reads an array with a fixed number of axes.
pub fn read<T: Elem, D: Dimension>(
    a: &ArtifactReader,
    name: &str,
) -> Result<ndarray::Array<T, D>, StageError> {
    let arr: ArrayD<T> = a.read(name)?;
    let shape = arr.shape().to_vec();
    arr.into_dimensionality::<D>().map_err(|_| {
        StageError::failed(format!(
            "input {}: array `{name}` has shape {shape:?}, expected {} axes",
            a.provenance().node,
            D::NDIM.unwrap_or(0)
        ))
    })
}

/// Reads a 1-D `f64` array as a vector.
pub fn read_vec(a: &ArtifactReader, name: &str) -> Result<Vec<f64>, StageError> {
    Ok(read::<f64, Ix1>(a, name)?.to_vec())
}

/// Writes a 1-D `f64` array.
pub fn write_vec(
    ctx: &mut StageContext<'_>,
    name: &str,
    dim: &str,
    v: &[f64],
) -> Result<(), StageError> {
    ctx.output
        .array(name, &[dim], Array1::from(v.to_vec()).view().into_dyn())?;
    Ok(())
}

/// Writes a `[t, z, r]` array.
pub fn write3(
    ctx: &mut StageContext<'_>,
    name: &str,
    dims: [&str; 3],
    a: &Array3<f32>,
) -> Result<(), StageError> {
    ctx.output.array(name, &dims, a.view().into_dyn())?;
    Ok(())
}

/// Writes a 4-D array.
pub fn write4(
    ctx: &mut StageContext<'_>,
    name: &str,
    dims: [&str; 4],
    a: &Array4<f32>,
) -> Result<(), StageError> {
    ctx.output.array(name, &dims, a.view().into_dyn())?;
    Ok(())
}

/// The sequence record of a downstream artifact: same id and frame provenance as its input.
pub fn inherit_sequence(input: &ArtifactReader) -> Result<SequenceInfo, StageError> {
    attr(input, "sequence")
}

/// The sequence record of a frame artifact made by this node.
pub fn own_sequence(ctx: &StageContext<'_>) -> SequenceInfo {
    SequenceInfo {
        id: sequence_id(ctx.coords),
        frames_node: ctx.node.to_string(),
        frames_key: None,
        frames_digest: None,
    }
}

/// The sequence record downstream of frame artifact `frames` (bound as `b`).
pub fn sequence_from_frames(b: &BoundInput, ctx: &StageContext<'_>) -> SequenceInfo {
    let p = b.artifact.provenance();
    SequenceInfo {
        id: sequence_id(ctx.coords),
        frames_node: p.node.clone(),
        frames_key: Some(p.key.to_string()),
        frames_digest: Some(p.digest.to_string()),
    }
}

/// Copies the listed attributes from `input` to the output when present.
pub fn copy_attrs(
    ctx: &mut StageContext<'_>,
    input: &ArtifactReader,
    keys: &[&str],
) -> Result<(), StageError> {
    for k in keys {
        if let Some(v) = input.attrs().get(*k) {
            ctx.output.attr(k, v.clone())?;
        }
    }
    Ok(())
}

/// Wraps a progress callback for the domain crates, which report fractions.
pub fn reporter<'a>(ctx: &'a StageContext<'_>, what: &'a str) -> impl FnMut(f64) + 'a {
    move |f| ctx.progress(f, what)
}
