//! ImageJ metadata in TIFF files: parsed and reported, applied only when the caller trusts it.
//!
//! ImageJ writes `key=value` lines into the first page's `ImageDescription` (`ImageJ=1.52p`,
//! `images=`, `slices=`, `spacing=` (z step in `unit`s), `unit=`), and the pixel size as
//! `XResolution`/`YResolution` (pixels per `unit`). These are often wrong (default `unit=inch`,
//! or `pixel` when uncalibrated), so the reader reports them and never applies them silently.

use serde::{Deserialize, Serialize};

/// ImageJ metadata of a TIFF.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ImageJInfo {
    /// `ImageJ=` version string.
    pub version: Option<String>,
    /// `images=`: number of images ImageJ says the file holds.
    pub images: Option<usize>,
    /// `slices=`: number of z slices.
    pub slices: Option<usize>,
    /// `frames=`, if present (time points; > 1 means the file is not a plain z stack).
    pub frames: Option<usize>,
    /// `channels=`, if present (> 1 means channels are interleaved with slices).
    pub channels: Option<usize>,
    /// `spacing=`: z step in `unit`s.
    pub spacing: Option<f64>,
    /// `unit=` as written (`micron`, `inch`, `mm`…).
    pub unit: Option<String>,
    /// Pixel width in `unit`s (1 / XResolution), if the tag is present.
    pub pixel_width: Option<f64>,
    /// Pixel height in `unit`s (1 / YResolution), if the tag is present.
    pub pixel_height: Option<f64>,
    /// The full description text.
    pub raw: String,
}

impl ImageJInfo {
    /// Parses an `ImageDescription`; `None` if it is not an ImageJ description.
    pub fn parse(description: &str) -> Option<ImageJInfo> {
        if !description.starts_with("ImageJ=") {
            return None;
        }
        let mut info = ImageJInfo {
            raw: description.to_string(),
            ..Default::default()
        };
        for line in description.lines() {
            let Some((k, v)) = line.split_once('=') else {
                continue;
            };
            let v = v.trim();
            match k.trim() {
                "ImageJ" => info.version = Some(v.to_string()),
                "images" => info.images = v.parse().ok(),
                "slices" => info.slices = v.parse().ok(),
                "frames" => info.frames = v.parse().ok(),
                "channels" => info.channels = v.parse().ok(),
                "spacing" => info.spacing = v.parse().ok(),
                "unit" => info.unit = Some(v.to_string()),
                _ => {}
            }
        }
        Some(info)
    }

    /// Metres per `unit`, if `unit` is a length unit ImageJ writes.
    pub fn unit_m(&self) -> Option<f64> {
        let u = self.unit.as_deref()?;
        Some(match u {
            "micron" | "microns" | "um" | "\u{b5}m" | "\u{3bc}m" | "\\u00B5m" => 1e-6,
            "nm" | "nanometer" => 1e-9,
            "mm" | "millimeter" => 1e-3,
            "cm" | "centimeter" => 1e-2,
            "m" | "meter" | "metre" => 1.0,
            "inch" | "inches" | "in" => 0.0254,
            _ => return None,
        })
    }

    /// The voxel size `[δx, δy, δz]` [m] this calibration states, if complete (length unit,
    /// X/YResolution and `spacing=`).
    pub fn voxel_size_m(&self) -> Option<[f64; 3]> {
        let u = self.unit_m()?;
        let v = [self.pixel_width?, self.pixel_height?, self.spacing?].map(|x| x * u);
        v.iter().all(|x| x.is_finite() && *x > 0.0).then_some(v)
    }

    /// One-line summary for messages, e.g. `images=100 slices=100 unit=inch`.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        if let Some(v) = self.images {
            parts.push(format!("images={v}"));
        }
        if let Some(v) = self.slices {
            parts.push(format!("slices={v}"));
        }
        if let Some(v) = self.spacing {
            parts.push(format!("spacing={v}"));
        }
        if let Some(v) = &self.unit {
            parts.push(format!("unit={v}"));
        }
        if let Some(v) = self.pixel_width {
            parts.push(format!("pixel_width={v}"));
        }
        if parts.is_empty() {
            "no calibration".into()
        } else {
            parts.join(" ")
        }
    }

    /// Builds the description ImageJ expects for a z stack of `n` slices calibrated in microns.
    pub(crate) fn description_for_stack(n: usize, spacing_um: f64) -> String {
        format!(
            "ImageJ=1.53t\nimages={n}\nslices={n}\nunit=micron\nspacing={spacing_um}\nloop=false\n"
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_fiberform_description() {
        let d = "ImageJ=1.52p\nimages=100\nslices=100\nunit=inch\nloop=false\n";
        let ij = ImageJInfo::parse(d).unwrap();
        assert_eq!(ij.version.as_deref(), Some("1.52p"));
        assert_eq!(ij.images, Some(100));
        assert_eq!(ij.slices, Some(100));
        assert_eq!(ij.unit.as_deref(), Some("inch"));
        assert_eq!(ij.spacing, None);
        assert_eq!(ij.voxel_size_m(), None);
        assert!(ImageJInfo::parse("written by something else").is_none());
    }

    #[test]
    fn complete_calibration_in_microns() {
        let mut ij = ImageJInfo::parse(&ImageJInfo::description_for_stack(5, 20.0)).unwrap();
        ij.pixel_width = Some(10.0);
        ij.pixel_height = Some(10.0);
        let v = ij.voxel_size_m().unwrap();
        assert!((v[0] - 10e-6).abs() < 1e-18 && (v[2] - 20e-6).abs() < 1e-18);
    }
}
