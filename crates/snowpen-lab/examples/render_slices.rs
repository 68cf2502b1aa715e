//! Writes the documentation images `docs/img/synth_<preset>.png`: the middle z slice of a
//! default 128³ sample of each preset, as three panels — grain labels (random colours, pores
//! black, bond interfaces white), true phases (liquid blue-grey, ice white, bubbles black) and
//! the simulated CT grey image.
//!
//! `cargo run --release -p snowpen-lab --example render_slices [-- OUT_DIR]`
use std::path::PathBuf;

use snowpen_core::NoProgress;
use snowpen_synth::{generate, Preset, SynthParams};

fn colour(label: u32) -> [u8; 3] {
    // Deterministic pseudo-random bright colour per label.
    let mut h = label.wrapping_mul(0x9E37_79B9) ^ 0x5bd1_e995;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    [
        64 + (h & 0xbf) as u8,
        64 + ((h >> 8) & 0xbf) as u8,
        64 + ((h >> 16) & 0xbf) as u8,
    ]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = match std::env::args().nth(1) {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../docs/img"),
    };
    std::fs::create_dir_all(&dir)?;
    for preset in Preset::ALL {
        let p = SynthParams::preset(preset);
        let s = generate(&p.check()?, &NoProgress)?;
        let [nz, ny, nx] = s.micro.labels.shape();
        let k = nz / 2;
        let gap = 4;
        let w = 3 * nx + 2 * gap;
        let mut img = vec![255u8; w * ny * 3];
        let (gmin, gmax) = (
            p.ct.grey_bubble.min(p.ct.grey_ice) as f64 - 3000.0,
            p.ct.grey_liquid as f64 + 3000.0,
        );
        for j in 0..ny {
            // Image row 0 is the top: show +y upwards.
            let row = ny - 1 - j;
            for i in 0..nx {
                let l = s.micro.labels.data[[k, j, i]];
                let mut c = if l == 0 { [0, 0, 0] } else { colour(l) };
                if l != 0 {
                    let nb = [(0isize, 1isize), (0, -1), (1, 0), (-1, 0)];
                    for (dj, di) in nb {
                        let (jj, ii) = (j as isize + dj, i as isize + di);
                        if jj >= 0 && ii >= 0 && (jj as usize) < ny && (ii as usize) < nx {
                            let m = s.micro.labels.data[[k, jj as usize, ii as usize]];
                            if m != 0 && m != l {
                                c = [255, 255, 255];
                            }
                        }
                    }
                }
                let ph = match s.ct.phases.data[[k, j, i]] {
                    1 => [235, 235, 235],
                    2 => [20, 20, 20],
                    _ => [70, 90, 130],
                };
                let g = s.ct.grey.data[[k, j, i]] as f64;
                let gv = (((g - gmin) / (gmax - gmin)).clamp(0.0, 1.0) * 255.0) as u8;
                for (panel, px) in [c, ph, [gv; 3]].iter().enumerate() {
                    let x = panel * (nx + gap) + i;
                    let o = (row * w + x) * 3;
                    img[o..o + 3].copy_from_slice(px);
                }
            }
        }
        // Upscale ×2 (nearest neighbour) for legibility.
        let (w2, h2) = (2 * w, 2 * ny);
        let mut big = vec![0u8; w2 * h2 * 3];
        for y in 0..h2 {
            for x in 0..w2 {
                let (o, q) = ((y * w2 + x) * 3, ((y / 2) * w + x / 2) * 3);
                big[o..o + 3].copy_from_slice(&img[q..q + 3]);
            }
        }
        let path = dir.join(format!("synth_{}.png", preset.name().to_lowercase()));
        let file = std::io::BufWriter::new(std::fs::File::create(&path)?);
        let mut enc = png::Encoder::new(file, w2 as u32, h2 as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()?.write_image_data(&big)?;
        println!("{}", path.display());
    }
    Ok(())
}
