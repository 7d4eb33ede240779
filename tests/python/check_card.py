#!/usr/bin/env python3
"""Runs a release's dataset card as a user would, and opens every group with xarray.

    check_card.py DIR

DIR is an `sdt release` directory. The checker:

- runs every ```python block of DIR/README.md, in order, in one namespace, with DIR as the
  working directory (the card's examples are written relative to the release), and asserts what
  they promise: `p` is the first sequence's projections group, `rows` has one entry per sample,
  `seq_names` names every sequence, `ds` is an xarray Dataset whose `projections` variable has the
  manifest's dimension names with `time` and `angles` as coordinates, `table` is a DataFrame with
  one row per sample, and `tree` (`xr.open_datatree`) holds every group of the manifest;
- opens every group that holds arrays with `xr.open_zarr(DIR/data.zarr, group=...)` and checks
  each array's dimension names against the manifest and its values, bit for bit, against
  zarr-python's reading.

Exit status 0 and a last line `check_card: N passed, 0 failed` when everything holds.
"""

import json
import os
import re
import sys

import numpy as np
import xarray as xr
import zarr

FAILURES = []
PASSED = [0]


def check(cond, msg):
    if cond:
        PASSED[0] += 1
    else:
        FAILURES.append(msg)
        print("FAIL:", msg, file=sys.stderr)


def main():
    out = os.path.abspath(sys.argv[1])
    manifest = json.load(open(os.path.join(out, "manifest.json")))
    arrays = manifest["arrays"]
    card = open(os.path.join(out, "README.md")).read()
    blocks = re.findall(r"```python\n(.*?)```", card, re.S)
    check(len(blocks) >= 2, f"the card has zarr-python and xarray examples ({len(blocks)} blocks)")

    ns = {}
    cwd = os.getcwd()
    os.chdir(out)
    try:
        for i, code in enumerate(blocks):
            try:
                exec(compile(code, f"README.md python block {i + 1}", "exec"), ns)
                check(True, "")
            except Exception as e:  # the card's example must run as written
                check(False, f"README.md python block {i + 1} raises {type(e).__name__}: {e}\n{code}")
    finally:
        os.chdir(cwd)

    num_samples = zarr.open_consolidated(os.path.join(out, "data.zarr"), mode="r").attrs["num_samples"]
    if "p" in ns:
        check(isinstance(ns["p"], zarr.Group), "`p` is a zarr group")
    if "rows" in ns:
        check(all(len(v) == num_samples for v in ns["rows"].values()), "`rows` has a value per sample")
    if "seq_names" in ns:
        seqs = zarr.open_consolidated(os.path.join(out, "data.zarr"), mode="r").attrs["sequences"]
        check(len(ns["seq_names"]) == len(seqs), "`seq_names` names every sequence")
    check("ds" in ns and isinstance(ns["ds"], xr.Dataset), "the card's `ds` is an xarray Dataset")
    if "ds" in ns:
        ds = ns["ds"]
        group = re.search(r'group="(projections/[^"]+)"', card).group(1)
        check(
            list(ds["projections"].dims) == arrays[f"{group}/projections"]["dims"],
            f"ds.projections dims {ds['projections'].dims} are the manifest's",
        )
        check({"time", "angles"} <= set(ds.coords), f"time and angles are coordinates: {list(ds.coords)}")
    check("table" in ns and len(ns["table"]) == num_samples, "the card's `table` has one row per sample")
    if "tree" in ns:
        groups = {p.rsplit("/", 1)[0] for p in arrays}
        have = {node.path.strip("/") for node in ns["tree"].subtree}
        missing = sorted(groups - have)
        check(not missing, f"xr.open_datatree holds every group: missing {missing}")

    # Every group through xr.open_zarr, against zarr-python.
    root = zarr.open_consolidated(os.path.join(out, "data.zarr"), mode="r")
    by_group = {}
    for path in arrays:
        g, name = path.rsplit("/", 1)
        by_group.setdefault(g, []).append(name)
    for g, names in sorted(by_group.items()):
        try:
            ds = xr.open_zarr(os.path.join(out, "data.zarr"), group=g)
        except Exception as e:
            check(False, f"xr.open_zarr(group={g!r}) raises {type(e).__name__}: {e}")
            continue
        for name in names:
            path = f"{g}/{name}"
            if name not in ds.variables:
                check(False, f"{path} is not a variable of xr.open_zarr(group={g!r}): {list(ds.variables)}")
                continue
            v = ds.variables[name]
            check(list(v.dims) == arrays[path]["dims"], f"{path}: xarray dims {v.dims} vs {arrays[path]['dims']}")
            a = np.ascontiguousarray(v.values)
            b = np.ascontiguousarray(root[path][...])
            check(
                a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(),
                f"{path}: xarray's values are zarr's, bit for bit ({a.dtype} {a.shape} vs {b.dtype} {b.shape})",
            )

    print(f"check_card: {PASSED[0]} passed, {len(FAILURES)} failed")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
