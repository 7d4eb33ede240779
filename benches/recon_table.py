#!/usr/bin/env python3
"""Tables for BENCHMARKS.md ("field") from a cache that ran a reconstruction pipeline
(`pipelines/recon64.toml`, `pipelines/paper-experiment.toml`).

    python3 benches/recon_table.py CACHE_DIR [NODE_SUBSTRING ...] [--run RUN_JSON]

Reads every `evaluate` artifact's root attributes (zarr.json; no sdt needed) and, for each
(node, group, family), prints the mean over its sequences of the model's support volume PSNR,
over the frames with fitted views (the frames every baseline reconstructs), the same over the
frames no view saw (held-out later times), the perturbation region PSNR (sphere family), the
held-out projection PSNR and, beside them, every classical baseline's support volume PSNR on the
same cases and frames (`*_support`: constrained to the support), the best of them and the margin. The family is the `variant` the `truth` artifact of each case records. With `--run`
(a run record from `CACHE_DIR/runs/`), it also prints the run's wall time and, per stage, the
nodes that ran and their summed seconds, and only the evaluations of that run (a cache may hold
artifacts of the same node at other keys). With `--per-sequence`, it also prints one row per
scored sequence: its (A, g, a0) from the `truth` artifact, the field's and Abel's support volume
PSNR over the fitted frames, and the margin.
"""
import glob
import os
import json
import statistics
import sys


def artifacts(cache):
    for p in sorted(glob.glob(f"{cache}/artifacts/*/*/zarr.json")):
        try:
            a = json.load(open(p))["attributes"]
        except (OSError, KeyError, ValueError):
            continue
        yield os.path.dirname(p), a


def family(variant):
    if isinstance(variant, list):
        return "+".join(map(str, variant))
    if isinstance(variant, dict):
        return variant.get("variant", "?")
    return str(variant)


def mean(xs):
    xs = [x for x in xs if x is not None and x == x]
    return statistics.fmean(xs) if xs else float("nan")


def run_times(path):
    """Prints the run's wall time and per-stage node seconds; returns the keys of its nodes."""
    r = json.load(open(path))
    per = {}
    for n in r["nodes"]:
        stage = n["id"].split("[")[0]
        k, secs = per.get(stage, (0, 0.0))
        if n["status"] == "ran":
            per[stage] = (k + 1, secs + n["seconds"])
    print(f"run {r['id']}: {r['status']}, wall {r['seconds']:.1f} s, jobs {r['jobs']}")
    print("| stage | nodes run | node seconds (sum) |")
    print("|---|---|---|")
    for stage, (k, secs) in per.items():
        print(f"| {stage} | {k} | {secs:.1f} |")
    return {n["key"] for n in r["nodes"]}


def main():
    cache = sys.argv[1]
    want = sys.argv[2:]
    in_run = None
    if "--run" in want:
        i = want.index("--run")
        in_run = run_times(want[i + 1])
        want = want[:i] + want[i + 2:]
    per_sequence = "--per-sequence" in want
    want = [w for w in want if w != "--per-sequence"]
    truth, physical, evals = {}, {}, []
    for d, a in artifacts(cache):
        kind = a.get("sdt", {}).get("kind")
        if kind == "truth":
            truth[a["sdt"]["node"]] = family(a.get("variant"))
            physical[a["sdt"]["node"]] = a.get("physical") or {}
        elif kind == "evaluate" and (in_run is None or os.path.basename(d) in in_run):
            evals.append((d, a))
    evals.sort(key=lambda da: da[1]["sdt"]["node"])
    rows = []
    print("| node | group | family | n | field vol dB (fitted frames) | unseen frames dB | "
          "region dB | held-out view dB | Abel | FBP | SIRT | CGLS | best baseline | margin |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for d, a in evals:
        node = a["sdt"]["node"]
        if want and not any(w in node for w in want):
            continue
        full = {c["sequence_id"]: c for c in json.load(open(f"{d}/files/evaluation.json"))["cases"]}
        groups = {}
        for c in a["cases"]:
            fam = truth.get(c["truth"]["node"], "?")
            groups.setdefault((c["role"], fam), []).append(c["id"])
        for (role, fam), ids in sorted(groups.items()):
            per = [full[i] for i in ids]
            # The frames with fitted views: the frames every baseline reconstructs.
            vol = mean(p["volume"]["fitted_frames"]["psnr"] for p in per)
            unseen = mean(
                mean(x for x, v in zip(p["volume"]["psnr_per_frame"], p["fitted_views"]) if not v)
                for p in per)
            region = mean(mean(p["volume"].get("region_psnr_fitted") or [None]) for p in per)
            view = mean(p["heldout"]["psnr"] for p in per)
            base = {}
            for p in per:
                for b in p["baselines"]:
                    base.setdefault(b["method"], []).append(b["volume"]["fitted_frames"]["psnr"])
            base = {k: mean(v) for k, v in base.items()}
            cols = []
            for m in ("abel", "fbp", "sirt", "cgls"):
                both = [base.get(m), base.get(m + "_support")]
                both = [f"{x:.2f}" for x in both if x is not None]
                cols.append(" / ".join(both) or "–")
            best = max(base.items(), key=lambda kv: kv[1]) if base else ("–", float("nan"))
            print(f"| {node} | {role} | {fam} | {len(ids)} | {vol:.2f} | {unseen:.2f} | "
                  f"{region:.2f} | {view:.2f} | {' | '.join(cols)} | "
                  f"{best[0]} {best[1]:.2f} | {vol - best[1]:+.2f} |")
        if per_sequence:
            rows.extend((node, c, full[c["id"]]) for c in a["cases"])
    if per_sequence:
        print()
        print("| node | sequence | group | family | A | g | a0 | field vol dB (fitted frames) | Abel | margin |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for node, c, p in rows:
            ph = physical.get(c["truth"]["node"], {})
            abel = [b for b in p["baselines"] if b["method"] == "abel"]
            ab = abel[0]["volume"]["fitted_frames"]["psnr"] if abel else float("nan")
            vol = p["volume"]["fitted_frames"]["psnr"]
            print(f"| {node} | {c['id']} | {c['role']} | {truth.get(c['truth']['node'], '?')} | "
                  f"{ph.get('atwood', float('nan')):g} | {ph.get('gravity', float('nan')):g} | "
                  f"{ph.get('amplitude', float('nan')):.4f} | {vol:.2f} | {ab:.2f} | {vol - ab:+.2f} |")


if __name__ == "__main__":
    main()
