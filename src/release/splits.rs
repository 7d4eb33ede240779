//! Splits in the release's sequence order.
//!
//! A `split` artifact's `roles` are `[sequence, t, view]` in the order of its own `sequences`
//! attribute (which names each sequence's `project` node and digest). The release puts them in
//! its own sequence order, so that `splits/NAME/roles[s]` and `projections/…` of sequence `s`
//! line up; a sequence the split does not list gets role 0 (`unused`).

use ndarray::{Array3, s};
use serde_json::{Map, Value as Json};

use super::inputs::Inputs;
use crate::Error;
use crate::schema::projections::Projections;
use crate::schema::split::Split;

/// One split, ready to write.
#[derive(Debug, Clone)]
pub struct ReleasedSplit {
    /// Index into [`Inputs::splits`].
    pub source: usize,
    /// Role names, by code.
    pub role_names: Vec<String>,
    /// Roles `[sequence, t, view]`, sequences in release order.
    pub roles: Array3<u8>,
    /// Whether each release sequence is held out (`None`: the split does not list it).
    pub held_out: Vec<Option<bool>>,
    /// The split artifact's attributes, `sequences` replaced by the release's order.
    pub attrs: Map<String, Json>,
}

/// Reorders every split of `inputs`.
pub fn reorder(inputs: &Inputs) -> Result<Vec<ReleasedSplit>, Error> {
    inputs
        .splits
        .iter()
        .enumerate()
        .map(|(i, src)| {
            let a = &src.artifact;
            let split = Split::read(a)?;
            let listed = split.sequences();
            let role_names = split.attrs.role_names.clone();
            let roles = &split.roles;
            let (_, nt, nv) = roles.dim();
            let mut out = Array3::<u8>::zeros((inputs.sequences.len(), nt, nv));
            let mut held_out = vec![None; inputs.sequences.len()];
            for (k, l) in listed.iter().enumerate() {
                let Some(si) = inputs
                    .sequences
                    .iter()
                    .position(|q| q.projections.id == l.node)
                else {
                    return Err(Error::Failed(format!(
                        "split {} lists sequence node {}, which is not a `project` node of this \
                         pipeline",
                        src.id, l.node
                    )));
                };
                let p = &inputs.sequences[si].projections;
                if p.digest != l.digest {
                    return Err(Error::Failed(format!(
                        "split {} was made from {} with digest {}, but its artifact now has \
                         digest {}: rerun the pipeline",
                        src.id,
                        l.node,
                        l.digest.short(),
                        p.digest.short()
                    )));
                }
                let shape = Projections::open(&p.artifact)?.shape()?;
                if shape[0] != nt || shape[1] != nv {
                    return Err(Error::Failed(format!(
                        "split {}: roles are {nt} frames × {nv} views but {} has projections \
                         of shape {shape:?}",
                        src.id, l.node
                    )));
                }
                out.slice_mut(s![si, .., ..])
                    .assign(&roles.slice(s![k, .., ..]));
                held_out[si] = Some(l.held_out);
            }
            if let Some(&bad) = roles.iter().find(|&&r| r as usize >= role_names.len()) {
                return Err(Error::Failed(format!(
                    "split {}: role code {bad} has no name (role_names: {role_names:?})",
                    src.id
                )));
            }
            let mut attrs = a.attrs().clone();
            attrs.remove("sequences");
            Ok(ReleasedSplit {
                source: i,
                role_names,
                roles: out,
                held_out,
                attrs,
            })
        })
        .collect()
}
