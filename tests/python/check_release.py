#!/usr/bin/env python3
"""Checks an `sdt release` directory with zarr-python, independently of sdt.

    check_release.py DIR [EXPECT]

DIR is the release; EXPECT (optional: without it values are not compared) is a directory that
sdt's test wrote: `expect.json` lists arrays as sdt
reads them (from the cache artifacts, or rebuilt with sdt's own library), each as a raw
little-endian file beside it. The checker asserts that:

- the store opens through its consolidated metadata and holds exactly the manifest's arrays, with
  their dtypes, shapes and dimension names;
- every expected array is equal, bit for bit, to the released one;
- the attributes say what the format promises (docs/dataset-format.md): root `release` and
  `sequences`, each group's `source` key as in the manifest, `categories` on coded columns;
- the samples table agrees with the arrays it indexes (angles, times, frames, physical
  parameters, frames keys) and with the splits;
- the splits are consistent: held-out sequences have only finetune/test_sequence roles, the others
  none of those, and there is something to train on.

Exit status 0 and a last line `check_release: N passed, 0 failed` when everything holds.
"""

import json
import os
import sys

import numpy as np
import zarr

FAILURES = []
PASSED = [0]


def check(cond, msg):
    if cond:
        PASSED[0] += 1
    else:
        FAILURES.append(msg)
        print("FAIL:", msg, file=sys.stderr)


def same_bits(a, b):
    a = np.ascontiguousarray(a)
    b = np.ascontiguousarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def main():
    out = sys.argv[1]
    expect_dir = sys.argv[2] if len(sys.argv) > 2 else None
    manifest = json.load(open(os.path.join(out, "manifest.json")))
    expect = json.load(open(os.path.join(expect_dir, "expect.json"))) if expect_dir else {"arrays": []}
    for f in ("pipeline.toml", "README.md"):
        check(os.path.isfile(os.path.join(out, f)), f"{f} is in the release")
    readme = open(os.path.join(out, "README.md")).read()
    check(manifest["dataset_digest"] in readme, "the card names the dataset digest")

    root = zarr.open_consolidated(os.path.join(out, "data.zarr"), mode="r")
    cm = root.metadata.consolidated_metadata
    check(cm is not None, "root has consolidated metadata")

    # Every manifest array, as zarr-python sees it.
    arrays = manifest["arrays"]
    for path, e in arrays.items():
        a = root[path]
        check(isinstance(a, zarr.Array), f"{path} is an array")
        check(a.dtype == np.dtype(e["dtype"]), f"{path}: dtype {a.dtype} vs manifest {e['dtype']}")
        check(list(a.shape) == e["shape"], f"{path}: shape {a.shape} vs manifest {e['shape']}")
        check(
            list(a.metadata.dimension_names or []) == e["dims"],
            f"{path}: dimension_names {a.metadata.dimension_names} vs manifest {e['dims']}",
        )
        check(e["origin"] in ("copied", "derived"), f"{path}: origin {e['origin']}")
    found = []

    def walk(g, prefix):
        for name, node in g.members():
            p = f"{prefix}{name}"
            if isinstance(node, zarr.Array):
                found.append(p)
            else:
                walk(node, p + "/")

    walk(root, "")
    check(sorted(found) == sorted(arrays), f"store arrays {sorted(set(found) ^ set(arrays))} differ from the manifest")

    # Values, against sdt's own reading.
    for e in expect["arrays"]:
        raw = np.fromfile(os.path.join(expect_dir, e["file"]), dtype=np.dtype(e["dtype"]).newbyteorder("<"))
        want = raw.reshape(e["shape"]).astype(np.dtype(e["dtype"]))
        got = root[e["path"]][...]
        check(same_bits(got, want), f"{e['path']}: values differ from sdt's reading ({e['source']})")
    check(expect_dir is None or len(expect["arrays"]) > 0, "sdt's test gave values to compare")

    # Root attributes.
    ra = root.attrs.asdict()
    check(ra["release"]["format"] == 1, "release format 1")
    check(ra["release"]["pipeline_digest"] == manifest["pipeline"]["digest"], "pipeline digest in root and manifest")
    seqs = ra["sequences"]
    for g, nodes in manifest["groups"].items():
        if g == "samples":
            continue
        src = root[g].attrs["source"]
        check(src["key"] == nodes[0]["key"] and src["node"] == nodes[0]["node"], f"{g}: source attribute matches the manifest")

    # Samples against the arrays they index.
    sm = root["samples"]
    cols = {k: a[...] for k, a in sm.arrays()}
    n = sum(s["num_frames"] * s["num_views"] for s in seqs)
    check(ra["num_samples"] == n, f"num_samples {ra['num_samples']} = Σ T·V = {n}")
    for k, c in cols.items():
        check(c.shape == (n,), f"samples/{k} has {n} rows")
        a = sm[k]
        if "categories" in a.attrs:
            check(int(c.max(initial=0)) < len(a.attrs["categories"]), f"samples/{k}: codes within categories")
    for k in ("sequence", "frames_key", "geometry", "noise", "variant"):
        check("categories" in sm[k].attrs, f"samples/{k} has categories")
    seq_names = sm["sequence"].attrs["categories"]
    check(seq_names == [s["name"] for s in seqs], "sequence categories are the root's sequences")
    frames_keys = sm["frames_key"].attrs["categories"]
    variants = sm["variant"].attrs["categories"]
    row = 0
    for si, s in enumerate(seqs):
        p = root[s["projections"]]
        T, V = s["num_frames"], s["num_views"]
        sl = slice(row, row + T * V)
        row += T * V
        check(p["projections"].shape[:2] == (T, V), f"{s['name']}: projections are [T, V, ...]")
        check(np.all(cols["sequence"][sl] == si), f"{s['name']}: sequence codes")
        tt = np.repeat(np.arange(T), V)
        vv = np.tile(np.arange(V), T)
        check(np.array_equal(cols["t"][sl], tt) and np.array_equal(cols["view"][sl], vv), f"{s['name']}: row order t, view")
        check(same_bits(cols["angle"][sl], p["angles"][...][vv]), f"{s['name']}: angle = angles[view]")
        check(same_bits(cols["time"][sl], p["time"][...][tt]), f"{s['name']}: time = time[t]")
        phys = p.attrs["physical"]
        for col, key in (("gravity", "gravity"), ("atwood", "atwood"), ("amplitude", "amplitude")):
            check(np.all(cols[col][sl] == phys[key]), f"{s['name']}: {col} = physical.{key}")
        check(phys == s["physical"], f"{s['name']}: root and group agree on physical")
        check(all(variants[c] == p.attrs["variant"] for c in cols["variant"][sl]), f"{s['name']}: variant")
        if s["frames"] is not None:
            fr = root[s["frames"]]
            fkey = manifest["groups"][s["frames"]][0]["key"]
            check(all(frames_keys[c] == fkey for c in cols["frames_key"][sl]), f"{s['name']}: frames_key is the key of {s['frames']}")
            check(same_bits(fr["time"][...][cols["frame"][sl]], cols["time"][sl]), f"{s['name']}: frames time[frame] = time")
            check(fr["density"].shape[0] > int(cols["frame"][sl].max()), f"{s['name']}: frame indices within frames")
        else:
            check(all(frames_keys[c] == "none" for c in cols["frames_key"][sl]), f"{s['name']}: no frames key")
        noise = sm["noise"].attrs["categories"]
        pp = p.attrs["project_params"]["noise"]
        check(all(noise[c] == pp["model"] for c in cols["noise"][sl]), f"{s['name']}: noise model")
        if s["volume"] is not None:
            vol = root[s["volume"]]
            g = vol.attrs["grid"]
            check(vol["volume"].shape == (T, g["nz"], g["ny"], g["nx"]), f"{s['volume']}: [t, z, y, x] on its grid")
            check(float(vol["volume"][...].min()) >= 0.0, f"{s['volume']}: densities are non-negative")
            for ax, nn in (("x", "nx"), ("y", "ny"), ("z", "nz")):
                check(vol[ax].shape == (g[nn],), f"{s['volume']}: {ax} centres")
            nsph = cols["sphere_count"][sl]
            check((p.attrs["variant"] == "identity") <= bool(np.all(nsph == 0)), f"{s['name']}: identity has no spheres")
        u = p["u"][...]
        check(np.allclose(u, -u[::-1]) or p.attrs["geometry"]["detector"].get("offset_u", 0) != 0, f"{s['name']}: u centres symmetric about the axis")

    # Splits.
    splits = root["splits"] if "splits" in root else None
    for name, sp in ([] if splits is None else splits.groups()):
        roles = sp["roles"][...]
        role_names = sp["roles"].attrs["categories"]
        check(role_names[:6] == ["unused", "train", "test_view", "test_time", "finetune", "test_sequence"], f"split {name}: role names")
        check(roles.shape[0] == len(seqs), f"split {name}: one row per sequence")
        row = 0
        for si, s in enumerate(seqs):
            T, V = s["num_frames"], s["num_views"]
            got = cols[f"role_{name}"][row : row + T * V].reshape(T, V)
            row += T * V
            check(np.array_equal(got, roles[si, :T, :V]), f"split {name}: samples role column = roles[{s['name']}]")
            held = sp.attrs["sequences"][si]["held_out"]
            r = set(np.unique(roles[si]).tolist())
            if held:
                check(r <= {0, 4, 5} and 5 in r, f"split {name}: held-out {s['name']} has roles {r}")
            elif held is not None:
                check(not (r & {4, 5}), f"split {name}: training sequence {s['name']} has roles {r}")
        check(int((roles == 1).sum()) > 0, f"split {name}: something to train on")

    # xarray, when it is installed, picks up the dimension names.
    try:
        import xarray as xr  # noqa: F401
    except ImportError:
        xr = None
    if xr is not None:
        s0 = seqs[0]
        # As the card says to.
        store = os.path.join(out, "data.zarr")
        ds = xr.open_zarr(store, group=s0["projections"]).set_coords(["time", "angles"])
        check(ds["projections"].dims == ("t", "view", "v", "u"), f"xarray dims {ds['projections'].dims}")
        check(ds["time"].dims == ("t",) and "u" in ds.coords, "xarray coordinates")
        tab = xr.open_zarr(store, group="samples").to_dataframe()
        check(len(tab) == n, "xarray reads the samples table")
        tree = xr.open_datatree(store, engine="zarr")
        check(s0["projections"] in [p.lstrip("/") for p in tree.groups], "xarray opens the tree")

    print(f"check_release: {PASSED[0]} passed, {len(FAILURES)} failed")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
