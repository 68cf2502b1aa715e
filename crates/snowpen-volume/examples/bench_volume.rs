//! Volume read benchmark: throughput and peak memory of `read_volume` for u16 cubes in every
//! format, next to `cat FILE > /dev/null` on the same file(s).
//!
//! ```text
//! cargo run --release -p snowpen-volume --example bench_volume [--features hdf5] -- [SIZES…] [--dir DIR]
//! ```
//! Default sizes: 256 512. Each read runs in a fresh child process (this executable with
//! `--child`), which reports its peak resident set (`VmHWM` from /proc/self/status) and its
//! resident set just before the read. "Cold" means the file's pages were evicted from the page
//! cache first (`dd iflag=nocache count=0` per file: only these files, the rest of the
//! machine's cache is untouched); "warm" means read again right after. Prints a Markdown table.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use ndarray::Array3;
use snowpen_volume::{
    read_volume, write_mhd, write_npy, write_nrrd, write_png_dir, write_tiff, write_tiff_dir,
    ReadOptions, TiffWriteOptions, Volume, VoxelSizeChoice,
};

fn status_kb(field: &str) -> u64 {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    s.lines()
        .find(|l| l.starts_with(field))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// CPU time (user + system) of this process [s], from /proc/self/stat (clock ticks of 10 ms).
fn cpu_secs() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // After the parenthesised command name come fields 3.. (state first, not numeric);
    // utime and stime are fields 14 and 15.
    let rest = s.rsplit_once(')').map(|r| r.1).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|x| x.parse::<u64>().ok()).unwrap_or(0);
    (tick(11) + tick(12)) as f64 / 100.0
}

/// Child mode: read one volume, print `secs rss_before_kb hwm_kb checksum cpu_secs`.
fn child(path: &Path) {
    let rss_before = status_kb("VmRSS:");
    let cpu0 = cpu_secs();
    let t = Instant::now();
    let im = read_volume(
        path,
        &ReadOptions::new(VoxelSizeChoice::user_isotropic_m(1e-5)),
    )
    .expect("read");
    let secs = t.elapsed().as_secs_f64();
    let cpu = cpu_secs() - cpu0;
    let hwm = status_kb("VmHWM:");
    let v = im.volume.as_u16().expect("u16");
    let checksum: u64 = v.data.iter().map(|&x| x as u64).sum();
    println!("{secs} {rss_before} {hwm} {checksum} {cpu}");
}

fn files_of(path: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut push = |p: &Path| {
        if p.is_dir() {
            for e in std::fs::read_dir(p).unwrap() {
                out.push(e.unwrap().path());
            }
        } else {
            out.push(p.to_path_buf());
        }
    };
    push(path);
    // Header formats: the raw data file sits next to the header.
    let raw = path.with_extension("raw");
    if raw.exists() && raw != path {
        out.push(raw);
    }
    let side = path.with_extension("json");
    if side.exists() && side != path {
        out.push(side);
    }
    out
}

fn evict(files: &[PathBuf]) {
    // Dirty pages cannot be dropped: sync these files first (coreutils `sync FILE…`).
    assert!(Command::new("sync")
        .args(files)
        .status()
        .map(|s| s.success())
        .unwrap_or(false));
    for f in files {
        let ok = Command::new("dd")
            .arg(format!("if={}", f.display()))
            .args(["iflag=nocache", "count=0", "status=none"])
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
        assert!(ok, "dd eviction failed for {}", f.display());
    }
}

fn time_cat(files: &[PathBuf]) -> f64 {
    let t = Instant::now();
    let st = Command::new("cat")
        .args(files)
        .stdout(Stdio::null())
        .status()
        .expect("cat");
    assert!(st.success());
    t.elapsed().as_secs_f64()
}

struct ChildResult {
    secs: f64,
    rss_before_kb: u64,
    hwm_kb: u64,
    checksum: u64,
    cpu_secs: f64,
}

fn time_read(path: &Path) -> ChildResult {
    let out = Command::new(std::env::current_exe().unwrap())
        .arg("--child")
        .arg(path)
        .output()
        .expect("spawn child");
    assert!(
        out.status.success(),
        "child failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = String::from_utf8_lossy(&out.stdout);
    let v: Vec<&str> = s.split_whitespace().collect();
    ChildResult {
        secs: v[0].parse().unwrap(),
        rss_before_kb: v[1].parse().unwrap(),
        hwm_kb: v[2].parse().unwrap(),
        checksum: v[3].parse().unwrap(),
        cpu_secs: v[4].parse().unwrap(),
    }
}

fn make_volume(n: usize) -> Volume<u16> {
    // Smooth structure plus per-voxel noise, over most of the 16-bit range (CT-like).
    let data = Array3::from_shape_fn((n, n, n), |(k, j, i)| {
        let mut h = (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ (i as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
        h ^= h >> 29;
        h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 32;
        let smooth =
            ((k as f64 * 0.05).sin() + (j as f64 * 0.07).cos() + (i as f64 * 0.03).sin() + 3.0)
                * 8000.0;
        (smooth as u64 + (h & 0x0FFF)).min(65535) as u16
    });
    Volume::new(data, 1e-5).unwrap()
}

fn bytes_of(files: &[PathBuf]) -> u64 {
    files
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0))
        .sum()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--child") {
        child(Path::new(&args[1]));
        return;
    }
    let mut sizes = Vec::new();
    let mut base = std::env::temp_dir();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--dir" {
            base = PathBuf::from(it.next().expect("--dir DIR"));
        } else {
            sizes.push(a.parse::<usize>().expect("size"));
        }
    }
    if sizes.is_empty() {
        sizes = vec![256, 512];
    }
    let work = base.join(format!("snowpen-bench-volume-{}", std::process::id()));
    std::fs::create_dir_all(&work).unwrap();

    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_default();
    let date = Command::new("date")
        .arg("-u")
        .arg("+%Y-%m-%d %H:%M UTC")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    println!(
        "Machine: {cpu}, {} logical CPUs; date: {date}; temp dir: {}",
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0),
        base.display()
    );
    println!("MB = 10^6 bytes. Throughput = bytes of the file(s) / wall time. CPU = user+system time of the read (10 ms ticks). Peak = child VmHWM; Δ = VmHWM − VmRSS before the read.");
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "Load average at start: {}",
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!();
    println!("| size | format | file(s) | MB on disk | cat cold MB/s | read cold MB/s | cat warm MB/s | read warm MB/s | voxel MB/s (warm) | read CPU s (warm) | peak RSS MiB | peak / data | Δ peak / data |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");

    type Writer = fn(&Path, &Volume<u16>);
    let mut formats: Vec<(&str, &str, Writer)> = vec![
        ("TIFF multi-page", "v.tif", |p, v| {
            write_tiff(p, v, &TiffWriteOptions::default()).unwrap()
        }),
        ("TIFF slice dir", "tifdir", |p, v| {
            write_tiff_dir(p, v, &TiffWriteOptions::default()).unwrap()
        }),
        ("PNG slice dir", "pngdir", |p, v| {
            write_png_dir(p, v).unwrap()
        }),
        ("raw + MHD", "v.mhd", |p, v| write_mhd(p, v).unwrap()),
        ("raw + NRRD", "v.nhdr", |p, v| write_nrrd(p, v).unwrap()),
        ("NPY", "v.npy", |p, v| write_npy(p, v).unwrap()),
    ];
    #[cfg(feature = "hdf5")]
    formats.push(("HDF5", "v.h5", |p, v| {
        snowpen_volume::write_hdf5(p, v).unwrap()
    }));
    #[cfg(not(feature = "hdf5"))]
    let _ = &mut formats;

    for &n in &sizes {
        let vol = make_volume(n);
        let data_bytes = (n * n * n * 2) as u64;
        let expect: u64 = vol.data.iter().map(|&x| x as u64).sum();
        for (name, file, write) in &formats {
            let path = work.join(format!("{n}_{file}"));
            write(&path, &vol);
            let files = files_of(&path);
            let disk = bytes_of(&files);
            evict(&files);
            let cat_cold = time_cat(&files);
            evict(&files);
            let cold = time_read(&path);
            let cat_warm = time_cat(&files);
            let warm = time_read(&path);
            assert_eq!(cold.checksum, expect, "{name}: wrong data");
            assert_eq!(warm.checksum, expect, "{name}: wrong data");
            let mb = disk as f64 / 1e6;
            let delta = (cold.hwm_kb.max(warm.hwm_kb) - cold.rss_before_kb.min(warm.rss_before_kb))
                as f64
                * 1024.0;
            println!(
                "| {n}³ u16 | {name} | {} | {mb:.1} | {:.0} | {:.0} | {:.0} | {:.0} | {:.0} | {:.2} | {:.1} | {:.3} | {:.3} |",
                files.len(),
                mb / cat_cold,
                mb / cold.secs,
                mb / cat_warm,
                mb / warm.secs,
                data_bytes as f64 / 1e6 / warm.secs,
                warm.cpu_secs,
                cold.hwm_kb.max(warm.hwm_kb) as f64 / 1024.0,
                cold.hwm_kb.max(warm.hwm_kb) as f64 * 1024.0 / data_bytes as f64,
                delta / data_bytes as f64,
            );
            if path.is_dir() {
                std::fs::remove_dir_all(&path).unwrap();
            } else {
                for f in &files {
                    std::fs::remove_file(f).unwrap();
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&work);
}
