#!/usr/bin/env python3
"""Tables for BENCHMARKS.md ("infer") from a cache that ran `pipelines/infer.toml`.

    python3 benches/infer_table.py CACHE_DIR [RUN_JSON]

Reads every `infer` artifact's root attributes (zarr.json; no sdt needed) and prints, per node:
recovery errors against the truth the projections record, interval coverage, forecast PSNR of
the frames no view saw (projections and support volume), the two baselines on the same cases,
and the wall time per sequence from the artifact's provenance. Points 54-65 of the pipeline's
sweep are off the paper grid.
"""
import glob
import json
import statistics
import sys


def rows(cache):
    for p in sorted(glob.glob(f"{cache}/artifacts/*/*/zarr.json")):
        a = json.load(open(p))["attributes"]
        if a.get("sdt", {}).get("kind") == "infer":
            yield a


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * (len(xs) - 1) + 0.5))]


def main():
    cache = sys.argv[1]
    out = []
    for a in sorted(rows(cache), key=lambda a: a["sdt"]["node"]):
        node = a["sdt"]["node"]
        wall = a["sdt"]["wall_seconds"]
        n = len(a["estimates"])
        for grid, label in ((True, "on grid"), (False, "off grid"), (None, "all")):
            ids = [
                i for i in a["estimates"]
                if grid is None or (int(i.split(",")[0].split("=")[1]) < 54) == grid
            ]
            if not ids:
                continue
            dA, dg, dk, ds, cov, fp, fv, near, lin, sims = [], [], [], [], [0, 0, 0], [], [], [], [], []
            for i in ids:
                e, t = a["estimates"][i], a["truth"][i]
                dA.append(abs(e["atwood"]["value"] - t["atwood"]))
                dg.append(abs(e["g"]["value"] / t["g"] - 1))
                dk.append(abs(e["ka0"]["value"] / t["ka0"] - 1))
                # The linear growth rate sqrt(A g k) (k is known): what linear data identify.
                ds.append(abs((e["atwood"]["value"] * e["g"]["value"] / (t["atwood"] * t["g"])) ** 0.5 - 1))
                for k, name in enumerate(("atwood", "g", "ka0")):
                    cov[k] += e[name]["low"] <= t[name] <= e[name]["high"]
                fp.append(e["forecast_psnr"])
                fv.append(e["forecast_volume_psnr"])
                b = a["baselines"][i]
                near.append(b.get("nearest", {}).get("forecast_psnr"))
                lin.append(b.get("linear", {}).get("forecast_psnr"))
                sims.append(e["simulations"])
            m = len(ids)
            fmt = lambda xs: f"{statistics.mean(xs):.1f} (min {min(xs):.1f})" if xs and None not in xs else "—"
            out.append(
                f"| {node} | {label} | {m} | {statistics.mean(dA):.4f} / {max(dA):.4f} | "
                f"{100*statistics.mean(dg):.1f} / {100*max(dg):.1f} | "
                f"{100*statistics.mean(dk):.1f} / {100*max(dk):.1f} | "
                f"{100*statistics.mean(ds):.2f} / {100*max(ds):.2f} | "
                f"{cov[0]}/{m}, {cov[1]}/{m}, {cov[2]}/{m} | {fmt(fp)} | {fmt(fv)} | "
                f"{fmt([x for x in near if x is not None])} | {fmt([x for x in lin if x is not None])} | "
                f"{statistics.mean(sims):.0f} | {wall / n:.1f} |"
            )
    print("| node | points | n | abs ΔA mean / max | g error % mean / max | k·a0 error % mean / max "
          "| growth rate sqrt(A g k) error % mean / max | intervals cover A, g, k·a0 | forecast PSNR dB | forecast volume PSNR dB "
          "| nearest baseline PSNR dB | linear baseline PSNR dB | simulations | s per sequence |")
    print("|" + "---|" * 14)
    print("\n".join(out))


main()
