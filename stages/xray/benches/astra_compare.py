#!/usr/bin/env python3
"""sdt vs ASTRA (CPU, per z-slice 2D parallel projectors), side by side in one run.

Needs numpy and astra-toolbox in a venv outside the repository, e.g.
    python3 -m venv $HOME/.cache/sdt-py-xray && $HOME/.cache/sdt-py-xray/bin/pip install astra-toolbox numpy
Run from the repository root:
    $HOME/.cache/sdt-py-xray/bin/python stages/xray/benches/astra_compare.py
It builds the sdt bench binary (release, portable; or takes it from $SDT_XRAY_BENCH_BIN) and calls
its `project` mode on the very volumes it hands to ASTRA, so both see identical f32 voxels.

Tables:
1. timing: 128^3 -> 72 views x 128^2, medians of interleaved rounds (SDT_BENCH_REPEATS, default 5)
   of sdt on 2 threads and on 1 (RAYON_NUM_THREADS=1) and ASTRA's linear, strip and line
   projectors, wall and CPU time (sdt: per call from /proc/self/stat; ASTRA: process_time), and the
   sdt/ASTRA sinogram differences (relative L2, max relative to the peak) on that volume and on an
   off-centre Gaussian blob;
2. accuracy: analytic phantoms voxelised on 64^3, projected by sdt and by ASTRA's linear, strip and
   line projectors, relative L2 error against the exact line integrals.
"""
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import astra

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))


def bench_binary():
    if os.environ.get("SDT_XRAY_BENCH_BIN"):
        return os.environ["SDT_XRAY_BENCH_BIN"]
    env = dict(os.environ)
    out = subprocess.run(
        ["cargo", "bench", "-p", "sdt-xray", "--bench", "projectors", "--no-run", "--message-format=json"],
        cwd=ROOT, env=env, check=True, capture_output=True, text=True).stdout
    for line in out.splitlines():
        try:
            msg = json.loads(line)
        except ValueError:
            continue
        if msg.get("reason") == "compiler-artifact" and msg.get("target", {}).get("name") == "projectors" and msg.get("executable"):
            return msg["executable"]
    sys.exit("could not find the projectors bench binary")


def sdt_project(binary, vol, angles, reps, tmp, threads=None):
    """Runs sdt's parallel projector; returns (median wall ms, CPU ms per call, sinogram)."""
    n = vol.shape[0]
    env = dict(os.environ)
    if threads:
        env["RAYON_NUM_THREADS"] = str(threads)
    vin, vout = os.path.join(tmp, "vol.f32"), os.path.join(tmp, "sino.f32")
    vol.astype("<f4").tofile(vin)
    arg = ",".join(repr(float(a)) for a in angles)
    out = subprocess.run([binary, "project", "--n", str(n), "--angles", arg, "--input", vin, "--output", vout, "--reps", str(reps)],
                         check=True, capture_output=True, text=True, env=env).stdout
    ms = float(out.split("median_ms")[1].split()[0])
    cpu = float(out.split("cpu_ms")[1].split()[0])
    sino = np.fromfile(vout, dtype="<f4").reshape(len(angles), n, n)  # [view, v, u]
    return ms, cpu, sino


def astra_project(vol, angles, kind):
    """Per z-slice 2D parallel projection; returns [view, v, u] in sdt's convention."""
    n = vol.shape[0]
    vg = astra.create_vol_geom(n, n)
    pg = astra.create_proj_geom("parallel", 1.0, n, np.asarray(angles, dtype=np.float64))
    pid = astra.create_projector(kind, pg, vg)
    out = np.empty((len(angles), vol.shape[0], n), dtype=np.float32)
    for k in range(vol.shape[0]):
        # ASTRA's image rows run from +y to -y: flip sdt's y axis.
        sid, s = astra.create_sino(np.ascontiguousarray(vol[k, ::-1, :]), pid)
        out[:, k, :] = s
        astra.data2d.delete(sid)
    astra.projector.delete(pid)
    return out


def centres(n):
    return (np.arange(n) + 0.5 - n / 2.0)


def voxelize(n, density, sub):
    c = centres(n)
    acc = np.zeros((n, n, n))
    offs = (np.arange(sub) + 0.5) / sub - 0.5
    for oz in offs:
        for oy in offs:
            for ox in offs:
                z, y, x = np.meshgrid(c + oz, c + oy, c + ox, indexing="ij")
                acc += density(x, y, z)
    return (acc / sub ** 3).astype(np.float32)


def rays(n, angles):
    """Origins/directions of sdt's parallel rays (pixel centres aligned with voxel centres)."""
    c = centres(n)
    th = np.asarray(angles)[:, None, None]
    v, u = np.meshgrid(c, c, indexing="ij")
    ox = u[None] * np.cos(th)
    oy = u[None] * np.sin(th)
    oz = np.broadcast_to(v[None], ox.shape)
    dx = -np.sin(th) * np.ones_like(ox)
    dy = np.cos(th) * np.ones_like(ox)
    return (ox, oy, oz), (dx, dy, np.zeros_like(ox))


def gaussian(cen, sigma):
    def dens(x, y, z):
        return np.exp(-((x - cen[0]) ** 2 + (y - cen[1]) ** 2 + (z - cen[2]) ** 2) / (2 * sigma ** 2))

    def line(o, d):
        w = [cen[a] - o[a] for a in range(3)]
        t = sum(w[a] * d[a] for a in range(3))
        d2 = sum((w[a] - t * d[a]) ** 2 for a in range(3))
        return np.sqrt(2 * np.pi) * sigma * np.exp(-d2 / (2 * sigma ** 2))
    return dens, line, 1


def ellipsoid(cen, s):
    def dens(x, y, z):
        return (((x - cen[0]) / s[0]) ** 2 + ((y - cen[1]) / s[1]) ** 2 + ((z - cen[2]) / s[2]) ** 2 <= 1).astype(float)

    def line(o, d):
        q0 = [(o[a] - cen[a]) / s[a] for a in range(3)]
        e = [d[a] / s[a] for a in range(3)]
        ee = sum(v * v for v in e)
        qe = sum(q0[a] * e[a] for a in range(3))
        qq = sum(v * v for v in q0)
        disc = qe * qe - ee * (qq - 1)
        return np.where(disc > 0, 2 * np.sqrt(np.maximum(disc, 0)) / ee, 0.0)
    return dens, line, 6


def cylinder(cx, cy, a, z1, z2):
    def dens(x, y, z):
        return (((x - cx) ** 2 + (y - cy) ** 2 <= a * a) & (z >= z1) & (z <= z2)).astype(float)

    def line(o, d):
        # Horizontal rays: a chord of the disc if the height is inside [z1, z2].
        px, py = o[0] - cx, o[1] - cy
        t = -(px * d[0] + py * d[1])
        d2 = (px + t * d[0]) ** 2 + (py + t * d[1]) ** 2
        inside = (o[2] >= z1) & (o[2] <= z2)
        return np.where((d2 < a * a) & inside, 2 * np.sqrt(np.maximum(a * a - d2, 0)), 0.0)
    return dens, line, 6


def rel_l2(a, b):
    return float(np.sqrt(np.sum((a.astype(np.float64) - b) ** 2) / np.sum(b.astype(np.float64) ** 2)))


def max_rel(a, b):
    b = b.astype(np.float64)
    return float(np.max(np.abs(a.astype(np.float64) - b)) / np.max(np.abs(b)))


def load():
    return open("/proc/loadavg").read().split()[0]


def main():
    binary = bench_binary()
    print(f"date: {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, astra {astra.__version__}, numpy {np.__version__}")
    with tempfile.TemporaryDirectory() as tmp:
        # 1. Timing, 128^3 -> 72 x 128^2, interleaved rounds.
        n = 128
        rng = np.random.default_rng(0)
        c = centres(n)
        z, y, x = np.meshgrid(c, c, c, indexing="ij")
        vol = (np.exp(-(x ** 2 + y ** 2) / (2 * 30.0 ** 2)) * (1 + 0.3 * np.sin(z / 9.0)) + 0.1 * rng.random((n, n, n))).astype(np.float32)
        vol[x ** 2 + y ** 2 > 60.0 ** 2] = 0
        angles = 2 * np.pi * np.arange(72) / 72
        blob = np.exp(-((x - 11.3) ** 2 + (y + 7.9) ** 2 + (z - 4.2) ** 2) / (2 * 18.0 ** 2)).astype(np.float32)
        angles = 2 * np.pi * np.arange(72) / 72
        rounds = int(os.environ.get("SDT_BENCH_REPEATS", "5"))
        kinds = ("linear", "strip", "line")
        sdt_t = {2: ([], []), 1: ([], [])}
        astra_t = {k: ([], []) for k in kinds}
        sinos = {}
        print(f"load before: {load()}, {rounds} rounds")
        for _ in range(rounds):
            for threads, (w, c) in sdt_t.items():
                ms, cpu, sino_sdt = sdt_project(binary, vol, angles, 9, tmp, threads)
                w.append(ms)
                c.append(cpu)
            for kind in kinds:
                c0, t0 = time.process_time(), time.perf_counter()
                sinos[kind] = astra_project(vol, angles, kind)
                astra_t[kind][0].append((time.perf_counter() - t0) * 1e3)
                astra_t[kind][1].append((time.process_time() - c0) * 1e3)
        print(f"load after: {load()}")
        med = {f"sdt{t}": (float(np.median(w)), float(np.median(c))) for t, (w, c) in sdt_t.items()}
        med.update({k: (float(np.median(w)), float(np.median(c))) for k, (w, c) in astra_t.items()})
        ref_w, ref_c = med["sdt2"]
        print("\n| projector (128³ → 72 × 128², parallel) | median wall ms | CPU ms | wall / sdt 2 thr. | CPU / sdt 2 thr. |")
        print("|---|---|---|---|---|")
        names = {"sdt2": "sdt (Joseph, all slices at once), 2 threads", "sdt1": "sdt, 1 thread"}
        for key, (w, c) in med.items():
            name = names.get(key, f"ASTRA CPU `{key}`, per z-slice")
            print(f"| {name} | {w:.1f} | {c:.1f} | {w / ref_w:.1f} | {c / ref_c:.1f} |")
        print(f"\nsdt 2-thread wall times per round: {', '.join(f'{t:.1f}' for t in sdt_t[2][0])}")
        print(f"ASTRA linear wall times per round: {', '.join(f'{t:.0f}' for t in astra_t['linear'][0])}")

        print("\n| sinogram difference, ASTRA vs sdt | rel. L2 | max abs / peak |")
        print("|---|---|---|")
        _, _, blob_sdt = sdt_project(binary, blob, angles, 1, tmp)
        for kind in kinds:
            blob_astra = astra_project(blob, angles, kind)
            print(f"| `{kind}`, timing volume | {rel_l2(sinos[kind], sino_sdt.astype(np.float64)):.2e} | {max_rel(sinos[kind], sino_sdt):.2e} |")
            print(f"| `{kind}`, Gaussian blob σ = 18 voxels | {rel_l2(blob_astra, blob_sdt.astype(np.float64)):.2e} | {max_rel(blob_astra, blob_sdt):.2e} |")

        # 2. Accuracy against exact line integrals, 64^3.
        n = 64
        angles = [0.0, 0.37, np.pi / 4, 1.2, 2.9]
        o, d = rays(n, angles)
        phantoms = [
            ("Gaussian blob σ = 9 voxels", gaussian([3.2, -4.1, 1.7], 9.0)),
            ("sphere r = 17", ellipsoid([2.3, -3.1, 1.4], [17.0] * 3)),
            ("ellipsoid 20 × 12 × 16", ellipsoid([-1.5, 2.0, 0.6], [20.0, 12.0, 16.0])),
            ("cylinder r = 14, h = 38.9", cylinder(1.7, -2.2, 14.0, -18.3, 20.6)),
        ]
        print("\n| phantom (64³, 5 views, parallel) | sdt | ASTRA linear | ASTRA strip | ASTRA line |")
        print("|---|---|---|---|---|")
        for name, (dens, line, sub) in phantoms:
            v = voxelize(n, dens, sub)
            exact = line(o, d)
            _, _, s = sdt_project(binary, v, angles, 1, tmp)
            errs = [rel_l2(s, exact)] + [rel_l2(astra_project(v, angles, k), exact) for k in ("linear", "strip", "line")]
            print(f"| {name} | " + " | ".join(f"{e:.2e}" for e in errs) + " |")


if __name__ == "__main__":
    main()
