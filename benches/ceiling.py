#!/usr/bin/env python3
"""What an axisymmetric reconstruction can score on the symmetry-broken families, from a cache
that ran a reconstruction pipeline (`pipelines/recon64.toml`).

    python3 benches/ceiling.py CACHE_DIR [NODE_SUBSTRING ...] [--run RUN_JSON]

For every `evaluate` node and symmetry-broken family (deformation, density noise; the sphere's
inclusion is modelled by the default model), and for each scored sequence, it scores the
*symmetric truth* of the same simulation (the `truth` artifact of the identity variant with the
same `frames_key`) against the sequence's own truth, exactly as `evaluate` scores a volume:
support voxels (x² + y² ≤ R²), peak = max − min of the sequence's truth over all its frames,
PSNR per frame, mean over the frames with fitted views. That is the score of a reconstruction
that gets the axisymmetric part exactly and none of the perturbation. Beside it: the field's
and Abel's scores from the evaluation, and the share of the perturbation's energy (its MSE
inside the support) that a reconstruction must recover to score Abel + 2 dB even with its
axisymmetric part exact (issue 12's target for these families). With
`--run` (a run record from `CACHE_DIR/runs/`), only the evaluations of that run.

Needs numpy and zarr (the CI's venv: `$HOME/.cache/sdt-venv/bin/python`).
"""
import json
import os
import sys

import numpy as np
import zarr

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from recon_table import artifacts  # noqa: E402  (the same cache walk)


def support(grid, radius):
    nx, ny, dx, dy = grid["nx"], grid["ny"], grid["dx"], grid["dy"]
    x = (np.arange(nx) + 0.5 - nx / 2) * dx
    y = (np.arange(ny) + 0.5 - ny / 2) * dy
    return np.hypot(x[None, :], y[:, None]) <= radius


def ceiling(truth_dir, truth_attrs, sym_dir, frames):
    v = np.asarray(zarr.open_group(truth_dir, mode="r")["volume"][:], dtype=np.float64)
    w = np.asarray(zarr.open_group(sym_dir, mode="r")["volume"][:], dtype=np.float64)
    mask = support(truth_attrs["grid"], float(truth_attrs["radius"]))
    peak = float(v.max() - v.min())
    out = []
    for t in frames:
        mse = float(((v[t] - w[t])[:, mask] ** 2).mean())
        out.append(10 * np.log10(peak * peak / mse))
    return float(np.mean(out))


def db_to_mse(db):
    return 10 ** (-db / 10)


def main():
    cache, want = sys.argv[1], sys.argv[2:]
    in_run = None
    if "--run" in want:
        i = want.index("--run")
        in_run = {n["key"] for n in json.load(open(want[i + 1]))["nodes"]}
        want = want[:i] + want[i + 2:]
    truths, evals = {}, []
    for d, a in artifacts(cache):
        kind = a.get("sdt", {}).get("kind")
        if kind == "truth":
            truths[a["sdt"]["node"]] = (d, a)
        elif kind == "evaluate" and (in_run is None or os.path.basename(d) in in_run):
            evals.append((d, a))
    symmetric = {
        a["sequence"]["frames_key"]: d
        for d, a in truths.values()
        if a.get("variant") == "identity"
    }
    print("| node | sequence | family | A | symmetric truth dB (ceiling without the perturbation) "
          "| field dB | Abel dB | field − ceiling | perturbation energy to recover for Abel + 2 dB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for d, a in sorted(evals, key=lambda da: da[1]["sdt"]["node"]):
        node = a["sdt"]["node"]
        if want and not any(w in node for w in want):
            continue
        full = {c["sequence_id"]: c for c in json.load(open(f"{d}/files/evaluation.json"))["cases"]}
        for c in a["cases"]:
            td, ta = truths.get(c["truth"]["node"], (None, None))
            if ta is None or ta.get("variant") in ("identity", "sphere"):
                continue
            sym = symmetric.get(ta["sequence"]["frames_key"])
            if sym is None:
                continue
            case = full[c["id"]]
            frames = [t for t, v in enumerate(case["fitted_views"]) if v]
            top = ceiling(td, ta, sym, frames)
            field = case["volume"]["fitted_frames"]["psnr"]
            abel = next((b["volume"]["fitted_frames"]["psnr"] for b in case["baselines"]
                         if b["method"] == "abel"), float("nan"))
            share = max(1.0 - db_to_mse(abel + 2.0) / db_to_mse(top), 0.0)
            print(f"| {node} | {c['id']} | {ta['variant']} | {ta['physical']['atwood']} | "
                  f"{top:.2f} | {field:.2f} | {abel:.2f} | {field - top:+.2f} | {share:.0%} |")


if __name__ == "__main__":
    main()
