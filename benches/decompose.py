#!/usr/bin/env python3
"""Where a reconstruction's error is: its axisymmetric part against the rest.

    python3 benches/decompose.py CACHE_DIR RUN_JSON EVALUATE_NODE [BASELINE_STAGE [FRAMES]]

For every sequence an `evaluate` node of the run (`CACHE_DIR/runs/ID.json`) scored, splits the
field's volume and the `truth` volume, frame by frame over the first `FRAMES` frames (default 4:
`recon64.toml`'s fitted frames), into their azimuthal means about the axis (per z slice, in
radial bins one voxel wide) and the rest, and prints the mean support PSNR (peak = the truth
frame's maximum, so the whole can differ from `evaluate`'s own by about 0.1 dB) of the whole,
of the axisymmetric parts' difference and of the rest's difference. With `BASELINE_STAGE`
(default `baseline_v4`), the same for that stage's Abel inversion of the sequence where the run
has it. Needs zarr-python and numpy (`.ci/run`'s venv, `$HOME/.cache/sdt-venv`).

The radial binning is a discretisation of its own: a symmetric volume's "rest" is not zero
(about 29.5 dB at 64³ for a sharp interface), but it is the same in the field and the truth and
cancels in their difference (over 54 dB for a good symmetric fit).
"""
import glob
import json
import os
import sys

import numpy as np
import zarr


def azimuthal(v, bins, count):
    out = np.empty_like(v)
    for z in range(v.shape[0]):
        s = np.bincount(bins.ravel(), weights=v[z].ravel(), minlength=count.size)
        out[z] = (s / np.maximum(count, 1))[bins]
    return out


def main():
    cache, run_json, node = sys.argv[1:4]
    baseline = sys.argv[4] if len(sys.argv) > 4 else "baseline_v4"
    frames = range(int(sys.argv[5]) if len(sys.argv) > 5 else 4)
    keys = {n["id"]: n["key"] for n in json.load(open(run_json))["nodes"]}
    art = lambda k: f"{cache}/artifacts/{k[:2]}/{k}"
    ev = art(keys[node])
    cases = json.load(open(f"{ev}/zarr.json"))["attributes"]["cases"]
    rec = zarr.open_array(f"{ev}/reconstruction", mode="r")
    truth = {}
    for p in glob.glob(f"{cache}/artifacts/*/*/zarr.json"):
        try:
            a = json.load(open(p))["attributes"]
        except (OSError, KeyError, ValueError):
            continue
        if a.get("sdt", {}).get("kind") == "truth":
            truth[a["sequence"]["id"]] = (os.path.dirname(p), a["variant"])
    print("| sequence | family | method | whole dB | axisymmetric part dB | the rest dB |")
    print("|---|---|---|---|---|---|")
    for i, case in enumerate(cases):
        sid = case["id"]
        path, variant = truth[sid]
        t = np.asarray(zarr.open_group(path, mode="r")["volume"])
        n = t.shape[-1]
        c = (np.arange(n) + 0.5) / n * 2 - 1
        x, y = np.meshgrid(c, c, indexing="ij")
        r = np.sqrt(x**2 + y**2)
        support = r <= 1
        bins = np.minimum((r * n / 2).astype(int), n // 2)
        count = np.bincount(bins.ravel(), minlength=n // 2 + 1)

        def scores(vol):
            out = []
            for f in frames:
                peak = t[f].max()
                fa, ta = azimuthal(vol[f], bins, count), azimuthal(t[f], bins, count)
                db = lambda e: 10 * np.log10(peak**2 / (e[:, support] ** 2).mean())
                out.append((db(vol[f] - t[f]), db(fa - ta), db((vol[f] - fa) - (t[f] - ta))))
            return np.mean(out, axis=0)

        print("| {} | {} | field | {:.2f} | {:.2f} | {:.2f} |".format(
            sid, variant, *scores(np.asarray(rec[i]))))
        bk = keys.get(f"{baseline}[{sid}]")
        if bk:
            attrs = json.load(open(f"{art(bk)}/zarr.json"))["attributes"]
            vols = zarr.open_array(f"{art(bk)}/reconstruction", mode="r")
            for j, m in enumerate(attrs["methods"]):
                name = m if isinstance(m, str) else m.get("name", str(m))
                if "abel" in str(name).lower() and vols.shape[0] > j:
                    print("| {} | {} | {} | {:.2f} | {:.2f} | {:.2f} |".format(
                        sid, variant, name, *scores(np.asarray(vols[j]))))


if __name__ == "__main__":
    main()
