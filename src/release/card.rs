//! The dataset card, `DIR/README.md`: what is inside, how it was made, how to load it.
//! Everything in it comes from the release itself, so it is as deterministic as the data.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::inputs::Inputs;
use super::samples::{NOISE_MODELS, SequenceFacts};
use super::splits::ReleasedSplit;
use super::store::ArrayEntry;
use crate::key::Digest;
use crate::plan::Plan;

/// What the card is made from.
pub struct CardInputs<'a> {
    /// The plan.
    pub plan: &'a Plan,
    /// The release's inputs.
    pub inputs: &'a Inputs,
    /// Per sequence.
    pub facts: &'a [SequenceFacts],
    /// Splits.
    pub splits: &'a [ReleasedSplit],
    /// Their names.
    pub split_names: &'a [String],
    /// Arrays written.
    pub arrays: &'a BTreeMap<String, ArrayEntry>,
    /// Whether volumes are in.
    pub volumes: bool,
    /// Rows of the samples table.
    pub samples: usize,
    /// The dataset digest.
    pub dataset_digest: Digest,
    /// The command that made it.
    pub command: &'a str,
}

fn shape(e: &ArrayEntry) -> String {
    let dims: Vec<String> = e
        .dims
        .iter()
        .zip(&e.shape)
        .map(|(d, n)| format!("{d}={n}"))
        .collect();
    format!("{} [{}]", e.dtype, dims.join(", "))
}

fn values(xs: impl IntoIterator<Item = f64>) -> String {
    let mut v: Vec<f64> = xs.into_iter().collect();
    v.sort_by(f64::total_cmp);
    v.dedup();
    v.iter()
        .map(|x| format!("{x}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Renders the card.
pub fn render(c: &CardInputs<'_>) -> String {
    let mut s = String::new();
    let plan = c.plan;
    let name = &plan.spec.name;
    let _ = writeln!(s, "# sdt dataset `{name}`\n");
    if let Some(d) = &plan.spec.description {
        let _ = writeln!(s, "{d}\n");
    }
    let _ = writeln!(
        s,
        "Synthetic dynamic X-ray tomography of Rayleigh–Taylor mixing: 2D axisymmetric (r, z) \
         hydrodynamic frames, the 3D volumes they revolve into, and radiographs of those volumes, \
         with evaluation splits and one metadata row per radiograph. Made by sdt {} from \
         `pipeline.toml` (blake3 `{}`).\n",
        env!("CARGO_PKG_VERSION"),
        plan.spec.digest
    );
    let _ = writeln!(s, "Dataset digest: `{}`.\n", c.dataset_digest);

    // What is inside.
    let _ = writeln!(s, "## What is inside\n");
    let _ = writeln!(
        s,
        "`data.zarr` is a Zarr v3 group with consolidated metadata. Axis orders, units and \
         attributes follow sdt's dataset format 1 (`docs/dataset-format.md` in the sdt \
         repository); every array names its dimensions.\n"
    );
    let _ = writeln!(s, "| group | count | arrays (first group) |\n|---|---|---|");
    let mut kinds: Vec<(&str, usize)> = vec![
        ("frames", c.inputs.frames.len()),
        ("projections", c.inputs.sequences.len()),
    ];
    if c.volumes {
        kinds.push(("volumes", c.inputs.volumes.len()));
    }
    kinds.push(("splits", c.splits.len()));
    for (g, n) in kinds {
        if n == 0 {
            continue;
        }
        let prefix = c
            .arrays
            .keys()
            .find(|k| k.starts_with(&format!("{g}/")))
            .map(|k| k.rsplit_once('/').map_or("", |x| x.0).to_string())
            .unwrap_or_default();
        let arrays: Vec<String> = c
            .arrays
            .iter()
            .filter(|(k, _)| k.rsplit_once('/').map(|x| x.0) == Some(prefix.as_str()))
            .map(|(k, e)| format!("`{}` {}", k.rsplit('/').next().unwrap_or(k), shape(e)))
            .collect();
        let _ = writeln!(s, "| `{g}/` | {n} | {} |", arrays.join("; "));
    }
    if c.samples > 0 {
        let ncols = c
            .arrays
            .keys()
            .filter(|k| k.starts_with("samples/"))
            .count();
        let _ = writeln!(
            s,
            "| `samples/` | {} rows | {ncols} columns `[sample]`: sequence, t, time, frame, \
             frames_key, view, angle, gravity, atwood, amplitude, geometry, noise, noise_level, \
             blur, variant, sphere_*, deformation_amplitude, density_noise_amplitude, role_* |",
            c.samples
        );
    }
    let total: u64 = c
        .arrays
        .values()
        .map(|e| {
            e.shape.iter().product::<u64>()
                * sdt_engine::artifact::AnyArray::element_size(&e.dtype).unwrap_or(1) as u64
        })
        .sum();
    let _ = writeln!(
        s,
        "\n{} arrays, {total} bytes uncompressed. `manifest.json` lists every array with its \
         dtype, shape, dimension names and blake3 digest, and the pipeline nodes (and their \
         cache keys) behind every group.\n",
        c.arrays.len()
    );
    if !c.volumes && !c.inputs.volumes.is_empty() {
        let _ = writeln!(
            s,
            "Volumes were left out (`--no-volumes`); `sdt release` without it rebuilds them.\n"
        );
    }

    // Sequences and parameters.
    if !c.facts.is_empty() {
        let _ = writeln!(s, "## Sequences and parameters\n");
        let f = c.facts;
        let _ = writeln!(
            s,
            "- gravity g: {}\n- Atwood number A: {}\n- initial amplitude a0: {}\n- variants: {}\n",
            values(f.iter().map(|x| x.physical.gravity)),
            values(f.iter().map(|x| x.physical.atwood)),
            values(f.iter().map(|x| x.physical.amplitude)),
            {
                let mut v: Vec<&str> = f.iter().map(|x| x.variant.as_str()).collect();
                v.sort_unstable();
                v.dedup();
                v.join(", ")
            }
        );
        let _ = writeln!(
            s,
            "| sequence | g | A | a0 | variant | frames | views | noise | 2D frames |\n|---|---|---|---|---|---|---|---|---|"
        );
        for (q, f) in c.inputs.sequences.iter().zip(c.facts) {
            let (code, level) = f.noise();
            let noise = match code {
                0 => "none".to_string(),
                _ => format!("{} {level}", NOISE_MODELS[code as usize]),
            };
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | {} | {} | {} | {} | {noise} | {} |",
                q.projections.name,
                f.physical.gravity,
                f.physical.atwood,
                f.physical.amplitude,
                f.variant,
                f.time.len(),
                f.angles.len(),
                q.frames
                    .map_or("(imported volume)".to_string(), |f| format!(
                        "`frames/{}`",
                        c.inputs.frames[f].name
                    ))
            );
        }
        let _ = writeln!(s);

        // Geometry and noise (of the first sequence; the table above shows per-sequence noise).
        let f0 = &f[0];
        let _ = writeln!(s, "## Geometry and detector\n");
        let deg: Vec<f64> = f0.angles.iter().map(|a| a.to_degrees()).collect();
        let (det, extra) = match &f0.geometry {
            sdt_xray::Geometry::Parallel(b) => (&b.detector, "parallel beam".to_string()),
            sdt_xray::Geometry::Cone(cb) => (
                &cb.detector,
                format!(
                    "cone beam, source {} and detector {} from the axis (magnification {:.4})",
                    cb.source_distance,
                    cb.detector_distance,
                    cb.magnification()
                ),
            ),
        };
        let _ = writeln!(
            s,
            "- {extra}; {} views from {:.3}° to {:.3}° (θ about the z axis, see \
             `docs/conventions.md`)\n- detector {} columns × {} rows, pitch {} × {} (domain \
             units)\n- attenuation κ = {} (μ = κ·ρ); output: {}\n- noise: {}; blur σ = {} px\n",
            deg.len(),
            deg.first().copied().unwrap_or(0.0),
            deg.last().copied().unwrap_or(0.0),
            det.nu,
            det.nv,
            det.du,
            det.dv,
            f0.params.attenuation,
            serde_json::to_value(f0.params.output)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            serde_json::to_string(&f0.params.noise).unwrap_or_default(),
            f0.params.blur
        );
    }

    // Splits.
    if !c.splits.is_empty() {
        let _ = writeln!(s, "## Splits\n");
        for (sp, name) in c.splits.iter().zip(c.split_names) {
            let mut counts = vec![0usize; sp.role_names.len()];
            for &r in &sp.roles {
                counts[r as usize] += 1;
            }
            let held: Vec<&str> = c
                .inputs
                .sequences
                .iter()
                .zip(&sp.held_out)
                .filter(|(_, h)| **h == Some(true))
                .map(|(q, _)| q.projections.name.as_str())
                .collect();
            let roles: Vec<String> = sp
                .role_names
                .iter()
                .zip(&counts)
                .map(|(n, k)| format!("{n} {k}"))
                .collect();
            let _ = writeln!(
                s,
                "- `splits/{name}`: samples per role: {}; held-out sequences: {}",
                roles.join(", "),
                if held.is_empty() {
                    "none".to_string()
                } else {
                    held.iter()
                        .map(|h| format!("`{h}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                }
            );
            for key in ["train_frames", "train_views", "finetune_views"] {
                if let Some(v) = sp.attrs.get(key) {
                    let _ = writeln!(s, "  - {key}: {v}");
                }
            }
        }
        let _ = writeln!(s);
    }

    // Loading.
    let first = c
        .inputs
        .sequences
        .first()
        .map_or("NAME".to_string(), |q| q.projections.name.clone());
    let _ = writeln!(s, "## Loading it\n");
    let _ = writeln!(
        s,
        "```python\nimport zarr\n\nroot = zarr.open_consolidated(\"data.zarr\", mode=\"r\")\n\
         p = root[\"projections/{first}\"]\np[\"projections\"][:]          # [t, view, v, u]\n\
         p[\"angles\"][:], p[\"time\"][:]  # θ (rad) per view, time per frame\n\
         p.attrs[\"physical\"]         # {{\"gravity\", \"atwood\", \"amplitude\"}}\n\n\
         samples = root[\"samples\"]\nrows = {{k: a[:] for k, a in samples.arrays()}}\n\
         seq_names = samples[\"sequence\"].attrs[\"categories\"]  # codes -> names\n```\n"
    );
    let _ = writeln!(
        s,
        "With xarray (dimension names come from each array's `dimension_names`):\n\n\
         ```python\nimport xarray as xr\n\n\
         tree = xr.open_datatree(\"data.zarr\", engine=\"zarr\")  # every group\n\
         ds = xr.open_zarr(\"data.zarr\", group=\"projections/{first}\").set_coords([\"time\", \"angles\"])\n\
         table = xr.open_zarr(\"data.zarr\", group=\"samples\").to_dataframe()\n```\n"
    );

    // Checking it.
    let _ = writeln!(s, "## Checking it\n");
    let _ = writeln!(
        s,
        "```sh\npip install numpy zarr blake3\npython verify.py    # re-computes every digest in \
         manifest.json; exit 0 when all match\n```\n\n`verify.py` needs no sdt: it recomputes each \
         array's digest from its `zarr.json` and its elements, the digests of `README.md`, \
         `pipeline.toml` and itself, and the dataset digest `{}`. The recipe is \
         `digest_recipe` in `manifest.json` (specified in sdt's `docs/dataset-format.md`).\n",
        c.dataset_digest
    );

    // Provenance.
    let _ = writeln!(s, "## How it was made\n");
    let _ = writeln!(
        s,
        "`{}` with sdt {}: it ran pipeline `{name}` (`pipeline.toml` here), whose stages are:\n",
        c.command,
        env!("CARGO_PKG_VERSION")
    );
    for st in &plan.stages {
        let _ = writeln!(
            s,
            "- `{}`: kind `{}`, {} node{}",
            st.name,
            st.kind.kind(),
            st.count,
            if st.count == 1 { "" } else { "s" }
        );
    }
    let _ = writeln!(
        s,
        "\nEvery artifact is content-addressed: `manifest.json` gives each group's node ids, cache \
         keys and artifact digests. Running the same command again (same pipeline, same sdt \
         version) reproduces every digest bit for bit."
    );
    s
}
