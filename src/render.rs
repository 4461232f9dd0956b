//! Colour-mapped PNG renderings of grid layers, with a title, a colour bar and units.

use crate::io::write_atomic;
use anyhow::Result;
use gridcore::{Layer, COLS, ROWS};
use std::path::Path;

/// Viridis, sampled at nine evenly spaced stops (0, 1/8, ..., 1).
const VIRIDIS: [[f32; 3]; 9] = [
    [68.0, 1.0, 84.0],
    [71.0, 44.0, 122.0],
    [59.0, 81.0, 139.0],
    [44.0, 113.0, 142.0],
    [33.0, 144.0, 141.0],
    [39.0, 173.0, 129.0],
    [92.0, 200.0, 99.0],
    [170.0, 220.0, 50.0],
    [253.0, 231.0, 37.0],
];
/// Colour of a cell with no data (NaN).
const NO_DATA: [u8; 3] = [24, 24, 24];
const WHITE: [u8; 3] = [235, 235, 235];
const PANEL_W: usize = 170;
const TITLE_H: usize = 28;

/// Viridis colour of `t` in `[0, 1]` (clamped).
pub fn viridis(t: f32) -> [u8; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } * 8.0;
    let i = (t as usize).min(7);
    let f = t - i as f32;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    [0, 1, 2].map(|k| (a[k] + (b[k] - a[k]) * f).round() as u8)
}

/// How a layer's values map to colours.
#[derive(Clone, Copy, Debug)]
pub enum Scale {
    /// Linear from `lo` to `hi`.
    Linear { lo: f32, hi: f32 },
    /// `log(1 + v)`, 0 to `hi` (for ray counts).
    Log { hi: f32 },
}

impl Scale {
    fn t(&self, v: f32) -> f32 {
        match *self {
            Scale::Linear { lo, hi } => (v - lo) / (hi - lo).max(f32::MIN_POSITIVE),
            Scale::Log { hi } => (v.max(0.0)).ln_1p() / hi.ln_1p().max(f32::MIN_POSITIVE),
        }
    }

    fn value_at(&self, t: f32) -> f32 {
        match *self {
            Scale::Linear { lo, hi } => lo + (hi - lo) * t,
            Scale::Log { hi } => (t * hi.ln_1p()).exp_m1(),
        }
    }

    /// The default scale of `layer` for a plane of values (`height_offset` shifts heights).
    pub fn for_layer(layer: Layer, plane: &[f32], height_offset: f32) -> Scale {
        match layer {
            Layer::Intensity => Scale::Linear { lo: 0.0, hi: 1.0 },
            Layer::Observability => Scale::Log {
                hi: plane.iter().copied().fold(1.0f32, f32::max),
            },
            _ => Scale::Linear {
                lo: -2.5 + height_offset,
                hi: 2.5 + height_offset,
            },
        }
    }
}

/// An RGB canvas.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize, bg: [u8; 3]) -> Self {
        let mut px = Vec::with_capacity(w * h * 3);
        for _ in 0..w * h {
            px.extend_from_slice(&bg);
        }
        Self { w, h, px }
    }

    fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.w && y < self.h {
            let i = (y * self.w + x) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Draws `text` with the 8 x 8 bitmap font, top-left at `(x, y)`.
    fn text(&mut self, x: usize, y: usize, text: &str, c: [u8; 3]) {
        for (n, ch) in text.chars().enumerate() {
            let glyph = font8x8::legacy::BASIC_LEGACY
                .get(ch as usize)
                .copied()
                .unwrap_or([0; 8]);
            for (gy, bits) in glyph.iter().enumerate() {
                for gx in 0..8 {
                    if bits >> gx & 1 == 1 {
                        self.set(x + n * 8 + gx, y + gy, c);
                    }
                }
            }
        }
    }

    fn save_png(&self, path: &Path) -> Result<()> {
        write_atomic(path, |w| {
            use image::ImageEncoder;
            image::codecs::png::PngEncoder::new(w).write_image(
                &self.px,
                self.w as u32,
                self.h as u32,
                image::ExtendedColorType::Rgb8,
            )?;
            Ok(())
        })
    }
}

/// Formats a colour-bar label.
fn label(v: f32) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// Writes one layer plane (`ROWS x COLS`, row-major) as a PNG: the grid as the vehicle sees it
/// from above (driving to the right, its left at the top), a title, and a colour bar with the
/// layer's unit. NaN cells are dark grey.
pub fn write_layer_png(
    path: &Path,
    layer: Layer,
    plane: &[f32],
    scale: Scale,
    title: &str,
) -> Result<()> {
    let mut c = Canvas::new(COLS + PANEL_W, ROWS + TITLE_H, [0, 0, 0]);
    for row in 0..ROWS {
        for col in 0..COLS {
            let v = plane.get(row * COLS + col).copied().unwrap_or(f32::NAN);
            let colour = if v.is_nan() || (matches!(layer, Layer::Observability) && v <= 0.0) {
                NO_DATA
            } else {
                viridis(scale.t(v))
            };
            c.set(col, row + TITLE_H, colour);
        }
    }
    c.text(8, 10, title, WHITE);
    // Colour bar: top is the high end.
    let (bx, by, bh) = (COLS + 16, TITLE_H + 40, ROWS - 110);
    for y in 0..bh {
        let t = 1.0 - y as f32 / (bh - 1) as f32;
        for x in 0..22 {
            c.set(bx + x, by + y, viridis(t));
        }
    }
    for (t, y) in [(1.0, by), (0.5, by + bh / 2), (0.0, by + bh - 8)] {
        c.text(bx + 28, y, &label(scale.value_at(t)), WHITE);
    }
    c.text(bx, TITLE_H + 16, &format!("[{}]", layer.unit()), WHITE);
    for y in 0..10 {
        for x in 0..22 {
            c.set(bx + x, by + bh + 22 + y, NO_DATA);
        }
    }
    c.text(bx + 28, by + bh + 23, "no data", WHITE);
    // Mark the sensor cell.
    for d in 0..5 {
        for (x, y) in [
            (500 + d, 250),
            (500 - d, 250),
            (500, 250 + d),
            (500, 250 - d),
        ] {
            c.set(x, y + TITLE_H, [255, 60, 60]);
        }
    }
    c.save_png(path)
}

/// Writes all five layers of `layers` (`LAYERS_LEN` values) as `dir/{stem}_{layer}.png`;
/// returns the paths written.
pub fn write_layer_pngs(
    dir: &Path,
    stem: &str,
    layers: &gridcore::GridLayers<'_>,
    height_offset: f32,
    subtitle: &str,
) -> Result<Vec<std::path::PathBuf>> {
    let mut out = Vec::new();
    for layer in Layer::ALL {
        let plane = layers.layer(layer);
        let path = dir.join(format!("{stem}_{}.png", layer.name()));
        let title = format!("{} {}", layer.name().replace('_', " "), subtitle);
        write_layer_png(
            &path,
            layer,
            plane,
            Scale::for_layer(layer, plane, height_offset),
            &title,
        )?;
        out.push(path);
    }
    Ok(out)
}
