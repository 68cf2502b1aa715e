"""SMP profiles: ``.pnt`` files and their shot-noise, density and SSA analysis."""

from ._snowpen import smp as _native

cr2020 = _native.cr2020
p2015 = _native.p2015
read_pnt = _native.read_pnt
shot_noise = _native.shot_noise
write_pnt = _native.write_pnt

__all__ = ["cr2020", "p2015", "read_pnt", "shot_noise", "write_pnt"]
