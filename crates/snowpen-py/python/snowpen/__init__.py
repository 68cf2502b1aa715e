"""snowpen: from a snow µCT volume to a simulated SMP force–depth curve.

A thin layer over the Rust stage crates: each function takes numpy arrays and the keyword
parameters of its TOML section (``snowpen.defaults(section)`` lists them with their defaults)
and returns numpy arrays and dicts. ``run`` drives the cached pipeline as ``snowpen run`` does.
Errors raise :class:`SnowpenError` (bad parameters: :class:`ParameterError`) with the Rust
message; long calls release the GIL, show a tqdm bar if tqdm is installed (``progress=False``
hides it) and stop on Ctrl-C with ``KeyboardInterrupt``.
"""

from . import _snowpen
from ._snowpen import (
    ParameterError,
    SnowpenError,
    defaults,
    demo,
    pack,
    penetrate,
    read_volume,
    run,
    segment,
    split_grains,
)
from . import smp

__all__ = [
    "ParameterError",
    "SnowpenError",
    "defaults",
    "demo",
    "pack",
    "penetrate",
    "read_volume",
    "run",
    "segment",
    "smp",
    "split_grains",
]
