//! Artifacts: Zarr v3 stores with named arrays, content attributes, attached files and a
//! provenance record.
//!
//! An artifact is a directory that is a Zarr v3 group. Its root `zarr.json` carries two kinds of
//! attributes: the stage's *content* attributes (at the top level, e.g. `times`, `diagnostics`),
//! and `sdt`, the [`Provenance`] record (node, key, parameters, input digests, host, timings…).
//! Arrays are children of the root (`/density`, `/projections`), with `dimension_names` so that
//! xarray names their axes. Other files a stage attaches (figures) live under `files/`.
//!
//! ## Digest
//! The artifact's [`Digest`](crate::key::Digest) covers exactly its content: every array's name, data type, shape,
//! dimension names, array attributes and element bytes (little-endian, C order), every attached
//! file's name and bytes, and the content attributes — never the provenance, which holds wall
//! times and host names. Two runs that compute the same thing therefore publish artifacts with
//! the same digest, which is what lets downstream nodes stay cached (early cutoff).

mod digest;
mod elem;
mod error;
mod reader;
mod records;
mod store;
mod verify;
mod writer;

pub use digest::{array_digest, artifact_digest};
pub use elem::{AnyArray, Elem};
pub use error::ArtifactError;
pub use reader::ArtifactReader;
pub use records::{ArrayRecord, InputRecord, KeyRecipe, Provenance};
pub use store::{chunk_shape, store_array};
pub use writer::{ArrayStream, ArtifactWriter, ZSTD_LEVEL};

/// The artifact layout version, recorded in every artifact.
pub const ARTIFACT_FORMAT: u32 = 1;

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::path::{Path, PathBuf};

    use ndarray::ArrayD;
    use serde_json::Value as Json;

    use super::*;
    use crate::key::{Digest, Key};

    fn prov(
        arrays: &BTreeMap<String, ArrayRecord>,
        files: &BTreeMap<String, Digest>,
        digest: Digest,
    ) -> Provenance {
        Provenance {
            format: ARTIFACT_FORMAT,
            node: "n".into(),
            pipeline: "p".into(),
            recipe: KeyRecipe {
                kind: "k".into(),
                version: 1,
                schema: 1,
                params: Json::Null,
                seed: None,
                inputs: BTreeMap::new(),
            },
            key: Key::from_bytes([1; 32]),
            digest,
            arrays: arrays.clone(),
            files: files.clone(),
            sdt_version: "0".into(),
            wall_seconds: 0.0,
            threads: 1,
            host: "h".into(),
            started: String::new(),
            finished: String::new(),
        }
    }

    fn write(dir: &Path, scale: f32) -> Provenance {
        let mut w = ArtifactWriter::create(dir).unwrap();
        let a = ndarray::Array3::<f32>::from_shape_fn((3, 4, 5), |(t, z, r)| {
            scale * (t * 100 + z * 10 + r) as f32
        });
        w.array("density", &["t", "z", "r"], a.view().into_dyn())
            .unwrap();
        w.array(
            "times",
            &["t"],
            ndarray::arr1(&[0.0f64, 0.5, 1.0]).view().into_dyn(),
        )
        .unwrap();
        w.attr("note", "hello").unwrap();
        w.file("fig.png", b"not really a png").unwrap();
        w.finish(prov).unwrap()
    }

    #[test]
    fn round_trip_and_digest_is_content_only() {
        let tmp = tempfile::tempdir().unwrap();
        let p1 = write(&tmp.path().join("a"), 1.0);
        let p2 = write(&tmp.path().join("b"), 1.0);
        let p3 = write(&tmp.path().join("c"), 2.0);
        assert_eq!(p1.digest, p2.digest);
        assert_ne!(p1.digest, p3.digest);
        let r = ArtifactReader::open(&tmp.path().join("a")).unwrap();
        let d: ArrayD<f32> = r.read("density").unwrap();
        assert_eq!(d.shape(), [3, 4, 5]);
        assert_eq!(d[[2, 3, 4]], 234.0);
        let s: ArrayD<f32> = r.read_subset("density", &[1..2, 0..4, 2..4]).unwrap();
        assert_eq!(s.shape(), [1, 4, 2]);
        assert_eq!(s[[0, 1, 0]], 112.0);
        assert_eq!(r.attr::<String>("note").unwrap(), "hello");
        assert_eq!(r.file("fig.png").unwrap(), b"not really a png");
        assert!(r.verify().is_empty(), "{:?}", r.verify());
        assert!(r.read::<f64>("density").is_err());
        assert!(r.read::<f32>("nope").is_err());
    }

    #[test]
    fn an_array_streamed_in_slabs_is_the_array_written_whole() {
        let tmp = tempfile::tempdir().unwrap();
        let a = ndarray::Array4::<f32>::from_shape_fn((5, 3, 40, 50), |(s, t, z, x)| {
            ((s * 7 + t * 3 + z) as f32).sin() * x as f32
        });
        let whole = {
            let mut w = ArtifactWriter::create(&tmp.path().join("whole")).unwrap();
            w.array("v", &["s", "t", "z", "x"], a.view().into_dyn())
                .unwrap();
            w.finish(prov).unwrap()
        };
        let streamed = {
            let mut w = ArtifactWriter::create(&tmp.path().join("streamed")).unwrap();
            let mut st = w
                .array_stream::<f32>("v", &["s", "t", "z", "x"], &[5, 3, 40, 50])
                .unwrap();
            // Uneven pieces, one of them empty, one cutting a chunk.
            for r in [0..2, 2..2, 2..3, 3..5] {
                st.push(a.slice(ndarray::s![r, .., .., ..]).into_dyn())
                    .unwrap();
            }
            assert!(
                st.push(a.slice(ndarray::s![0..1, .., .., ..]).into_dyn())
                    .is_err(),
                "a slab past the end"
            );
            st.finish(&mut w).unwrap();
            w.finish(prov).unwrap()
        };
        assert_eq!(whole.arrays, streamed.arrays);
        assert_eq!(whole.digest, streamed.digest);
        let r = ArtifactReader::open(&tmp.path().join("streamed")).unwrap();
        assert_eq!(r.read::<f32>("v").unwrap(), a.into_dyn());
        assert!(r.verify().is_empty(), "{:?}", r.verify());

        let mut w = ArtifactWriter::create(&tmp.path().join("short")).unwrap();
        let mut st = w.array_stream::<f32>("v", &["s", "x"], &[3, 2]).unwrap();
        assert!(
            st.push(ndarray::Array2::<f32>::zeros((1, 3)).view().into_dyn())
                .is_err()
        );
        st.push(ndarray::Array2::<f32>::zeros((2, 2)).view().into_dyn())
            .unwrap();
        let e = st.finish(&mut w).unwrap_err().to_string();
        assert!(e.contains("2 of 3 slabs"), "{e}");
    }

    #[test]
    fn verify_catches_changed_bytes() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("a");
        write(&dir, 1.0);
        std::fs::write(dir.join("files").join("fig.png"), b"tampered").unwrap();
        let r = ArtifactReader::open(&dir).unwrap();
        let problems = r.verify();
        assert_eq!(problems.len(), 1, "{problems:?}");
        // Corrupt a chunk of an array too.
        let chunk = walk(&dir.join("density"))
            .into_iter()
            .find(|p| p.components().any(|c| c.as_os_str() == "c"))
            .unwrap();
        std::fs::write(&chunk, b"garbage").unwrap();
        let problems = ArtifactReader::open(&dir).unwrap().verify();
        assert!(
            problems.iter().any(|p| p.contains("density")),
            "{problems:?}"
        );
    }

    fn walk(dir: &Path) -> Vec<PathBuf> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                out.extend(walk(&p))
            } else {
                out.push(p)
            }
        }
        out
    }

    #[test]
    fn chunks_stay_near_the_target() {
        assert_eq!(chunk_shape(&[20, 72, 128, 128], 4), vec![1, 36, 128, 128]);
        assert_eq!(chunk_shape(&[3, 4], 4), vec![3, 4]);
        assert_eq!(chunk_shape(&[0], 4), vec![1]);
    }
}
