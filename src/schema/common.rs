//! What every family shares: the sequence record, the physical parameters, the 2D frames'
//! description, perturbation regions, and the typed attribute and array helpers.

use ndarray::{Array, Array1, ArrayD, Dimension};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use sdt_engine::artifact::{ArtifactReader, ArtifactWriter, Elem};
use sdt_engine::stage::StageError;

pub use sdt_field::{PhysicalParams, Region};

/// The sequence an artifact belongs to (attribute `sequence`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SequenceRecord {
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

impl SequenceRecord {
    /// The record of a frame artifact made by node `node` at `coords`.
    pub fn own(node: &str, coords: &[(String, usize)]) -> Self {
        Self {
            id: sequence_id(coords),
            frames_node: node.to_string(),
            frames_key: None,
            frames_digest: None,
        }
    }

    /// The record of an artifact made at `coords` downstream of frame artifact `frames`.
    pub fn from_frames(frames: &ArtifactReader, coords: &[(String, usize)]) -> Self {
        let p = frames.provenance();
        Self {
            id: sequence_id(coords),
            frames_node: p.node.clone(),
            frames_key: Some(p.key.to_string()),
            frames_digest: Some(p.digest.to_string()),
        }
    }

    /// The same sequence's frames, under the id of a node at `coords` (a downstream node may
    /// add axes, e.g. `perturb`'s variants).
    #[must_use]
    pub fn at(mut self, coords: &[(String, usize)]) -> Self {
        self.id = sequence_id(coords);
        self
    }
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

/// Another artifact an artifact was made from: its node and content digest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArtifactRef {
    /// The node id.
    pub node: String,
    /// Its artifact's digest.
    pub digest: sdt_engine::key::Digest,
}

impl ArtifactRef {
    /// The reference of the artifact bound as `b`.
    pub fn of(b: &sdt_engine::stage::BoundInput) -> Self {
        Self {
            node: b.node.clone(),
            digest: b.artifact.digest(),
        }
    }
}

/// What a 2D-frame artifact says about its frames (attribute `frames`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FramesInfo {
    /// Radius R of the cylinder (or the width in planar mode).
    pub radius: f64,
    /// Height of the domain.
    pub height: f64,
    /// `"cylindrical"`, `"planar"`, or `"volume"` for imported voxels.
    pub geometry: String,
    /// Light-fluid density.
    pub rho_light: f64,
    /// Heavy-fluid density.
    pub rho_heavy: f64,
    /// Height of the unperturbed interface.
    pub interface_height: f64,
}

/// Writes every field of `attrs` as one content attribute under its serde name (`None` fields
/// that skip serialising are not written).
pub(crate) fn write_attrs<T: Serialize>(
    w: &mut ArtifactWriter,
    attrs: &T,
) -> Result<(), StageError> {
    let v = serde_json::to_value(attrs)
        .map_err(|e| StageError::failed(format!("serialising attributes: {e}")))?;
    let Json::Object(map) = v else {
        return Err(StageError::failed("attributes must serialise to a table"));
    };
    for (k, v) in map {
        w.attr(&k, v)?;
    }
    Ok(())
}

/// Reads a family's attributes from an artifact's content attributes; an error names the node
/// and the attribute.
pub(crate) fn read_attrs<T: DeserializeOwned>(a: &ArtifactReader) -> Result<T, StageError> {
    serde_path_to_error::deserialize::<_, T>(Json::Object(a.attrs().clone())).map_err(|e| {
        let path = e.path().to_string();
        let what = if path == "." {
            String::new()
        } else {
            format!(" attribute `{path}`")
        };
        let family = std::any::type_name::<T>()
            .rsplit("::")
            .next()
            .unwrap_or_default()
            .trim_end_matches("Attrs")
            .to_lowercase();
        StageError::failed(format!(
            "input {} (from stage kind `{}`, read as {family}):{what} {}",
            a.provenance().node,
            a.provenance().recipe.kind,
            e.into_inner()
        ))
    })
}

/// The sequence record of any artifact from `simulate` onwards (attribute `sequence`).
pub fn sequence_of(a: &ArtifactReader) -> Result<SequenceRecord, StageError> {
    #[derive(Deserialize)]
    struct Sequence {
        sequence: SequenceRecord,
    }
    Ok(read_attrs::<Sequence>(a)?.sequence)
}

/// Reads an array with a fixed number of axes; an error names the node and the array.
pub(crate) fn read_array<T: Elem, D: Dimension>(
    a: &ArtifactReader,
    name: &str,
) -> Result<Array<T, D>, StageError> {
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

/// Reads an array if the artifact has it.
pub(crate) fn read_optional<T: Elem, D: Dimension>(
    a: &ArtifactReader,
    name: &str,
) -> Result<Option<Array<T, D>>, StageError> {
    if a.has_array(name) {
        read_array(a, name).map(Some)
    } else {
        Ok(None)
    }
}

/// Reads a 1-D `f64` array as a vector.
pub(crate) fn read_vec(a: &ArtifactReader, name: &str) -> Result<Vec<f64>, StageError> {
    Ok(read_array::<f64, ndarray::Ix1>(a, name)?.to_vec())
}

/// Writes a 1-D `f64` array.
pub(crate) fn write_vec(
    w: &mut ArtifactWriter,
    name: &str,
    dim: &str,
    v: &[f64],
) -> Result<(), StageError> {
    w.array(name, &[dim], Array1::from(v.to_vec()).view().into_dyn())?;
    Ok(())
}

/// The serde field names of a struct (its attribute names), found by asking its `Deserialize`
/// impl which fields it expects.
pub fn field_names<T: DeserializeOwned>() -> Vec<String> {
    use serde::de::{self, Visitor};
    struct Probe<'a>(&'a mut Vec<String>);
    #[derive(Debug)]
    struct Stop;
    impl std::fmt::Display for Stop {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("probe")
        }
    }
    impl std::error::Error for Stop {}
    impl de::Error for Stop {
        fn custom<M: std::fmt::Display>(_: M) -> Self {
            Stop
        }
    }
    impl<'de> de::Deserializer<'de> for Probe<'_> {
        type Error = Stop;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Stop> {
            Err(Stop)
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Stop> {
            self.0.extend(fields.iter().map(|f| f.to_string()));
            Err(Stop)
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
            byte_buf option unit unit_struct newtype_struct seq tuple tuple_struct map enum
            identifier ignored_any
        }
    }
    let mut out = Vec::new();
    let _ = T::deserialize(Probe(&mut out));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize)]
    #[allow(dead_code)]
    struct Two {
        alpha: f64,
        #[serde(rename = "beta_name")]
        beta: Option<String>,
    }

    #[test]
    fn field_names_are_the_serde_names() {
        assert_eq!(field_names::<Two>(), vec!["alpha", "beta_name"]);
    }

    #[test]
    fn sequence_ids_name_the_coordinates() {
        assert_eq!(sequence_id(&[]), "0");
        let c = [("params".to_string(), 3), ("variant".to_string(), 1)];
        assert_eq!(sequence_id(&c), "params=3,variant=1");
    }
}
