"""Times `snowpen.segment` on the raw u16 volume `bench_segment scale --save-raw` wrote, to set
beside the Rust example's own `segment run` time (same volume, same machine, paired runs). CPU is the process's user + system time, as the Rust example's.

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
    t, c = time.perf_counter(), time.process_time()
    phases, summary = snowpen.segment(grey, voxel_um, progress=False)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    print(f"python segment: {wall:.3f} s wall, {cpu:.3f} s CPU (ice fraction {summary['fraction_ice']:.6f})", flush=True)
