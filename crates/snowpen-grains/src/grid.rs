//! Raster indexing of a `(z, y, x)` grid and its 26-neighbourhood.

/// Shape of a C-order `(z, y, x)` grid with helpers for linear voxel indices.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Grid {
    pub nz: usize,
    pub ny: usize,
    pub nx: usize,
    /// The 26 neighbour offsets `(dz, dy, dx)` with their linear index offset, in raster order
    /// of the offset (dz, then dy, then dx, each −1..=1).
    offsets: [([isize; 3], isize); 26],
}

impl Grid {
    pub fn new(shape: [usize; 3]) -> Self {
        let [nz, ny, nx] = shape;
        let mut offsets = [([0isize; 3], 0isize); 26];
        let mut n = 0;
        for dz in -1..=1isize {
            for dy in -1..=1isize {
                for dx in -1..=1isize {
                    if (dz, dy, dx) != (0, 0, 0) {
                        let lin = (dz * ny as isize + dy) * nx as isize + dx;
                        offsets[n] = ([dz, dy, dx], lin);
                        n += 1;
                    }
                }
            }
        }
        Self {
            nz,
            ny,
            nx,
            offsets,
        }
    }

    /// `(k, j, i)` of linear index `p`.
    #[inline]
    pub fn coords(&self, p: usize) -> [usize; 3] {
        let i = p % self.nx;
        let r = p / self.nx;
        [r / self.ny, r % self.ny, i]
    }

    /// True if voxel `(k, j, i)` lies on a face of the grid.
    #[inline]
    pub fn on_border(&self, [k, j, i]: [usize; 3]) -> bool {
        k == 0 || j == 0 || i == 0 || k + 1 == self.nz || j + 1 == self.ny || i + 1 == self.nx
    }

    /// Calls `f(q)` for every 26-neighbour `q` of `p` inside the grid, in the fixed offset order.
    #[inline]
    pub fn for_each_neighbour(&self, p: usize, mut f: impl FnMut(usize)) {
        let c = self.coords(p);
        if !self.on_border(c) {
            for &(_, lin) in &self.offsets {
                f((p as isize + lin) as usize);
            }
        } else {
            let dims = [self.nz as isize, self.ny as isize, self.nx as isize];
            for &(o, lin) in &self.offsets {
                let inside = (0..3).all(|a| {
                    let v = c[a] as isize + o[a];
                    v >= 0 && v < dims[a]
                });
                if inside {
                    f((p as isize + lin) as usize);
                }
            }
        }
    }
}
