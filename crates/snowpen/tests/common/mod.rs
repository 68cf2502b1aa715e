//! Shared inputs of the CLI tests.

/// An `n[0] × n[1] × n[2]` lattice of touching spheres of radius `r` [m], one clump each, every
/// face neighbour bonded (area 0.1 r²): the spheres and bonds CSV texts of `snowpen penetrate`.
pub fn bonded_lattice_csv(n: [usize; 3], r: f64) -> (String, String) {
    let [nx, ny, nz] = n;
    let id = |i: usize, j: usize, k: usize| 1 + i + nx * (j + ny * k);
    let c = |n: usize| (2 * n + 1) as f64 * r;
    let a = 0.1 * r * r;
    let mut s = String::from("x_m,y_m,z_m,r_m,clump\n");
    let mut b = String::from("clump_a,clump_b,area_m2\n");
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                s += &format!("{},{},{},{r},{}\n", c(i), c(j), c(k), id(i, j, k));
                if i + 1 < nx {
                    b += &format!("{},{},{a}\n", id(i, j, k), id(i + 1, j, k));
                }
                if j + 1 < ny {
                    b += &format!("{},{},{a}\n", id(i, j, k), id(i, j + 1, k));
                }
                if k + 1 < nz {
                    b += &format!("{},{},{a}\n", id(i, j, k), id(i, j, k + 1));
                }
            }
        }
    }
    (s, b)
}
