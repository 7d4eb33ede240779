#!/usr/bin/env python3
"""What an axisymmetric reconstruction can reach at most on the symmetry-broken families, from
a cache that ran a reconstruction pipeline with the `identity` family beside them
(`pipelines/recon64.toml`).

    python3 benches/oracle_table.py CACHE_DIR FITTED_FRAMES

For every `truth` artifact of a symmetry-broken family (deformation, density noise), the
"oracle" is the `identity` truth of the same (g, A, a0) point: the very axisymmetric state the
perturbation was applied to, which no reconstruction from projections knows. It prints the
support volume PSNR of that oracle against the perturbed truth, as `evaluate` scores a
reconstruction (inside the cylinder r <= R, peak = max - min of the perturbed truth over all
its frames, mean over the first FITTED_FRAMES frames, the frames with fitted views). A
reconstruction that places nothing of the perturbation scores at most about this; what it
scores above it, it has recovered of the perturbation. Needs numpy and zarr (zarr-python 3).
"""
import glob
import json
import sys

import numpy as np
import zarr


def truths(cache):
    out = {}
    for p in sorted(glob.glob(f"{cache}/artifacts/*/*/zarr.json")):
        try:
            a = json.load(open(p))["attributes"]
        except (OSError, KeyError, ValueError):
            continue
        node = a.get("sdt", {}).get("node", "")
        if a.get("sdt", {}).get("kind") == "truth":
            out[node] = (p[: -len("zarr.json")], a)
    return out


def point(node):
    # `truth[params=3,perturb=2]` -> "3"
    return node.split("params=")[1].split(",")[0].rstrip("]")


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    cache, fitted = sys.argv[1], int(sys.argv[2])
    tr = truths(cache)
    identity = {point(n): d for n, (d, a) in tr.items() if a["variant"] == "identity"}
    print("| point (A, k·a0 via a0) | family | oracle support PSNR (dB) |")
    print("|---|---|---|")
    for node in sorted(tr):
        d, a = tr[node]
        if a["variant"] in ("identity", "sphere") or point(node) not in identity:
            continue
        vol = np.asarray(zarr.open_array(d + "volume", mode="r")[:])
        ref = zarr.open_array(identity[point(node)] + "volume", mode="r")
        peak = float(vol.max() - vol.min())
        n = vol.shape[-1]
        c = (n - 1) / 2
        yy, xx = np.mgrid[0:n, 0:n]
        inside = np.hypot(yy - c, xx - c) <= n / 2
        scores = []
        for t in range(min(fitted, vol.shape[0])):
            e = ((np.asarray(ref[t]) - vol[t]) ** 2)[:, inside].mean()
            scores.append(10 * np.log10(peak**2 / e))
        ph = a["physical"]
        print(
            f"| {node} (A = {ph['atwood']}, a0 = {ph['amplitude']:.4f}) | {a['variant']} "
            f"| {np.mean(scores):.2f} |"
        )


if __name__ == "__main__":
    main()
