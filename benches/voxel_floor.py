#!/usr/bin/env python3
"""How far a truth volume, sampled on its grid, is from its own exact line integrals.

    python3 benches/voxel_floor.py CACHE_DIR RUN_JSON SEQUENCE [SEQUENCE ...]

For each sequence id of the run (`CACHE_DIR/runs/ID.json`, which names its `truth[...]` and
`project[...]` nodes), projects the `truth` volume at 0° in parallel beam (a sum along the
rays, which are aligned with the grid there, times the voxel pitch) and compares it with the
`project` artifact's exact, noise-free line integrals (`projections_clean`) of the same frame
and view, in units of the Poisson noise of the noisy ones (variance `e^p / i0`): χ²/N for one
view, four times it (what it is in a mean of 4 views, the profile solve's units, if every
view misses alike), and the share of it in the columns at the support's rim (|u| ≥ 0.95 R,
where the voxels cut the cylinder's edge). Prints the first and the middle frame. Needs zarr-python and numpy (`.ci/run`'s
venv, `$HOME/.cache/sdt-venv`).
"""
import glob
import json
import sys

import numpy as np
import zarr


def main():
    cache, run_json = sys.argv[1:3]
    keys = {n["id"]: n["key"] for n in json.load(open(run_json))["nodes"]}
    art = lambda k: glob.glob(f"{cache}/artifacts/{k[:2]}/{k}")[0]
    print("| sequence | frame | one view χ²/N | noise alone | × 4 (a mean of 4 views) | at the rim |")
    print("|---|---|---|---|---|---|")
    for sid in sys.argv[3:]:
        t_path, p_path = art(keys[f"truth[{sid}]"]), art(keys[f"project[{sid}]"])
        attrs = json.load(open(f"{p_path}/zarr.json"))["attributes"]
        dx = attrs["grid"]["dx"]
        radius = float(attrs["radius"])
        noise = attrs["sdt"]["params"]["noise"]
        if noise.get("model") != "poisson":
            sys.exit(f"{sid}: the noise model is {noise.get('model')}, not poisson")
        i0 = noise["i0"]
        if abs(attrs["geometry"]["angles"][0]) > 1e-12:
            sys.exit(f"{sid}: view 0 is not at 0°")
        volume = zarr.open_group(t_path, mode="r")["volume"]
        g = zarr.open_group(p_path, mode="r")
        clean, noisy = g["projections_clean"], g["projections"]
        for f in sorted({0, volume.shape[0] // 2}):
            t = np.asarray(volume[f])
            c, n = np.asarray(clean[f, 0]), np.asarray(noisy[f, 0])
            voxels = t.sum(axis=1) * dx
            var = np.exp(c) / i0
            e = (c - voxels) ** 2 / var
            nu = c.shape[1]
            u = (np.arange(nu) + 0.5 - nu / 2) * dx
            rim = e[:, np.abs(u) >= 0.95 * radius].sum() / e.sum()
            floor = e.mean()
            print(
                f"| {sid} | {f} | {floor:.3f} | {np.mean((n - c) ** 2 / var):.3f} | "
                f"{4 * floor:.2f} | {rim:.2f} |"
            )


if __name__ == "__main__":
    main()
