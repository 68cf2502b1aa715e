"""Times `snowpen.segment` on the raw u16 volume `bench_segment scale --save-raw` wrote, to set
beside the Rust example's own `segment run` time (same volume, same machine, paired runs).

    python crates/snowpen-py/bench_segment.py grey.u16 256 10.0 [repeats]
"""

import sys
import time

import numpy as np

import snowpen

path, n, voxel_um = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
repeats = int(sys.argv[4]) if len(sys.argv) > 4 else 1
grey = np.fromfile(path, dtype="<u2").reshape(n, n, n)
for _ in range(repeats):
    t = time.perf_counter()
    phases, summary = snowpen.segment(grey, voxel_um, progress=False)
    print(f"python segment: {time.perf_counter() - t:.3f} s wall (ice fraction {summary['fraction_ice']:.6f})", flush=True)
