//! PNG and SVG plots (plotters) with an embedded font, so no system font is needed.
//!
//! A [`Figure`] is a grid of [`Chart`] panels; each chart holds line, point or disc series in data
//! coordinates. [`Figure::render`] writes `<stem>.png` and `<stem>.svg`. The font is DejaVu Sans
//! Mono (Bitstream Vera / DejaVu licence, `assets/DejaVu-LICENSE.txt`), compiled in with
//! `include_bytes!`.

use crate::error::{Result, VizError};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");
static REGISTER: Once = Once::new();

fn ensure_font() {
    REGISTER.call_once(|| {
        // The embedded file is a valid TrueType font; a failure here would be a build defect
        // that every plot test catches (text would be missing and drawing would error).
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// How a series is drawn.
#[derive(Debug, Clone, PartialEq)]
pub enum SeriesKind {
    /// Connected line.
    Line,
    /// Small filled markers (size in pixels).
    Points(u32),
    /// Filled discs of the given radii in data units (x and y scaled alike only if the chart's
    /// ranges have the same aspect as the panel; used for slice views).
    Discs(Vec<f64>),
}

/// One data series.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label (empty: no legend entry).
    pub label: String,
    /// Data points `(x, y)`.
    pub points: Vec<(f64, f64)>,
    /// Drawing style.
    pub kind: SeriesKind,
    /// RGB colour of the whole series.
    pub color: (u8, u8, u8),
    /// Optional per-point colours (overrides `color`; same length as `points`).
    pub point_colors: Option<Vec<(u8, u8, u8)>>,
}

impl Series {
    /// A line series.
    pub fn line(label: &str, points: Vec<(f64, f64)>, color: (u8, u8, u8)) -> Series {
        Series {
            label: label.into(),
            points,
            kind: SeriesKind::Line,
            color,
            point_colors: None,
        }
    }

    /// A scatter series with markers of `size_px` pixels.
    pub fn points(
        label: &str,
        points: Vec<(f64, f64)>,
        color: (u8, u8, u8),
        size_px: u32,
    ) -> Series {
        Series {
            label: label.into(),
            points,
            kind: SeriesKind::Points(size_px),
            color,
            point_colors: None,
        }
    }
}

/// One panel: axes, labels and series.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Chart {
    /// Panel title.
    pub title: String,
    /// x-axis label (with unit).
    pub x_label: String,
    /// y-axis label (with unit).
    pub y_label: String,
    /// Series drawn in order.
    pub series: Vec<Series>,
    /// Fixed x range; `None` = from the data.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range; `None` = from the data.
    pub y_range: Option<(f64, f64)>,
    /// Text written inside the panel, top left (e.g. why a series is missing). A panel with a
    /// note and no data point shows only its title and the note: no empty axes.
    pub note: Option<String>,
}

/// A figure: `rows × cols` panels, row-major, in a `width × height` pixel canvas. In one column,
/// a panel holding only a note is a third as tall as the others.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// Panels, row-major.
    pub panels: Vec<Chart>,
    /// Grid rows.
    pub rows: usize,
    /// Grid columns.
    pub cols: usize,
    /// Canvas width [px].
    pub width: u32,
    /// Canvas height [px].
    pub height: u32,
}

/// A colour palette for distinct series.
pub const PALETTE: [(u8, u8, u8); 6] = [
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (127, 127, 127),
];

/// Maps `t ∈ [0, 1]` to a blue → yellow → red colour (clamped).
pub fn colormap(t: f64) -> (u8, u8, u8) {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let lerp = |a: f64, b: f64, s: f64| (a + (b - a) * s).round() as u8;
    if t < 0.5 {
        let s = t / 0.5;
        (
            lerp(40.0, 250.0, s),
            lerp(60.0, 220.0, s),
            lerp(200.0, 40.0, s),
        )
    } else {
        let s = (t - 0.5) / 0.5;
        (
            lerp(250.0, 200.0, s),
            lerp(220.0, 20.0, s),
            lerp(40.0, 20.0, s),
        )
    }
}

fn range_of(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo <= f64::EPSILON * hi.abs().max(1.0) {
        let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        return (lo - pad, hi + pad);
    }
    let pad = 0.03 * (hi - lo);
    (lo - pad, hi + pad)
}

impl Chart {
    fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        let xs = self.series.iter().flat_map(|s| {
            let r = match &s.kind {
                SeriesKind::Discs(r) => r.clone(),
                _ => vec![0.0; s.points.len()],
            };
            s.points
                .iter()
                .zip(r)
                .flat_map(|(p, r)| [p.0 - r, p.0 + r])
                .collect::<Vec<_>>()
        });
        let ys = self.series.iter().flat_map(|s| {
            let r = match &s.kind {
                SeriesKind::Discs(r) => r.clone(),
                _ => vec![0.0; s.points.len()],
            };
            s.points
                .iter()
                .zip(r)
                .flat_map(|(p, r)| [p.1 - r, p.1 + r])
                .collect::<Vec<_>>()
        });
        (
            self.x_range.unwrap_or_else(|| range_of(xs)),
            self.y_range.unwrap_or_else(|| range_of(ys)),
        )
    }

    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        let empty = self.series.iter().all(|s| s.points.is_empty());
        if let (true, Some(note)) = (empty, &self.note) {
            let inner = area
                .titled(&self.title, ("sans-serif", 18))
                .map_err(|e| e.to_string())?;
            return draw_note(&inner, note, (40, 40));
        }
        let ((x0, x1), (y0, mut y1)) = self.ranges();
        if self.note.is_some() && self.y_range.is_none() {
            // Headroom for the note, so that it covers no data.
            y1 += 0.12 * (y1 - y0);
        }
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(62)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(self.x_label.as_str())
            .y_desc(self.y_label.as_str())
            .label_style(("sans-serif", 13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| e.to_string())?;
        let mut any_label = false;
        for s in &self.series {
            let c = RGBColor(s.color.0, s.color.1, s.color.2);
            let colour_at = |i: usize| {
                s.point_colors
                    .as_ref()
                    .and_then(|v| v.get(i))
                    .map(|&(r, g, b)| RGBColor(r, g, b))
                    .unwrap_or(c)
            };
            let anno = match &s.kind {
                SeriesKind::Line => chart
                    .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(1)))
                    .map_err(|e| e.to_string())?,
                SeriesKind::Points(size) => chart
                    .draw_series(
                        s.points
                            .iter()
                            .enumerate()
                            .map(|(i, &p)| Circle::new(p, *size, colour_at(i).filled())),
                    )
                    .map_err(|e| e.to_string())?,
                SeriesKind::Discs(radii) => chart
                    .draw_series(s.points.iter().zip(radii).enumerate().map(
                        |(i, (&(x, y), &r))| {
                            let poly: Vec<(f64, f64)> = (0..20)
                                .map(|k| {
                                    let a = k as f64 * std::f64::consts::TAU / 20.0;
                                    (x + r * a.cos(), y + r * a.sin())
                                })
                                .collect();
                            Polygon::new(poly, colour_at(i).filled())
                        },
                    ))
                    .map_err(|e| e.to_string())?,
            };
            if !s.label.is_empty() {
                any_label = true;
                anno.label(s.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            }
        }
        if any_label {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(|e| e.to_string())?;
        }
        if let Some(note) = &self.note {
            // Top left of the plotting area: margin + y-label area, margin + caption.
            draw_note(area, note, (12 + 62 + 10, 12 + 30 + 8))?;
        }
        Ok(())
    }
}

/// Writes `text` at pixel `at` of `area`, word-wrapped to the area's width, on a white box.
fn draw_note<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    at: (i32, i32),
) -> std::result::Result<(), String> {
    const CHAR_PX: i32 = 8; // DejaVu Sans Mono at 14 px
    const LINE_PX: i32 = 18;
    let width = area.dim_in_pixel().0 as i32;
    let max_chars = ((width - at.0 - 20) / CHAR_PX).max(20) as usize;
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        match lines.last_mut() {
            Some(l) if l.chars().count() + 1 + word.chars().count() <= max_chars => {
                l.push(' ');
                l.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    let longest = lines.iter().map(|l| l.chars().count()).max().unwrap_or(0) as i32;
    area.draw(&Rectangle::new(
        [
            (at.0 - 6, at.1 - 4),
            (
                at.0 + longest * CHAR_PX + 6,
                at.1 + lines.len() as i32 * LINE_PX + 2,
            ),
        ],
        WHITE.mix(0.9).filled(),
    ))
    .map_err(|e| e.to_string())?;
    let style = ("sans-serif", 14).into_font().color(&RGBColor(90, 60, 20));
    for (k, line) in lines.iter().enumerate() {
        area.draw_text(line, &style, (at.0, at.1 + k as i32 * LINE_PX))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

impl Figure {
    /// A one-panel figure of 900 × 560 px.
    pub fn single(chart: Chart) -> Figure {
        Figure {
            panels: vec![chart],
            rows: 1,
            cols: 1,
            width: 900,
            height: 560,
        }
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, Shift>,
    ) -> std::result::Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let areas = if self.cols <= 1 && self.panels.len() > 1 {
            // One column: a panel with only a note (no data) gets a third of the height of
            // one with data.
            let weight = |c: &Chart| {
                if c.note.is_some() && c.series.iter().all(|s| s.points.is_empty()) {
                    1
                } else {
                    3
                }
            };
            let total: u32 = self.panels.iter().map(weight).sum();
            let mut at = 0;
            let breaks: Vec<i32> = self.panels[..self.panels.len() - 1]
                .iter()
                .map(|c| {
                    at += weight(c);
                    (self.height as u64 * at as u64 / total as u64) as i32
                })
                .collect();
            root.split_by_breakpoints(Vec::<i32>::new(), breaks)
        } else {
            root.split_evenly((self.rows.max(1), self.cols.max(1)))
        };
        for (chart, area) in self.panels.iter().zip(areas.iter()) {
            chart.draw(area)?;
        }
        root.present().map_err(|e| e.to_string())
    }

    /// Writes `<stem>.png` and `<stem>.svg`; returns both paths.
    pub fn render(&self, stem: &Path) -> Result<Vec<PathBuf>> {
        ensure_font();
        let png = stem.with_extension("png");
        let svg = stem.with_extension("svg");
        if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| VizError::io(dir, e))?;
        }
        self.draw(BitMapBackend::new(&png, (self.width, self.height)).into_drawing_area())
            .map_err(|message| VizError::Plot {
                path: png.clone(),
                message,
            })?;
        self.draw(SVGBackend::new(&svg, (self.width, self.height)).into_drawing_area())
            .map_err(|message| VizError::Plot {
                path: svg.clone(),
                message,
            })?;
        Ok(vec![png, svg])
    }
}

/// Colour of ice-outline pixels in [`phase_slice_png`].
pub const ICE_OUTLINE_RGB: (u8, u8, u8) = (220, 30, 30);
/// Colour blended (50 %) into air-bubble pixels in [`phase_slice_png`].
pub const BUBBLE_RGB: (u8, u8, u8) = (30, 90, 230);

/// Whether pixel (i, j) of a row-major `width`-wide grid has a 4-neighbour `q` with
/// `differs(value at q)`.
fn any_neighbour<T: Copy>(
    grid: &[T],
    width: usize,
    height: usize,
    (i, j): (usize, usize),
    differs: impl Fn(T) -> bool,
) -> bool {
    [(0isize, 1isize), (0, -1), (1, 0), (-1, 0)]
        .iter()
        .any(|&(dj, di)| {
            let (jj, ii) = (j as isize + dj, i as isize + di);
            jj >= 0
                && ii >= 0
                && (jj as usize) < height
                && (ii as usize) < width
                && differs(grid[jj as usize * width + ii as usize])
        })
}

/// Writes `path` (PNG): `panels` images of `width` × `height` pixels side by side (8 px apart)
/// under a one-line `title`, pixel (i, j) of panel `p` coloured `colour(p, i, j)` (`None`:
/// white), row 0 at the top, every pixel enlarged to whole pixels of about 512 / max(w, h).
/// `given` is the number of values the caller was handed, checked against width × height.
fn write_slice_png(
    path: &Path,
    (width, height, given): (usize, usize, usize),
    panels: u32,
    title: &str,
    colour: impl Fn(u32, usize, usize) -> Option<(u8, u8, u8)>,
) -> Result<PathBuf> {
    let n = width * height;
    if n == 0 || given != n {
        return Err(VizError::Plot {
            path: path.into(),
            message: format!(
                "slice of {width} × {height} pixels needs {n} values per grid, got {given}"
            ),
        });
    }
    ensure_font();
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| VizError::io(dir, e))?;
    }
    let scale = (512 / width.max(height)).clamp(1, 8) as u32;
    let (header, gap) = (28u32, 8u32);
    let (pw, ph) = (width as u32 * scale, height as u32 * scale);
    let size = (panels * pw + (panels - 1) * gap, ph + header);
    let draw = || -> std::result::Result<(), String> {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        root.draw_text(title, &("sans-serif", 15).into_text_style(&root), (6, 6))
            .map_err(|e| e.to_string())?;
        for p in 0..panels {
            for j in 0..height {
                for i in 0..width {
                    let Some((r, g, b)) = colour(p, i, j) else {
                        continue;
                    };
                    for dy in 0..scale {
                        for dx in 0..scale {
                            let x = (p * (pw + gap) + i as u32 * scale + dx) as i32;
                            let y = (header + j as u32 * scale + dy) as i32;
                            root.draw_pixel((x, y), &RGBColor(r, g, b))
                                .map_err(|e| e.to_string())?;
                        }
                    }
                }
            }
        }
        root.present().map_err(|e| e.to_string())
    };
    draw().map_err(|message| VizError::Plot {
        path: path.into(),
        message,
    })?;
    Ok(path.to_path_buf())
}

/// Writes `path` (PNG): one slice of a segmented volume, the grey image on the left and the same
/// image with the phases drawn on it on the right — ice pixels with a non-ice 4-neighbour in
/// [`ICE_OUTLINE_RGB`], bubble pixels (phase 2) tinted with [`BUBBLE_RGB`] — under a one-line
/// `title`. `grey` and `phases` are `height` rows of `width` values (row-major, row 0 drawn at
/// the top); grey is scaled between its 0.5 and 99.5 % quantiles; small slices are enlarged by
/// whole pixels to about 512 px per panel.
pub fn phase_slice_png(
    path: &Path,
    grey: &[f32],
    phases: &[u8],
    width: usize,
    height: usize,
    title: &str,
) -> Result<PathBuf> {
    if grey.len() != phases.len() {
        return Err(VizError::Plot {
            path: path.into(),
            message: format!(
                "slice: {} grey values but {} phases",
                grey.len(),
                phases.len()
            ),
        });
    }
    let mut sorted: Vec<f32> = grey.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    let quantile = |q: f64| {
        sorted
            .get(((sorted.len().max(1) - 1) as f64 * q).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let (lo, hi) = (quantile(0.005), quantile(0.995));
    let span = if hi > lo { hi - lo } else { 1.0 };
    let level = |v: f32| (((v - lo) / span).clamp(0.0, 1.0) * 255.0).round() as u8;
    write_slice_png(
        path,
        (width, height, grey.len()),
        2,
        title,
        |panel, i, j| {
            let p = j * width + i;
            let g = level(grey[p]);
            if panel == 0 {
                return Some((g, g, g));
            }
            let mix = |a: u8, b: u8| ((a as u16 + b as u16) / 2) as u8;
            Some(match phases[p] {
                1 if any_neighbour(phases, width, height, (i, j), |q| q != 1) => ICE_OUTLINE_RGB,
                2 => (
                    mix(g, BUBBLE_RGB.0),
                    mix(g, BUBBLE_RGB.1),
                    mix(g, BUBBLE_RGB.2),
                ),
                _ => (g, g, g),
            })
        },
    )
}

/// Colour of grain `label` in [`grain_slice_png`]: hues spread by the golden ratio, so
/// neighbouring labels differ.
pub fn grain_colour(label: u32) -> (u8, u8, u8) {
    let h = (label as f64 * 0.618_033_988_75).fract() * 6.0;
    let (s, v) = (0.55, 0.95);
    let c = v * s;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    let q = |t: f64| ((t + m) * 255.0).round() as u8;
    (q(r), q(g), q(b))
}

/// Writes `path` (PNG): one slice of a grain-label grid (`height` rows of `width` labels,
/// row-major, row 0 at the top; 0 = not ice) under a one-line `title`: each grain in its
/// [`grain_colour`], pixels touching another grain (the faces where the ice was split) black,
/// non-ice white; small slices are enlarged by whole pixels to about 512 px.
pub fn grain_slice_png(
    path: &Path,
    labels: &[u32],
    width: usize,
    height: usize,
    title: &str,
) -> Result<PathBuf> {
    write_slice_png(path, (width, height, labels.len()), 1, title, |_, i, j| {
        let l = labels[j * width + i];
        if l == 0 {
            None
        } else if any_neighbour(labels, width, height, (i, j), |o| o != 0 && o != l) {
            Some((0, 0, 0))
        } else {
            Some(grain_colour(l))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grain_slice_colours_grains_and_blackens_split_faces() {
        // 6 × 4 slice: grain 1 in columns 0..3, grain 2 in columns 3..5, pore in column 5.
        let (w, h) = (6usize, 4usize);
        let labels: Vec<u32> = (0..w * h)
            .map(|p| match p % w {
                0..=2 => 1,
                3 | 4 => 2,
                _ => 0,
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("grains.png");
        grain_slice_png(&path, &labels, w, h, "test grains").unwrap();
        let decoder = png::Decoder::new(std::fs::File::open(&path).unwrap());
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (6 * 8, 4 * 8 + 28));
        let channels = info.line_size / info.width as usize;
        let at = |i: u32, j: u32| {
            let o = (28 + j * 8 + 4) as usize * info.line_size + (i * 8 + 4) as usize * channels;
            (buf[o], buf[o + 1], buf[o + 2])
        };
        assert_eq!(at(0, 1), grain_colour(1));
        assert_eq!(at(4, 1), grain_colour(2));
        assert_ne!(grain_colour(1), grain_colour(2));
        // Columns 2 and 3 touch the other grain: black; column 5 is pore: white.
        assert_eq!(at(2, 0), (0, 0, 0));
        assert_eq!(at(3, 3), (0, 0, 0));
        assert_eq!(at(5, 2), (255, 255, 255));
        assert!(grain_slice_png(&path, &labels[1..], w, h, "").is_err());
    }

    #[test]
    fn phase_slice_outlines_ice_and_tints_bubbles() {
        // 10 × 8 slice: a 4 × 4 ice square at rows 2..6, columns 3..7 (grey 100), one bubble
        // pixel at row 0, column 0 (grey 0), liquid elsewhere (grey 200).
        let (w, h) = (10usize, 8usize);
        let mut phases = vec![0u8; w * h];
        let mut grey = vec![200.0f32; w * h];
        for j in 2..6 {
            for i in 3..7 {
                phases[j * w + i] = 1;
                grey[j * w + i] = 100.0;
            }
        }
        phases[0] = 2;
        grey[0] = 0.0;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("slice.png");
        phase_slice_png(&path, &grey, &phases, w, h, "test slice").unwrap();
        let decoder = png::Decoder::new(std::fs::File::open(&path).unwrap());
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        // Scale 8 (512 / 10 clamped), panels 80 × 64, gap 8, header 28.
        assert_eq!((info.width, info.height), (2 * 80 + 8, 64 + 28));
        let channels = info.line_size / info.width as usize;
        let pixel = |x: u32, y: u32| {
            let o = y as usize * info.line_size + x as usize * channels;
            (buf[o], buf[o + 1], buf[o + 2])
        };
        let at = |panel: u32, i: u32, j: u32| pixel(panel * 88 + i * 8 + 4, 28 + j * 8 + 4);
        // Ice edge pixel (row 2, column 3): red on the right, its grey on the left.
        assert_eq!(at(1, 3, 2), ICE_OUTLINE_RGB);
        let g = at(0, 3, 2);
        assert!(g.0 == g.1 && g.1 == g.2 && g.0 > 0 && g.0 < 255, "{g:?}");
        // Ice interior (row 3, column 4): the same grey in both panels.
        assert_eq!(at(1, 4, 3), at(0, 4, 3));
        // Liquid (brightest, 255) and the bubble (darkest, 0) tinted half way to blue.
        assert_eq!(at(0, 9, 7), (255, 255, 255));
        assert_eq!(at(1, 0, 0), (15, 45, 115));
        // Mismatched lengths are a clear error, not a panic.
        let e = phase_slice_png(&path, &grey[1..], &phases, w, h, "").unwrap_err();
        assert!(
            e.to_string().contains("79 grey values but 80 phases"),
            "{e}"
        );
        let e = phase_slice_png(&path, &grey[1..], &phases[1..], w, h, "").unwrap_err();
        assert!(
            e.to_string().contains("needs 80 values per grid, got 79"),
            "{e}"
        );
    }

    #[test]
    fn renders_png_and_svg_with_text() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("t");
        let mut chart = Chart {
            title: "test plot".into(),
            x_label: "depth [mm]".into(),
            y_label: "force [N]".into(),
            ..Default::default()
        };
        chart
            .series
            .push(Series::line("a", vec![(0.0, 0.0), (1.0, 2.0)], PALETTE[0]));
        chart.series.push(Series {
            label: String::new(),
            points: vec![(0.5, 1.0)],
            kind: SeriesKind::Discs(vec![0.1]),
            color: PALETTE[1],
            point_colors: Some(vec![colormap(0.7)]),
        });
        let files = Figure::single(chart).render(&stem).unwrap();
        let png = std::fs::read(&files[0]).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(svg.contains("<svg") && svg.contains("test plot") && svg.contains("depth [mm]"));
    }
}
