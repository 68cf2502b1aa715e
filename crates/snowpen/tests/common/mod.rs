//! Shared inputs and comparisons of the CLI tests (each test binary uses a part of them).
#![allow(dead_code)]

use serde_json::Value;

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

/// JSON fields that differ between an interrupted (or resumed) run and an uninterrupted one by
/// design: times (wall and CPU), memory and dates of this machine, the DEM cost estimate measured on it, and
/// `resumed` (which records the interruption itself).
pub const NOT_COMPARED: &[&str] = &[
    "wall_time_s",
    "total_wall_time_s",
    "runtime_s",
    "timings_s",
    "peak_memory_bytes",
    "date_utc",
    "cost_estimate",
    "steps_wall_time_s",
    "cpu_time_s",
    "resumed",
];

/// `value` without the fields of [`NOT_COMPARED`], at any depth.
pub fn comparable(value: &Value) -> Value {
    match value {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| !NOT_COMPARED.contains(&k.as_str()))
                .map(|(k, v)| (k.clone(), comparable(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(comparable).collect()),
        v => v.clone(),
    }
}
