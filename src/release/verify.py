#!/usr/bin/env python3
"""Re-computes every digest of an sdt dataset release (release format 1), without sdt.

    python verify.py [DIR]        # DIR defaults to the directory this file is in

Needs numpy, zarr >= 3 and blake3 (`pip install numpy zarr blake3`). It checks, against
`manifest.json`:

- every file listed under `files` (blake3 of its bytes);
- every array under `data.zarr/`: its data type, shape and dimension names, and its digest,
  recomputed from its `zarr.json` attributes and its elements;
- that the store holds no array the manifest does not list, and that the consolidated metadata in
  `data.zarr/zarr.json` agrees with every node's own `zarr.json`;
- `dataset_digest`, from the array digests.

The recipe is specified in the release's `docs/dataset-format.md` ("Digests"), and summarised in
`manifest.json`'s `digest_recipe`. Exit status 0 and a last line `verify: OK ...` when every digest
matches; 1 with every mismatch listed (path and what differs); 2 when the release cannot be read.
"""

import json
import os
import struct
import sys

FORMAT = 1
# Elements hashed per update when streaming a large array (about 64 MiB of bytes).
SLAB_BYTES = 64 << 20


def canonical(value, out):
    """sdt's canonical binary encoding of a JSON value (engine `key::canonical_bytes`)."""
    if value is None:
        out += b"n"
    elif isinstance(value, bool):
        out += b"b" + (b"\x01" if value else b"\x00")
    elif isinstance(value, int) and 0 <= value < 1 << 64:
        out += b"u" + struct.pack("<Q", value)
    elif isinstance(value, int) and -(1 << 63) <= value < 0:
        out += b"i" + struct.pack("<q", value)
    elif isinstance(value, (int, float)):
        f = float(value)
        out += b"f" + struct.pack("<d", 0.0 if f == 0.0 else f)
    elif isinstance(value, str):
        b = value.encode("utf-8")
        out += b"s" + struct.pack("<Q", len(b)) + b
    elif isinstance(value, list):
        out += b"a" + struct.pack("<Q", len(value))
        for x in value:
            canonical(x, out)
    elif isinstance(value, dict):
        out += b"m" + struct.pack("<Q", len(value))
        for k in sorted(value, key=lambda k: k.encode("utf-8")):
            kb = k.encode("utf-8")
            out += struct.pack("<Q", len(kb)) + kb
            canonical(value[k], out)
    else:
        raise TypeError(f"not a JSON value: {value!r}")
    return out


def u64(n):
    return struct.pack("<Q", n)


def array_digest(name, meta, read_slab):
    """blake3 of b"sdt-array\\0", the name, data type, shape, dimension names, canonical
    attributes and little-endian C-order elements (engine `artifact::array_digest`)."""
    import blake3

    h = blake3.blake3()
    h.update(b"sdt-array\x00")
    nb = name.encode("utf-8")
    h.update(u64(len(nb)) + nb)
    h.update(meta["data_type"].encode("utf-8"))  # no length prefix
    shape = meta["shape"]
    h.update(u64(len(shape)) + b"".join(u64(s) for s in shape))
    for d in meta.get("dimension_names") or []:
        db = d.encode("utf-8")
        h.update(u64(len(db)) + db)
    attrs = bytes(canonical(meta.get("attributes", {}), bytearray()))
    h.update(u64(len(attrs)) + attrs)
    for slab in read_slab():
        h.update(slab)
    return h.hexdigest()


def slabs(array):
    """The array's elements as little-endian, C-order bytes, a slab of leading rows at a time."""
    import numpy as np

    shape = array.shape
    little = np.dtype(array.dtype).newbyteorder("<")
    if len(shape) == 0:
        yield np.ascontiguousarray(array[()], dtype=little).tobytes()
        return
    row = max(1, int(np.prod(shape[1:], dtype=np.int64)) * little.itemsize)
    step = max(1, SLAB_BYTES // row)
    for i in range(0, shape[0], step):
        yield np.ascontiguousarray(array[i : i + step], dtype=little).tobytes()


def main(argv):
    here = os.path.dirname(os.path.abspath(__file__))
    root_dir = os.path.abspath(argv[1]) if len(argv) > 1 else here
    try:
        import blake3
        import zarr
    except ImportError as e:
        print(f"verify: needs numpy, zarr >= 3 and blake3 ({e}); pip install numpy zarr blake3")
        return 2
    manifest_path = os.path.join(root_dir, "manifest.json")
    try:
        with open(manifest_path, "rb") as f:
            manifest = json.loads(f.read())
    except (OSError, ValueError) as e:
        print(f"verify: cannot read {manifest_path}: {e}")
        return 2
    if manifest.get("format") != FORMAT:
        print(f"verify: {manifest_path}: release format {manifest.get('format')!r}, this script reads {FORMAT}")
        return 2

    failures = []

    def fail(path, why):
        failures.append(f"{path}: {why}")
        print(f"MISMATCH {path}: {why}")

    # Files beside the store.
    for name, expect in sorted(manifest.get("files", {}).items()):
        try:
            with open(os.path.join(root_dir, name), "rb") as f:
                got = blake3.blake3(f.read()).hexdigest()
        except OSError as e:
            fail(name, f"cannot be read ({e})")
            continue
        if got != expect:
            fail(name, f"blake3 {got}, manifest {expect}")

    # Every array node in the store, from its own zarr.json.
    store_dir = os.path.join(root_dir, "data.zarr")
    nodes = {}
    for d, _dirs, files in os.walk(store_dir):
        if "zarr.json" in files:
            rel = os.path.relpath(d, store_dir).replace(os.sep, "/")
            try:
                with open(os.path.join(d, "zarr.json"), "rb") as f:
                    nodes["" if rel == "." else rel] = json.loads(f.read())
            except (OSError, ValueError) as e:
                fail(f"data.zarr/{rel}/zarr.json", f"cannot be read ({e})")
    if "" not in nodes:
        print(f"verify: {store_dir} has no root zarr.json")
        return 2
    consolidated = (nodes[""].get("consolidated_metadata") or {}).get("metadata") or {}
    for path, meta in sorted(nodes.items()):
        if path and consolidated.get(path) != meta:
            fail(f"data.zarr/{path}/zarr.json", "differs from the consolidated metadata in data.zarr/zarr.json")
    for path in sorted(set(consolidated) - set(nodes)):
        fail(f"data.zarr/{path}", "is in the consolidated metadata but has no zarr.json")
    on_disk = {p for p, m in nodes.items() if m.get("node_type") == "array"}
    listed = manifest.get("arrays", {})
    for path in sorted(on_disk - set(listed)):
        fail(f"data.zarr/{path}", "is an array the manifest does not list")

    digests = {}
    for path, entry in sorted(listed.items()):
        meta = nodes.get(path)
        if meta is None or meta.get("node_type") != "array":
            fail(f"data.zarr/{path}", "is in the manifest but not an array in the store")
            continue
        for field, key in (("dtype", "data_type"), ("shape", "shape"), ("dims", "dimension_names")):
            if entry.get(field) != meta.get(key):
                fail(f"data.zarr/{path}", f"{key} {meta.get(key)!r}, manifest {field} {entry.get(field)!r}")
        try:
            array = zarr.open_array(store_dir, path=path, mode="r")
            got = array_digest(path.rsplit("/", 1)[-1], meta, lambda: slabs(array))
        except Exception as e:  # a corrupt chunk: the codec's error names no path, so we do
            fail(f"data.zarr/{path}", f"cannot be read ({type(e).__name__}: {e})")
            continue
        digests[path] = got
        if got != entry.get("digest"):
            fail(f"data.zarr/{path}", f"digest {got}, manifest {entry.get('digest')}")

    # The dataset digest, over the manifest's arrays in path order (UTF-8 byte order).
    h = blake3.blake3()
    h.update(b"sdt-release\x00" + struct.pack("<I", FORMAT))
    complete = True
    for path in sorted(listed, key=lambda p: p.encode("utf-8")):
        if path not in digests:
            complete = False
            continue
        pb = path.encode("utf-8")
        h.update(u64(len(pb)) + pb + bytes.fromhex(digests[path]))
    if complete and h.hexdigest() != manifest.get("dataset_digest"):
        fail("manifest.json", f"dataset_digest {manifest.get('dataset_digest')}, recomputed {h.hexdigest()}")

    if failures:
        print(f"verify: FAILED, {len(failures)} mismatch(es) in {root_dir}")
        return 1
    print(
        f"verify: OK, {len(digests)} arrays and {len(manifest.get('files', {}))} files match; "
        f"dataset digest {manifest.get('dataset_digest')}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
