//! `sdt release`: a tiny pipeline released twice (identical bytes, nothing recomputed), read back
//! by zarrs and by zarr-python (`tests/python/check_release.py`) against sdt's own reading of the
//! cache artifacts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use sdt::artifact::ArtifactReader;
use sdt::cache::Cache;
use serde_json::{Value as Json, json};
use zarrs::array::Array;
use zarrs::filesystem::FilesystemStore;

use super::fixture::{sdt, write};

/// sweep → simulate → lift → perturb → project → split, as small as the kinds allow: two
/// (g, A, a0) points × two variants = four sequences of 3 frames × 8 views of 16² pixels.
const TINY: &str = r#"
[pipeline]
name = "tiny"
description = "release test: 2 Atwood numbers x 2 variants, 3 frames, 8 views"
seed = 7

[stages.params]
kind = "sweep"
sweep.grid.atwood = [0.5, 0.8]

[stages.simulate]
kind = "simulate"
foreach = "params"
params = { g = 1.0, nr = 16, nz = 32, t_end = 3.0, time_unit = "growth", frames = 3 }

[stages.lift]
kind = "lift"
inputs = { frames = "simulate" }
params = { size = 16 }

[stages.perturb]
kind = "perturb"
inputs = { volume = "lift" }
sweep.points = [{ variant = "identity" }, { variant = "sphere" }]

[stages.project]
kind = "project"
inputs = { volume = "perturb" }
params = { num_views = 8, noise = { model = "poisson", i0 = 1e4 } }

[stages.split]
kind = "split"
inputs = { projections = "project[*]" }
params = { hold_out_sequences = 1, hold_out_time_fraction = 0.34, train_views = 2 }
"#;

fn release(pipeline: &Path, cache: &Path, out: &Path, extra: &[&str]) -> Json {
    let o = sdt()
        .arg("release")
        .arg(pipeline)
        .arg("--out")
        .arg(out)
        .arg("--cache")
        .arg(cache)
        .args(["--jobs", "2", "--json"])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "sdt release failed ({}):\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "release --json output is not JSON ({e}):\n{}",
            String::from_utf8_lossy(&o.stdout)
        )
    })
}

/// Every file under `dir`, by relative path.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn go(base: &Path, d: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                go(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    go(dir, dir, &mut out);
    out
}

fn le_bytes_zarr(store: &Arc<FilesystemStore>, path: &str, dtype: &str) -> Vec<u8> {
    let a = Array::open(store.clone(), &format!("/{path}")).unwrap();
    let all = a.subset_all();
    match dtype {
        "float32" => a
            .retrieve_array_subset::<Vec<f32>>(&all)
            .unwrap()
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect(),
        "float64" => a
            .retrieve_array_subset::<Vec<f64>>(&all)
            .unwrap()
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect(),
        "uint32" => a
            .retrieve_array_subset::<Vec<u32>>(&all)
            .unwrap()
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect(),
        "uint8" => a.retrieve_array_subset::<Vec<u8>>(&all).unwrap(),
        other => panic!("unexpected dtype {other} at {path}"),
    }
}

fn le_bytes_artifact(a: &ArtifactReader, name: &str, dtype: &str) -> Vec<u8> {
    match dtype {
        "float32" => a
            .read::<f32>(name)
            .unwrap()
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect(),
        "float64" => a
            .read::<f64>(name)
            .unwrap()
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect(),
        "uint8" => a.read::<u8>(name).unwrap().iter().copied().collect(),
        other => panic!("unexpected dtype {other} in {name}"),
    }
}

/// The voxels of a lazy volume artifact, rebuilt here with sdt-volume (not by the release code).
fn rebuild_volume(a: &ArtifactReader) -> Vec<u8> {
    let grid: sdt_volume::VolumeGrid = a.attr("grid").unwrap();
    let perts: Vec<sdt_volume::FramePerturbation> = a.attr("perturbations").unwrap();
    let profile = a
        .read::<f32>("profile")
        .unwrap()
        .into_dimensionality::<ndarray::Ix3>()
        .unwrap();
    let seq = sdt_volume::LiftedSequence::from_profiles(
        grid,
        profile,
        a.attr("radius").unwrap(),
        a.attr("supersample").unwrap(),
    )
    .unwrap();
    (0..seq.num_frames())
        .flat_map(|t| {
            sdt_volume::materialize_perturbed(&seq, &perts, t)
                .unwrap()
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect::<Vec<u8>>()
        })
        .collect()
}

/// Writes `expect/expect.json` and one raw file per array: copied arrays as sdt reads them from
/// the cache, volumes as sdt-volume rebuilds them, the rest as zarrs reads the release. Checks on
/// the way that zarrs reads the same bytes as the expectation.
fn write_expectations(cache: &Path, out: &Path, manifest: &Json, expect: &Path) -> usize {
    std::fs::create_dir_all(expect).unwrap();
    let cache = Cache::open(cache).unwrap();
    let store = Arc::new(FilesystemStore::new(out.join("data.zarr")).unwrap());
    let root = zarrs::group::Group::open(store.clone(), "/").unwrap();
    let consolidated = root
        .consolidated_metadata()
        .expect("the root group has consolidated metadata");
    let mut list = Vec::new();
    for (i, (path, e)) in manifest["arrays"].as_object().unwrap().iter().enumerate() {
        assert!(
            consolidated.metadata.contains_key(path.as_str()),
            "{path} is not in the consolidated metadata"
        );
        let dtype = e["dtype"].as_str().unwrap();
        let (group, name) = path.rsplit_once('/').unwrap();
        let released = le_bytes_zarr(&store, path, dtype);
        let (bytes, source) = if e["origin"] == "copied" {
            let node = &manifest["groups"][group][0];
            let key: sdt::key::Key = node["key"].as_str().unwrap().parse().unwrap();
            let a = cache.open_artifact(&key).unwrap();
            assert_eq!(
                a.array_record(name).unwrap().digest.to_hex(),
                e["digest"].as_str().unwrap(),
                "{path}: a copied array has its artifact's digest"
            );
            (
                le_bytes_artifact(&a, name, dtype),
                format!("cache artifact {}", node["node"]),
            )
        } else if name == "volume" {
            let node = &manifest["groups"][group][0];
            let key: sdt::key::Key = node["key"].as_str().unwrap().parse().unwrap();
            (
                rebuild_volume(&cache.open_artifact(&key).unwrap()),
                format!("sdt-volume rebuild of {}", node["node"]),
            )
        } else {
            (released.clone(), "zarrs reading of the release".to_string())
        };
        assert!(
            bytes == released,
            "{path}: zarrs reads other values than {source}"
        );
        let file = format!("{i}.bin");
        std::fs::write(expect.join(&file), &bytes).unwrap();
        list.push(json!({ "path": path, "dtype": dtype, "shape": e["shape"], "file": file, "source": source }));
    }
    let n = list.len();
    std::fs::write(
        expect.join("expect.json"),
        serde_json::to_vec_pretty(&json!({ "arrays": list })).unwrap(),
    )
    .unwrap();
    n
}

/// The Python to check with, or `None` (with the reason printed) when it cannot import zarr ≥ 3,
/// numpy, blake3 (for the release's `verify.py`) and xarray; with `SDT_REQUIRE_PYTHON=1` that is a
/// failure.
fn python() -> Option<PathBuf> {
    let py = std::env::var_os("SDT_PYTHON").map_or_else(|| PathBuf::from("python3"), PathBuf::from);
    let require = std::env::var("SDT_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let probe = Command::new(&py)
        .args([
            "-c",
            "import numpy, zarr, blake3, xarray, sys; sys.exit(0 if int(zarr.__version__.split('.')[0]) >= 3 else 3)",
        ])
        .output();
    let why = match probe {
        Ok(o) if o.status.success() => return Some(py),
        Ok(o) => format!(
            "{} cannot import numpy, zarr >= 3, blake3 and xarray ({}): {}",
            py.display(),
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => format!("{} cannot be started: {e}", py.display()),
    };
    assert!(
        !require,
        "SDT_REQUIRE_PYTHON=1 but {why}; .ci/run makes a venv with `pip install zarr numpy blake3 xarray`"
    );
    eprintln!(
        "SKIPPING the Python checks: {why} (set SDT_PYTHON to a Python with zarr >= 3, numpy, \
         blake3 and xarray; SDT_REQUIRE_PYTHON=1 makes this a failure)"
    );
    None
}

#[test]
fn release_is_complete_reproducible_and_readable_by_zarr_python() {
    let tmp = tempfile::tempdir().unwrap();
    let pipeline = write(tmp.path(), "tiny.toml", TINY);
    let cache = tmp.path().join("cache");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));

    let t0 = std::time::Instant::now();
    let first = release(&pipeline, &cache, &a, &[]);
    let cold = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let second = release(&pipeline, &cache, &b, &[]);
    let warm = t1.elapsed().as_secs_f64();
    // 2 simulate + 2 lift + 4 perturb + 4 project + 1 split (the sweep is no node of its own).
    let nodes = 13;
    assert_eq!(
        first["ran"].as_u64().unwrap() + first["cached"].as_u64().unwrap(),
        nodes,
        "{first}"
    );
    assert!(
        first["ran"].as_u64().unwrap() >= 13,
        "a cold cache computes: {first}"
    );
    assert_eq!(second["ran"], 0, "a warm cache computes nothing: {second}");
    assert_eq!(second["cached"], nodes);
    let summary = &first["release"];
    assert_eq!(summary["sequences"], 4);
    assert_eq!(summary["frames"], 2);
    assert_eq!(summary["volumes"], 4);
    assert_eq!(summary["splits"], 1);
    assert_eq!(summary["samples"], 4 * 3 * 8);
    eprintln!(
        "tiny release: cold {cold:.2} s (release part {:.3} s), warm {warm:.2} s (release part \
         {:.3} s), {} arrays, {} bytes",
        first["release_seconds"], second["release_seconds"], summary["arrays"], summary["bytes"]
    );

    // Releasing again gives the same bytes, manifest included.
    let (ta, tb) = (tree(&a), tree(&b));
    assert_eq!(
        ta.keys().collect::<Vec<_>>(),
        tb.keys().collect::<Vec<_>>(),
        "same files"
    );
    for (k, v) in &ta {
        assert!(*v == tb[k], "{k} differs between two releases");
    }
    for f in [
        "manifest.json",
        "pipeline.toml",
        "README.md",
        "data.zarr/zarr.json",
    ] {
        assert!(ta.contains_key(f), "{f} is in the release");
    }
    assert_eq!(ta["pipeline.toml"], TINY.as_bytes());

    let manifest: Json = serde_json::from_slice(&ta["manifest.json"]).unwrap();
    assert_eq!(manifest["dataset_digest"], summary["dataset_digest"]);
    let arrays = manifest["arrays"].as_object().unwrap();
    for p in [
        "frames/params0/density",
        "frames/params1/heavy_fraction",
        "projections/params0_perturb0/projections",
        "projections/params1_perturb1/angles",
        "projections/params1_perturb1/u",
        "volumes/params0_perturb1/volume",
        "splits/split/roles",
        "samples/angle",
        "samples/frames_key",
        "samples/role_split",
    ] {
        assert!(arrays.contains_key(p), "{p} missing: {:?}", arrays.keys());
    }
    assert_eq!(
        arrays["projections/params0_perturb0/projections"]["shape"],
        json!([3, 8, 16, 16])
    );
    assert_eq!(
        arrays["projections/params0_perturb0/projections"]["dims"],
        json!(["t", "view", "v", "u"])
    );
    assert_eq!(
        arrays["frames/params0/density"]["shape"],
        json!([3, 32, 16])
    );
    assert_eq!(arrays["frames/params0/density"]["origin"], "copied");
    assert_eq!(
        arrays["volumes/params0_perturb1/volume"]["origin"],
        "derived"
    );
    assert_eq!(
        arrays["volumes/params0_perturb1/volume"]["dims"],
        json!(["t", "z", "y", "x"])
    );
    let card = String::from_utf8(ta["README.md"].clone()).unwrap();
    for needle in [
        "sdt dataset `tiny`",
        "params1_perturb1",
        "zarr.open_consolidated",
        "splits/split",
    ] {
        assert!(card.contains(needle), "the card mentions {needle}:\n{card}");
    }

    // sdt's own reading, then zarr-python's.
    let expect = tmp.path().join("expect");
    let n = write_expectations(&cache, &a, &manifest, &expect);
    assert_eq!(n, arrays.len());
    if let Some(py) = python() {
        let (ok, text) = run_python(&py, &python_script("check_release.py"), &[&a, &expect]);
        assert!(ok, "check_release.py failed:\n{text}");
        assert!(text.contains(" passed, 0 failed"), "{text}");
        eprintln!("{}", text.trim());
    }

    // An existing release is not overwritten without --force; nothing of it changes.
    let o = sdt()
        .arg("release")
        .arg(&pipeline)
        .arg("--out")
        .arg(&a)
        .arg("--cache")
        .arg(&cache)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    assert!(
        tree(&a) == ta,
        "a refused release leaves the old one as it was"
    );

    // --no-volumes --force: the same digests for everything else, no volumes.
    let third = release(&pipeline, &cache, &a, &["--no-volumes", "--force"]);
    assert_eq!(third["ran"], 0);
    assert_eq!(third["release"]["volumes"], 0);
    let m3: Json =
        serde_json::from_slice(&std::fs::read(a.join("manifest.json")).unwrap()).unwrap();
    let a3 = m3["arrays"].as_object().unwrap();
    assert!(a3.keys().all(|k| !k.starts_with("volumes/")));
    assert!(!a.join("data.zarr/volumes").exists());
    for (k, v) in a3 {
        assert_eq!(v, &arrays[k], "{k} changed with --no-volumes");
    }
    let leftovers: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(
        leftovers.is_empty(),
        "temporary directories left: {leftovers:?}"
    );
}

/// A sequence projected from imported voxels has no 2D frames: the release copies the voxels,
/// writes no `frames/` group, and marks the samples' frames key `none`.
#[test]
fn imported_volumes_release_without_frames() {
    use ndarray_npy::WriteNpyExt;
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("vol.npy");
    let vol = ndarray::Array4::<f32>::from_shape_fn((2, 8, 8, 8), |(t, k, j, i)| {
        let (x, y) = (i as f32 - 3.5, j as f32 - 3.5);
        if x * x + y * y < 9.0 {
            1.0 + 0.1 * (t + k) as f32
        } else {
            0.0
        }
    });
    vol.write_npy(std::fs::File::create(&data).unwrap())
        .unwrap();
    let text = format!(
        r#"
[pipeline]
name = "imported"
[stages.mine]
kind = "import"
params = {{ path = {:?}, layout = "volumes", spacing = [0.25, 0.25, 0.25], dt = 0.5 }}
[stages.project]
kind = "project"
inputs = {{ volume = "mine" }}
params = {{ num_views = 4 }}
[stages.split]
kind = "split"
inputs = {{ projections = "project[*]" }}
params = {{ train_views = 2 }}
"#,
        data.display().to_string()
    );
    let pipeline = write(tmp.path(), "imported.toml", &text);
    let (cache, out) = (tmp.path().join("cache"), tmp.path().join("out"));
    let r = release(&pipeline, &cache, &out, &[]);
    assert_eq!(r["release"]["sequences"], 1);
    assert_eq!(r["release"]["frames"], 0);
    assert_eq!(r["release"]["volumes"], 1);
    let manifest: Json =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    let arrays = manifest["arrays"].as_object().unwrap();
    assert!(arrays.keys().all(|k| !k.starts_with("frames/")));
    assert_eq!(arrays["volumes/mine/volume"]["origin"], "copied");
    assert_eq!(arrays["volumes/mine/volume"]["shape"], json!([2, 8, 8, 8]));
    assert_eq!(arrays["projections/project/projections"]["shape"][1], 4);
    let store = Arc::new(FilesystemStore::new(out.join("data.zarr")).unwrap());
    let back = le_bytes_zarr(&store, "volumes/mine/volume", "float32");
    let want: Vec<u8> = vol.iter().flat_map(|x| x.to_le_bytes()).collect();
    assert!(back == want, "the imported voxels are released unchanged");
    let key = Array::open(store.clone(), "/samples/frames_key").unwrap();
    assert_eq!(key.attributes()["categories"], json!(["none"]));
    let frame = le_bytes_zarr(&store, "samples/frame", "uint32");
    let t: Vec<u8> = [0u32, 0, 0, 0, 1, 1, 1, 1]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    assert_eq!(frame, t, "without 2D frames, a sample's frame is its t");
    if let Some(py) = python() {
        let (ok, text) = run_python(&py, &python_script("check_release.py"), &[&out]);
        assert!(ok, "check_release.py failed:\n{text}");
    }
}

/// `tests/python/NAME`.
fn python_script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(name)
}

/// Runs `py script args…` and returns (success, stdout + stderr).
fn run_python(py: &Path, script: &Path, args: &[&Path]) -> (bool, String) {
    let o = Command::new(py).arg(script).args(args).output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// Flips the lowest bit of the byte at `offset` (from the end when negative) of `file`.
fn flip_byte(file: &Path, offset: i64) {
    let mut b = std::fs::read(file).unwrap();
    let i = if offset < 0 {
        b.len() - offset.unsigned_abs() as usize
    } else {
        offset as usize
    };
    b[i] ^= 1;
    std::fs::write(file, b).unwrap();
}

/// The release's own `verify.py` (numpy + zarr + blake3, no sdt) passes on a release and fails,
/// naming what changed, on copies with one byte flipped: in a chunk file, in one decoded element
/// (rewritten through zarr-python, so the chunk still decodes), in an array's attributes, in
/// `pipeline.toml` and in the manifest's dataset digest. The card's Python examples run as
/// written, and `xr.open_zarr` opens every group with the manifest's dimension names and zarr's
/// values (`tests/python/check_card.py`).
#[test]
fn verify_py_checks_every_digest_and_xarray_opens_the_release() {
    let tmp = tempfile::tempdir().unwrap();
    let pipeline = write(tmp.path(), "tiny.toml", TINY);
    let cache = tmp.path().join("cache");
    let rel = tmp.path().join("rel");
    release(&pipeline, &cache, &rel, &[]);
    let verify = rel.join("verify.py");
    assert_eq!(
        std::fs::read_to_string(&verify).unwrap(),
        sdt::release::VERIFY_PY,
        "every release ships verify.py"
    );
    let manifest: Json =
        serde_json::from_slice(&std::fs::read(rel.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(
        manifest["files"]["verify.py"],
        blake3::hash(sdt::release::VERIFY_PY.as_bytes())
            .to_hex()
            .to_string()
    );
    assert_eq!(manifest["digest_recipe"], sdt::release::DIGEST_RECIPE);
    let card = std::fs::read_to_string(rel.join("README.md")).unwrap();
    for needle in ["python verify.py", "xr.open_zarr", "zarr.open_consolidated"] {
        assert!(card.contains(needle), "the card shows {needle}");
    }
    let Some(py) = python() else { return };

    let narrays = manifest["arrays"].as_object().unwrap().len();
    let (ok, text) = run_python(&py, &verify, &[]);
    assert!(ok, "verify.py fails on a fresh release:\n{text}");
    assert!(
        text.contains(&format!("verify: OK, {narrays} arrays and 3 files match")),
        "{text}"
    );

    let array = "projections/params0_perturb0/projections";
    let chunk = {
        let mut d = rel.join("data.zarr").join(array).join("c");
        while d.is_dir() {
            let mut names: Vec<_> = std::fs::read_dir(&d)
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            names.sort();
            d = names.remove(0);
        }
        d.strip_prefix(&rel).unwrap().to_path_buf()
    };
    let rewrite_element = format!(
        "import zarr, numpy as np, sys\n\
         a = zarr.open_array(sys.argv[1] + '/data.zarr', path='{array}', mode='r+')\n\
         x = a[...]\nx.view(np.uint8).reshape(-1)[12345] ^= 1\na[...] = x\n"
    );
    type Tamper<'a> = (&'a str, &'a str, Box<dyn Fn(&Path) + 'a>);
    let cases: Vec<Tamper> = vec![
        (
            "a byte of a compressed chunk",
            array,
            Box::new(|d: &Path| flip_byte(&d.join(&chunk), 40)),
        ),
        (
            "one bit of one decoded element",
            "params0_perturb0/projections: digest",
            Box::new(|d: &Path| {
                let o = Command::new(&py)
                    .args(["-c", &rewrite_element])
                    .arg(d)
                    .output()
                    .unwrap();
                assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            }),
        ),
        (
            "an array's attributes",
            "projections/params0_perturb0/u: digest",
            Box::new(|d: &Path| {
                let f = d.join("data.zarr/projections/params0_perturb0/u/zarr.json");
                let text = std::fs::read_to_string(&f).unwrap();
                let at = text.find("\"long_name\"").expect("u has a long_name") + 14;
                flip_byte(&f, at as i64);
            }),
        ),
        (
            "pipeline.toml",
            "pipeline.toml",
            Box::new(|d: &Path| flip_byte(&d.join("pipeline.toml"), 10)),
        ),
        (
            "the dataset digest",
            "dataset_digest",
            Box::new(|d: &Path| {
                let f = d.join("manifest.json");
                let text = std::fs::read_to_string(&f).unwrap();
                let at = text.find("\"dataset_digest\": \"").unwrap() + 19;
                let c = text.as_bytes()[at];
                let mut b = text.into_bytes();
                b[at] = if c == b'0' { b'1' } else { b'0' };
                std::fs::write(&f, b).unwrap();
            }),
        ),
    ];
    for (i, (what, names, tamper)) in cases.iter().enumerate() {
        let copy = tmp.path().join(format!("tampered{i}"));
        copy_dir(&rel, &copy);
        tamper(&copy);
        let (ok, text) = run_python(&py, &copy.join("verify.py"), &[]);
        assert!(!ok, "verify.py passes with {what} flipped:\n{text}");
        assert!(
            text.contains("verify: FAILED") && text.contains(names),
            "with {what} flipped, verify.py names {names}:\n{text}"
        );
        eprintln!(
            "{what}: {}",
            text.lines()
                .find(|l| l.starts_with("MISMATCH"))
                .unwrap_or("")
        );
    }

    let (ok, text) = run_python(&py, &python_script("check_card.py"), &[&rel]);
    assert!(ok, "check_card.py failed:\n{text}");
    assert!(text.contains(" passed, 0 failed"), "{text}");
    eprintln!("{}", text.trim());
}
