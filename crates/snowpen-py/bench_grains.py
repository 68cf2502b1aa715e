"""Times `snowpen.split_grains` on the raw u8 phases `bench_grains --timing N --save-raw DIR`
wrote, to set beside that example's own `--child` time of the Rust function on the same file
(same machine, paired runs). CPU is the process's user + system time, as the Rust example's.

    python crates/snowpen-py/bench_grains.py DIR/phases_256.u8 256 VOXEL_UM [repeats]
"""

import sys
import time

import numpy as np

import snowpen

path, n, voxel_um = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
repeats = int(sys.argv[4]) if len(sys.argv) > 4 else 1  # 0: load only (a baseline)
phases = np.fromfile(path, dtype=np.uint8).reshape(n, n, n)
for _ in range(repeats):
    t, c = time.perf_counter(), time.process_time()
    labels, grains, bonds = snowpen.split_grains(phases, voxel_um, progress=False)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    print(f"python split_grains: {wall:.3f} s wall, {cpu:.3f} s CPU ({len(grains['id'])} grains, "
          f"{len(bonds['a'])} bonds)", flush=True)
