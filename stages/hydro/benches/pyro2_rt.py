#!/usr/bin/env python3
"""Time pyro2's compressible `rt` problem (unsplit CTU + HLLC) for the side-by-side benchmark.

Usage: pyro2_rt.py NX NY STEPS
Runs pyro2's planar single-mode Rayleigh-Taylor problem (A = 1/3, g = 1, p0 = 10, domain
[0, 1] x [0, 3], periodic in x, hydrostatic top/bottom) on an NX x NY grid for STEPS time steps
(after one untimed warm-up step, so numba compilation is not counted) and prints one line of
JSON: {"nx", "ny", "steps", "seconds", "cpu_seconds", "cell_updates_per_s",
"cell_updates_per_cpu_s"} (per wall-clock second and per CPU second of the process).
"""
import json
import sys
import time

from pyro import Pyro


def main():
    nx, ny, steps = (int(a) for a in sys.argv[1:4])
    sim = Pyro("compressible")
    sim.initialize_problem(
        "rt",
        inputs_dict={
            "mesh.nx": nx,
            "mesh.ny": ny,
            "driver.max_steps": steps + 1,
            "driver.tmax": 1.0e9,
            "io.do_io": 0,
            "vis.dovis": 0,
            "driver.verbose": 0,
        },
    )
    sim.single_step()  # warm-up: numba compiles the kernels here
    start = time.perf_counter()
    cpu_start = time.process_time()
    for _ in range(steps):
        sim.single_step()
    seconds = time.perf_counter() - start
    cpu_seconds = time.process_time() - cpu_start
    print(json.dumps({
        "nx": nx,
        "ny": ny,
        "steps": steps,
        "seconds": seconds,
        "cpu_seconds": cpu_seconds,
        "cell_updates_per_s": nx * ny * steps / seconds,
        "cell_updates_per_cpu_s": nx * ny * steps / cpu_seconds,
    }))


if __name__ == "__main__":
    main()
