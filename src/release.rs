//! `sdt release`: a self-contained dataset directory made from a pipeline's cached artifacts.
//!
//! ```text
//! DIR/
//!   data.zarr/        Zarr v3 group, metadata consolidated into its zarr.json
//!     frames/NAME/        2D frames [t, z, r] of each simulate/import node
//!     projections/NAME/   projections [t, view, v, u] of each sequence (project node)
//!     volumes/NAME/       voxels [t, z, y, x] of each projected volume (unless --no-volumes)
//!     splits/NAME/        roles [sequence, t, view] of each split node
//!     samples/            one row per (sequence, t, view): columns [sample]
//!   manifest.json     every array's dtype, shape, dims and digest; the keys behind each group
//!   pipeline.toml     the pipeline text that made it
//!   README.md         the dataset card
//!   verify.py         re-computes every digest (numpy + zarr + blake3; no sdt)
//! ```
//! The layout, axes, units and attributes are specified in `docs/dataset-format.md`.
//!
//! ## Design
//! A release is a pure function of the plan and the cached artifacts: [`release`] reads them
//! (everything must be computed; `sdt release` runs the pipeline first through the same code path
//! as `sdt run`, so a warm cache computes nothing) and writes no time stamp, host or path, so that
//! releasing the same pipeline twice gives byte-identical directories. Release inputs are found by
//! stage *kind* (see [`inputs`]), never by stage name. Each array's manifest digest is
//! [`crate::artifact::array_digest`] of the released array (name = last path component, with its
//! dtype, shape, dimension names, attributes and bytes): arrays copied from an artifact therefore
//! carry the same digest as that artifact's array record (checked while writing), and a digest of
//! the whole dataset is blake3 over the sorted (path, digest) pairs.
//!
//! Volumes are rebuilt from the lazy `lift`/`perturb` artifacts with
//! `sdt_volume::LiftedSequence::from_profiles` and `sdt_volume::materialize_perturbed` (or copied
//! when the artifact materialised them): they are the ground truth that reconstructions are judged
//! against, so they are in by default; `--no-volumes` leaves them out (the paper set's 108 × 25 ×
//! 128³ float32 voxels are 23 GB before compression). One sequence is held in memory at a time.

pub mod card;
pub mod inputs;
pub mod samples;
pub mod splits;
pub mod store;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ndarray::{Array1, Array4, ArrayViewD, s};
use serde::Serialize;
use serde_json::{Map, Value as Json, json};

use crate::Error;
use crate::artifact::{AnyArray, ArtifactReader, Elem};
use crate::cache::Cache;
use crate::key::{Digest, Key};
use crate::plan::Plan;
use crate::schema::projections::Projections;
use crate::schema::volume::Volume;
use inputs::{Inputs, Source};
use samples::{SequenceFacts, Values};
use store::{ArrayEntry, StoreWriter};

/// The release layout version, in the manifest and the root attributes.
pub const RELEASE_FORMAT: u32 = 1;

/// What to release, and where.
#[derive(Debug, Clone)]
pub struct ReleaseOptions {
    /// The dataset directory to create.
    pub out: PathBuf,
    /// Rebuild and include the voxel volumes.
    pub volumes: bool,
    /// Replace `out` if it exists and is not empty.
    pub force: bool,
    /// The command line that made it, as the card shows it (no absolute paths, for determinism).
    pub command: String,
}

/// What a release wrote.
#[derive(Debug, Clone, Serialize)]
pub struct ReleaseSummary {
    /// The dataset directory.
    pub out: PathBuf,
    /// Sequences (projection groups).
    pub sequences: usize,
    /// 2D-frame groups.
    pub frames: usize,
    /// Volume groups.
    pub volumes: usize,
    /// Split groups.
    pub splits: usize,
    /// Rows of the samples table.
    pub samples: usize,
    /// Arrays written.
    pub arrays: usize,
    /// Bytes on disk.
    pub bytes: u64,
    /// blake3 over every array's path and digest.
    pub dataset_digest: Digest,
}

/// A node behind a released group, as the manifest names it.
#[derive(Debug, Clone, Serialize)]
pub struct NodeRef {
    /// Node id.
    pub node: String,
    /// Stage kind.
    pub kind: String,
    /// Key.
    pub key: Key,
    /// Artifact digest.
    pub digest: Digest,
}

impl NodeRef {
    fn of(s: &Source) -> Self {
        Self {
            node: s.id.clone(),
            kind: s.kind.clone(),
            key: s.key,
            digest: s.digest,
        }
    }
}

/// `DIR/manifest.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest {
    /// [`RELEASE_FORMAT`].
    pub format: u32,
    /// The sdt version that wrote it.
    pub sdt_version: String,
    /// `{ "name", "file": "pipeline.toml", "digest" }` (blake3 of the pipeline text).
    pub pipeline: Json,
    /// How array digests are made.
    pub digest_recipe: String,
    /// blake3 over every array's path and digest (sorted by path).
    pub dataset_digest: Digest,
    /// Group path → the nodes it was made from.
    pub groups: BTreeMap<String, Vec<NodeRef>>,
    /// Array path (under `data.zarr/`) → dtype, shape, dims, digest, origin.
    pub arrays: BTreeMap<String, ArrayEntry>,
    /// The other files, by name → blake3 of their bytes.
    pub files: BTreeMap<String, String>,
}

/// `verify.py`, written into every release: re-computes every digest with numpy, zarr and blake3
/// (no sdt needed).
pub const VERIFY_PY: &str = include_str!("release/verify.py");

/// The digest recipe in one paragraph, as `manifest.json`'s `digest_recipe` (specified in full in
/// `docs/dataset-format.md`, "Digests").
pub const DIGEST_RECIPE: &str = "integers are little-endian; len(x) is a u64 byte count; \
each array: blake3(b\"sdt-array\\0\" + len(name) + name (last path component) + data_type (no length) + \
u64(ndim) + u64 per axis + (len(dim) + dim) per dimension name + len(A) + A + elements (little-endian, \
C order)), where A is the canonical encoding of the array's zarr.json attributes: null n; bool b + 1 byte; \
integer u + u64 (>= 0) or i + i64 (< 0); other numbers f + f64 bits (-0.0 as 0.0); string s + len + UTF-8; \
list a + u64(count) + items; object m + u64(count) + (len(key) + key + value) sorted by key bytes. \
dataset_digest: blake3(b\"sdt-release\\0\" + u32(format) + (len(path) + path + 32 digest bytes) per array \
in path order). files: blake3 of each file's bytes. verify.py recomputes them all.";

fn io(context: impl Into<String>) -> impl FnOnce(std::io::Error) -> Error {
    let context = context.into();
    move |source| Error::Io { context, source }
}

fn obj(pairs: impl IntoIterator<Item = (&'static str, Json)>) -> Map<String, Json> {
    pairs.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
}

/// Writes the release of `plan` from `cache` (every release node must be cached).
///
/// # Errors
/// If `opts.out` exists and is not empty (without `force`), a release node is not cached, an
/// artifact does not have the layout of `docs/artifacts.md`, or writing fails. Nothing is left at
/// `opts.out` on failure: the release is written beside it and renamed into place.
pub fn release(plan: &Plan, cache: &Cache, opts: &ReleaseOptions) -> Result<ReleaseSummary, Error> {
    let out = &opts.out;
    if out.exists() {
        let empty = std::fs::read_dir(out)
            .map_err(io(format!("reading {}", out.display())))?
            .next()
            .is_none();
        if !empty && !opts.force {
            return Err(Error::User(format!(
                "{} exists and is not empty; choose another --out or pass --force to replace it",
                out.display()
            )));
        }
    }
    let inputs = inputs::gather(plan, cache)?;
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(io(format!("creating {}", parent.display())))?;
    let base = out
        .file_name()
        .ok_or_else(|| Error::User(format!("--out {} names no directory", out.display())))?
        .to_string_lossy()
        .into_owned();
    let tmp = parent.join(format!(".{base}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let written = write_release(plan, &inputs, &tmp, opts);
    let mut summary = match written {
        Ok(s) => s,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    // Into place: the old directory (empty, or replaced with --force) is moved aside first.
    if out.exists() {
        let old = parent.join(format!(".{base}.old-{}", std::process::id()));
        std::fs::rename(out, &old).map_err(io(format!("moving {} aside", out.display())))?;
        std::fs::rename(&tmp, out).map_err(io(format!("renaming into {}", out.display())))?;
        std::fs::remove_dir_all(&old).map_err(io(format!("removing {}", old.display())))?;
    } else {
        std::fs::rename(&tmp, out).map_err(io(format!("renaming into {}", out.display())))?;
    }
    summary.out = out.clone();
    Ok(summary)
}

fn write_release(
    plan: &Plan,
    inputs: &Inputs,
    dir: &Path,
    opts: &ReleaseOptions,
) -> Result<ReleaseSummary, Error> {
    let mut w = StoreWriter::create(&dir.join("data.zarr"))?;
    let mut groups: BTreeMap<String, Vec<NodeRef>> = BTreeMap::new();

    if !inputs.frames.is_empty() {
        w.group("frames", obj([("long_name", json!("2D (r, z) frames"))]))?;
    }
    for f in &inputs.frames {
        let path = format!("frames/{}", f.name);
        copy_group(&mut w, f, &path)?;
        groups.insert(path, vec![NodeRef::of(f)]);
    }

    let facts: Vec<SequenceFacts> = inputs
        .sequences
        .iter()
        .map(|s| SequenceFacts::read(&s.projections))
        .collect::<Result<_, _>>()?;
    if !inputs.sequences.is_empty() {
        w.group("projections", obj([("long_name", json!("radiographs"))]))?;
    }
    for (seq, f) in inputs.sequences.iter().zip(&facts) {
        let p = &seq.projections;
        let path = format!("projections/{}", p.name);
        copy_group(&mut w, p, &path)?;
        if !p.artifact.has_array("u") && !p.artifact.has_array("v") {
            detector_coords(&mut w, p, f, &path)?;
        }
        groups.insert(path, vec![NodeRef::of(p)]);
    }

    let mut volumes = 0;
    if opts.volumes && !inputs.volumes.is_empty() {
        w.group("volumes", obj([("long_name", json!("3D volumes"))]))?;
        for v in &inputs.volumes {
            let path = format!("volumes/{}", v.name);
            write_volume(&mut w, v, &path)?;
            groups.insert(path, vec![NodeRef::of(v)]);
            volumes += 1;
        }
    }

    let released = splits::reorder(inputs)?;
    let split_names: Vec<String> = released
        .iter()
        .map(|s| inputs.splits[s.source].name.clone())
        .collect();
    if !released.is_empty() {
        w.group("splits", obj([("long_name", json!("evaluation splits"))]))?;
    }
    for (s, name) in released.iter().zip(&split_names) {
        let src = &inputs.splits[s.source];
        let path = format!("splits/{name}");
        let mut attrs = s.attrs.clone();
        attrs.insert(
            "sequences".into(),
            json!(
                inputs
                    .sequences
                    .iter()
                    .zip(&s.held_out)
                    .map(|(q, h)| json!({ "name": q.projections.name, "node": q.projections.id, "held_out": h }))
                    .collect::<Vec<_>>()
            ),
        );
        attrs.insert("source".into(), source_attr(src));
        w.group(&path, attrs)?;
        let mut a = src.artifact.array_attrs("roles")?;
        a.insert("categories".into(), json!(s.role_names));
        let roles_path = format!("{path}/roles");
        let e = w.array(
            &roles_path,
            &["sequence", "t", "view"],
            s.roles.view().into_dyn(),
            a,
            "derived",
        )?;
        if e.digest == src.artifact.array_record("roles")?.digest {
            w.set_origin(&roles_path, "copied");
        }
        groups.insert(path, vec![NodeRef::of(src)]);
    }

    let columns = samples::table(inputs, &facts, &released, &split_names)?;
    let nsamples = columns.first().map_or(0, |c| c.values.len());
    if !inputs.sequences.is_empty() {
        w.group(
            "samples",
            obj([
                ("long_name", json!("per-sample metadata")),
                ("rows", json!("one per (sequence, t, view), in that order")),
                ("num_samples", json!(nsamples)),
            ]),
        )?;
        for c in &columns {
            let path = format!("samples/{}", c.name);
            match &c.values {
                Values::U8(v) => col(&mut w, &path, v, &c.attrs)?,
                Values::U32(v) => col(&mut w, &path, v, &c.attrs)?,
                Values::F64(v) => col(&mut w, &path, v, &c.attrs)?,
            }
        }
        let mut all: Vec<NodeRef> = inputs
            .sequences
            .iter()
            .map(|s| NodeRef::of(&s.projections))
            .collect();
        all.extend(inputs.frames.iter().map(NodeRef::of));
        all.extend(inputs.volumes.iter().map(NodeRef::of));
        all.extend(inputs.splits.iter().map(NodeRef::of));
        groups.insert("samples".into(), all);
    }

    let sequences_attr: Vec<Json> = inputs
        .sequences
        .iter()
        .zip(&facts)
        .map(|(s, f)| {
            let p = &s.projections;
            let id = p
                .artifact
                .attrs()
                .get("sequence")
                .and_then(|v| v.get("id"))
                .cloned()
                .unwrap_or(Json::Null);
            json!({
                "name": p.name,
                "id": id,
                "node": p.id,
                "projections": format!("projections/{}", p.name),
                "frames": s.frames.map(|f| format!("frames/{}", inputs.frames[f].name)),
                "volume": s.volume.filter(|_| volumes > 0).map(|v| format!("volumes/{}", inputs.volumes[v].name)),
                "physical": f.physical,
                "variant": f.variant,
                "num_frames": f.time.len(),
                "num_views": f.angles.len(),
            })
        })
        .collect();
    let root_attrs = obj([
        ("title", json!(format!("sdt dataset `{}`", plan.spec.name))),
        (
            "release",
            json!({ "format": RELEASE_FORMAT, "sdt_version": env!("CARGO_PKG_VERSION"), "pipeline": plan.spec.name, "pipeline_digest": plan.spec.digest }),
        ),
        (
            "conventions",
            json!(
                "sdt dataset format 1 (docs/dataset-format.md): frames [t, z, r], volumes [t, z, y, x], projections [t, view, v, u]; lengths in domain units, angles in radians"
            ),
        ),
        ("sequences", json!(sequences_attr)),
        ("num_samples", json!(nsamples)),
    ]);
    let arrays = w.finish(root_attrs)?;

    let dataset_digest = {
        let mut h = blake3::Hasher::new();
        h.update(b"sdt-release\0");
        h.update(&RELEASE_FORMAT.to_le_bytes());
        for (path, e) in &arrays {
            h.update(&(path.len() as u64).to_le_bytes());
            h.update(path.as_bytes());
            h.update(e.digest.as_bytes());
        }
        Digest::from_bytes(*h.finalize().as_bytes())
    };

    let pipeline_text = plan.spec.source.text.as_bytes();
    std::fs::write(dir.join("pipeline.toml"), pipeline_text)
        .map_err(io("writing pipeline.toml"))?;
    let readme = card::render(&card::CardInputs {
        plan,
        inputs,
        facts: &facts,
        splits: &released,
        split_names: &split_names,
        arrays: &arrays,
        volumes: volumes > 0,
        samples: nsamples,
        dataset_digest,
        command: &opts.command,
    });
    std::fs::write(dir.join("README.md"), &readme).map_err(io("writing README.md"))?;
    std::fs::write(dir.join("verify.py"), VERIFY_PY).map_err(io("writing verify.py"))?;
    let files = BTreeMap::from([
        (
            "README.md".to_string(),
            blake3::hash(readme.as_bytes()).to_hex().to_string(),
        ),
        (
            "pipeline.toml".to_string(),
            blake3::hash(pipeline_text).to_hex().to_string(),
        ),
        (
            "verify.py".to_string(),
            blake3::hash(VERIFY_PY.as_bytes()).to_hex().to_string(),
        ),
    ]);
    let manifest = Manifest {
        format: RELEASE_FORMAT,
        sdt_version: env!("CARGO_PKG_VERSION").into(),
        pipeline: json!({ "name": plan.spec.name, "file": "pipeline.toml", "digest": plan.spec.digest }),
        digest_recipe: DIGEST_RECIPE.into(),
        dataset_digest,
        groups,
        arrays: arrays.clone(),
        files,
    };
    std::fs::write(
        dir.join("manifest.json"),
        serde_json::to_vec_pretty(&manifest).expect("json"),
    )
    .map_err(io("writing manifest.json"))?;

    Ok(ReleaseSummary {
        out: dir.to_path_buf(),
        sequences: inputs.sequences.len(),
        frames: inputs.frames.len(),
        volumes,
        splits: released.len(),
        samples: nsamples,
        arrays: arrays.len(),
        bytes: dir_size(dir),
        dataset_digest,
    })
}

fn dir_size(p: &Path) -> u64 {
    std::fs::read_dir(p).map_or(0, |rd| {
        rd.flatten()
            .map(|e| {
                let path = e.path();
                if path.is_dir() {
                    dir_size(&path)
                } else {
                    e.metadata().map_or(0, |m| m.len())
                }
            })
            .sum()
    })
}

fn source_attr(s: &Source) -> Json {
    json!({ "node": s.id, "kind": s.kind, "key": s.key, "digest": s.digest })
}

fn col<T: Elem>(
    w: &mut StoreWriter,
    path: &str,
    v: &[T],
    attrs: &Map<String, Json>,
) -> Result<(), Error> {
    let a = ArrayViewD::from_shape(ndarray::IxDyn(&[v.len()]), v).expect("1-D");
    w.array(path, &["sample"], a, attrs.clone(), "derived")?;
    Ok(())
}

/// Copies every array of an artifact into group `path`, with the artifact's content attributes
/// as the group's plus `source`; checks each digest against the artifact's.
fn copy_group(w: &mut StoreWriter, s: &Source, path: &str) -> Result<(), Error> {
    let mut attrs = s.artifact.attrs().clone();
    attrs.insert("source".into(), source_attr(s));
    w.group(path, attrs)?;
    for name in s.artifact.provenance().arrays.keys() {
        copy_array(w, &s.artifact, name, &format!("{path}/{name}"))?;
    }
    Ok(())
}

fn copy_array(
    w: &mut StoreWriter,
    a: &ArtifactReader,
    name: &str,
    path: &str,
) -> Result<(), Error> {
    let rec = a.array_record(name)?;
    let dims: Vec<&str> = rec.dims.iter().map(String::as_str).collect();
    let data = AnyArray::read(a, name)?;
    let attrs = a.array_attrs(name)?;
    let d = sdt_engine::with_any_array!(&data, x => w.array(path, &dims, x.view(), attrs, "copied")?.digest);
    if d != rec.digest {
        return Err(Error::Failed(format!(
            "array `{name}` of {} reads back with digest {}, but its record says {}: the cache \
             is damaged (`sdt cache verify`)",
            a.provenance().node,
            d.short(),
            rec.digest.short()
        )));
    }
    Ok(())
}

/// Pixel-centre coordinates `u [u]` and `v [v]` of the detector (docs/conventions.md).
fn detector_coords(
    w: &mut StoreWriter,
    p: &Source,
    f: &SequenceFacts,
    path: &str,
) -> Result<(), Error> {
    let det = match &f.geometry {
        sdt_xray::Geometry::Parallel(b) => &b.detector,
        sdt_xray::Geometry::Cone(c) => &c.detector,
    };
    let shape = &p.artifact.array_record("projections")?.shape;
    if shape[2] != det.nv as u64 || shape[3] != det.nu as u64 {
        return Err(Error::Failed(format!(
            "{}: projections of shape {shape:?} do not match the detector's {} rows × {} columns",
            p.id, det.nv, det.nu
        )));
    }
    let v_centre = match det.v_centre {
        Some(c) => c,
        None => {
            let g = Projections::open(&p.artifact)?.attrs.grid;
            g.z0 + g.nz as f64 * g.dz / 2.0
        }
    };
    let u = Array1::from_shape_fn(det.nu, |i| {
        (i as f64 + 0.5 - det.nu as f64 / 2.0) * det.du + det.offset_u
    });
    let v = Array1::from_shape_fn(det.nv, |i| {
        v_centre + (i as f64 + 0.5 - det.nv as f64 / 2.0) * det.dv + det.offset_v
    });
    let units = |what: &str| {
        obj([
            ("long_name", json!(what)),
            (
                "units",
                json!("domain length units (in the detector plane)"),
            ),
        ])
    };
    w.array(
        &format!("{path}/u"),
        &["u"],
        u.view().into_dyn(),
        units("detector column centre"),
        "derived",
    )?;
    w.array(
        &format!("{path}/v"),
        &["v"],
        v.view().into_dyn(),
        units("detector row centre (height)"),
        "derived",
    )?;
    Ok(())
}

/// `volumes/NAME`: the voxels `volume [t, z, y, x]`, `time`, and the centres `x`, `y`, `z`.
fn write_volume(w: &mut StoreWriter, s: &Source, path: &str) -> Result<(), Error> {
    let a = &s.artifact;
    let volume = Volume::open(a)?;
    let grid = volume.attrs.grid;
    let mut attrs = a.attrs().clone();
    attrs.insert("source".into(), source_attr(s));
    w.group(path, attrs)?;
    let fail = |e: &dyn std::fmt::Display| Error::Failed(format!("volume of {}: {e}", s.id));
    let vol_attrs = obj([
        ("long_name", json!("density")),
        ("units", json!("simulation density units")),
    ]);
    if volume.has_voxels() {
        copy_array(w, a, "volume", &format!("{path}/volume"))?;
    } else {
        let perts = &volume.attrs.perturbations;
        let seq = volume.lifted()?;
        let nt = seq.num_frames();
        let mut vol = Array4::<f32>::zeros((nt, grid.nz, grid.ny, grid.nx));
        for t in 0..nt {
            let v = sdt_volume::materialize_perturbed(&seq, perts, t).map_err(|e| fail(&e))?;
            vol.slice_mut(s![t, .., .., ..]).assign(&v);
        }
        w.array(
            &format!("{path}/volume"),
            &["t", "z", "y", "x"],
            vol.view().into_dyn(),
            vol_attrs,
            "derived",
        )?;
    }
    copy_array(w, a, "time", &format!("{path}/time"))?;
    let coord = |n: usize, f: &dyn Fn(usize) -> f64| Array1::from_shape_fn(n, f);
    let xs = coord(grid.nx, &|i| {
        (i as f64 + 0.5 - grid.nx as f64 / 2.0) * grid.dx
    });
    let ys = coord(grid.ny, &|j| {
        (j as f64 + 0.5 - grid.ny as f64 / 2.0) * grid.dy
    });
    let zs = coord(grid.nz, &|k| grid.z0 + (k as f64 + 0.5) * grid.dz);
    for (name, c) in [("x", xs), ("y", ys), ("z", zs)] {
        w.array(
            &format!("{path}/{name}"),
            &[name],
            c.view().into_dyn(),
            obj([
                ("long_name", json!(format!("voxel centre {name}"))),
                ("units", json!("domain length units")),
            ]),
            "derived",
        )?;
    }
    Ok(())
}
