"""The reference OpenEXR library (its C++ core, through the official Python bindings) writing the
channels of an EXR that sparklebake baked: the floor of a bake's write, as `cargo bench --bench
bake -- panel` compares it. The channels are read into memory first and are not timed.

Usage: python3 openexr_floor.py BAKED.exr OUT.exr THREADS
Prints: best-of-three seconds, the file's bytes, and the library's version.
"""

import os
import sys
import time

import OpenEXR


def main() -> None:
    src, dst, threads = sys.argv[1], sys.argv[2], int(sys.argv[3])
    OpenEXR.set_global_thread_count(threads)
    with OpenEXR.File(src, separate_channels=True) as baked:
        channels = {name: c.pixels.copy() for name, c in baked.channels().items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        with OpenEXR.File(header, channels) as out:
            out.write(dst)
        best = min(best, time.perf_counter() - start)
    print(f"{best:.6f} {os.path.getsize(dst)} {OpenEXR.__version__}")


if __name__ == "__main__":
    main()
