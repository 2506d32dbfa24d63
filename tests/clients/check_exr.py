"""Opens every EXR of a manifest with the reference OpenEXR library and checks that each has the
size and channels written, each channel of the type written, and the same values: the sum, the
count of non-zero texels and a few probed texels, as sparklebake's own reader saw them.

Usage: python3 check_exr.py MANIFEST.json   (exit 0 when every file matches)"""
import json
import sys

import numpy as np
import OpenEXR


def main(path):
    manifest = json.load(open(path))
    failures = []
    for entry in manifest:
        name = entry["path"]
        with OpenEXR.File(name, separate_channels=True) as f:
            header = f.header()
            if "sparklebake" not in header:
                failures.append(f"{name}: no sparklebake metadata attribute")
            (x0, y0), (x1, y1) = header["dataWindow"]
            size = (int(x1 - x0 + 1), int(y1 - y0 + 1))
            if list(size) != [entry["width"], entry["height"]]:
                failures.append(f"{name}: size {size}, expected {entry['width']}x{entry['height']}")
            channels = f.channels()
            if sorted(channels) != sorted(entry["channels"]):
                failures.append(f"{name}: channels {sorted(channels)}, expected {sorted(entry['channels'])}")
                continue
            for cname, want in entry["channels"].items():
                px = channels[cname].pixels
                dtype = {"half": np.float16, "float": np.float32}[want["type"]]
                if px.dtype != dtype:
                    failures.append(f"{name}.{cname}: type {px.dtype}, expected {want['type']}")
                flat = px.astype(np.float64).reshape(-1)
                total = float(flat.sum())
                if abs(total - want["sum"]) > 1e-9 * max(1.0, abs(want["sum"])):
                    failures.append(f"{name}.{cname}: sum {total}, expected {want['sum']}")
                nonzero = int(np.count_nonzero(flat))
                if nonzero != want["nonzero"]:
                    failures.append(f"{name}.{cname}: {nonzero} non-zero texels, expected {want['nonzero']}")
                for index, value in want["probes"]:
                    if flat[index] != value:
                        failures.append(f"{name}.{cname}[{index}] = {flat[index]}, expected {value}")
    for f in failures:
        print(f)
    print(f"{len(manifest)} files checked with OpenEXR {OpenEXR.__version__}: {len(failures)} mismatches")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
