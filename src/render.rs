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

    /// Paints a layer plane (`ROWS x COLS`) with its top-left corner at `(x0, TITLE_H)`; no data
    /// (NaN, or no ray for observability) is dark grey.
    fn paint_layer(&mut self, x0: usize, layer: Layer, plane: &[f32], scale: Scale) {
        for row in 0..ROWS {
            for col in 0..COLS {
                let v = plane.get(row * COLS + col).copied().unwrap_or(f32::NAN);
                let colour = if v.is_nan() || (matches!(layer, Layer::Observability) && v <= 0.0) {
                    NO_DATA
                } else {
                    viridis(scale.t(v))
                };
                self.set(x0 + col, row + TITLE_H, colour);
            }
        }
    }

    /// Paints a class grid (`ROWS x COLS` class ids; missing cells unlabeled) with its top-left
    /// corner at `(0, y0)`.
    fn paint_classes(&mut self, y0: usize, classes: &[u8]) {
        for row in 0..ROWS {
            for col in 0..COLS {
                let k = classes
                    .get(row * COLS + col)
                    .copied()
                    .unwrap_or(gridcore::UNLABELED);
                self.set(col, y0 + row, class_colour(k));
            }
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
    c.paint_layer(0, layer, plane, scale);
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

/// Draws the grid conventions diagram (axes, indices, extents, storage order) as a PNG; the
/// docs/definitions.md's picture is made with `cargo run --example conventions`.
pub fn write_conventions_png(path: &Path) -> Result<()> {
    let (w, h) = (980, 560);
    let mut c = Canvas::new(w, h, [250, 250, 250]);
    let ink = [30, 30, 30];
    let grid_c = [120, 160, 200];
    // The grid, scaled 0.75 px per cell: 751 x 376 px at (150, 80).
    let (gx, gy, gw, gh) = (150usize, 80usize, 751usize, 376usize);
    for x in gx..=gx + gw {
        c.set(x, gy, ink);
        c.set(x, gy + gh, ink);
    }
    for y in gy..=gy + gh {
        c.set(gx, y, ink);
        c.set(gx + gw, y, ink);
    }
    // Faint cell lines every 50 cells.
    for k in (50..1001).step_by(50) {
        let x = gx + k * gw / 1001;
        for y in (gy + 1..gy + gh).step_by(3) {
            c.set(x, y, grid_c);
        }
    }
    for k in (50..501).step_by(50) {
        let y = gy + k * gh / 501;
        for x in (gx + 1..gx + gw).step_by(3) {
            c.set(x, y, grid_c);
        }
    }
    // Sensor and axes: x to the right (driving direction), y up (vehicle's left).
    let (sx, sy) = (gx + 500 * gw / 1001, gy + 250 * gh / 501);
    let red = [200, 40, 40];
    for d in 0..90 {
        c.set(sx + d, sy, red);
        c.set(sx + d, sy + 1, red);
        c.set(sx, sy - d, red);
        c.set(sx + 1, sy - d, red);
    }
    for k in 0..7 {
        for j in 0..=k {
            c.set(sx + 96 - k, sy - j, red);
            c.set(sx + 96 - k, sy + j, red);
            c.set(sx - j, sy - 96 + k, red);
            c.set(sx + j, sy - 96 + k, red);
        }
    }
    c.text(sx + 100, sy - 4, "x (forward)", red);
    c.text(sx - 40, sy - 112, "y (left)", red);
    c.text(sx + 8, sy + 8, "sensor: row 250, col 500", red);
    c.text(sx + 8, sy + 20, "(0, 0) m", red);
    // Corners and indices.
    c.text(gx - 4, gy - 30, "row 0, col 0", ink);
    c.text(gx - 4, gy - 18, "x = -50.05 m, y = +25.05 m", ink);
    c.text(gx + gw - 200, gy + gh + 10, "row 500, col 1000", ink);
    c.text(
        gx + gw - 200,
        gy + gh + 22,
        "x -> +50.05 m, y -> -25.05 m",
        ink,
    );
    c.text(
        gx + gw / 2 - 150,
        gy - 30,
        "columns: col = floor((x + 50.05) / 0.1)",
        ink,
    );
    c.text(20, gy + gh / 2 - 30, "rows:", ink);
    c.text(20, gy + gh / 2 - 18, "row =", ink);
    c.text(20, gy + gh / 2 - 6, "floor(", ink);
    c.text(20, gy + gh / 2 + 6, "(25.05-y)", ink);
    c.text(20, gy + gh / 2 + 18, "/ 0.1)", ink);
    c.text(
        20,
        h - 60,
        "501 rows x 1001 columns, 0.1 m cells; the vehicle drives to the right of the image.",
        ink,
    );
    c.text(
        20,
        h - 44,
        "Row-major storage: index = row * 1001 + col; one f32 plane per layer, in layer order.",
        ink,
    );
    c.text(
        20,
        h - 28,
        "Eigen / grid_map (column-major) users: map the same memory as the transpose.",
        ink,
    );
    c.text(
        20,
        20,
        "gridcore grid conventions (KITTI Velodyne frame: x forward, y left, z up)",
        ink,
    );
    c.text(
        gx + gw - 260,
        gy + gh + 38,
        "dotted lines: every 50 cells (5 m)",
        grid_c,
    );
    c.save_png(path)
}

/// Colour of each class (SemanticKITTI's colours, RGB, of the class's main SemanticKITTI class).
pub const CLASS_COLOURS: [[u8; 3]; gridcore::CLASSES] = [
    [100, 150, 245], // vehicle (car)
    [255, 30, 30],   // person
    [100, 230, 245], // two-wheel (bicycle)
    [255, 40, 200],  // rider (bicyclist)
    [255, 0, 255],   // road
    [75, 0, 75],     // sidewalk
    [175, 0, 75],    // other-ground
    [255, 200, 0],   // building
    [255, 120, 50],  // object (fence)
    [0, 175, 0],     // vegetation
    [135, 60, 0],    // trunk
    [150, 240, 80],  // terrain
];
/// Colour of unlabeled cells.
pub const UNLABELED_COLOUR: [u8; 3] = [0, 0, 0];

/// Colour of a class id (unlabeled and unknown ids: black).
pub fn class_colour(c: u8) -> [u8; 3] {
    CLASS_COLOURS
        .get(usize::from(c))
        .copied()
        .unwrap_or(UNLABELED_COLOUR)
}

/// Writes a semantic grid (`ROWS x COLS` class ids) as a PNG with a legend, and, when given,
/// an input layer beside it (same orientation) with its colour bar range in the legend panel.
pub fn write_semantic_png(
    path: &Path,
    classes: &[u8],
    beside: Option<(Layer, &[f32], f32)>,
    title: &str,
) -> Result<()> {
    let extra = if beside.is_some() { COLS + 8 } else { 0 };
    let mut c = Canvas::new(COLS + extra + PANEL_W, ROWS + TITLE_H, [0, 0, 0]);
    c.paint_classes(TITLE_H, classes);
    c.text(8, 10, title, WHITE);
    if let Some((layer, plane, offset)) = beside {
        let scale = Scale::for_layer(layer, plane, offset);
        c.paint_layer(COLS + 8, layer, plane, scale);
        let lo = label(scale.value_at(0.0));
        let hi = label(scale.value_at(1.0));
        c.text(
            COLS + 16,
            10,
            &format!(
                "{} [{}]: {lo} .. {hi}",
                layer.name().replace('_', " "),
                layer.unit()
            ),
            WHITE,
        );
    }
    draw_legend(&mut c, COLS + extra + 10);
    c.save_png(path)
}

/// Draws the class legend (12 classes and unlabeled) with its left edge at `x`.
fn draw_legend(c: &mut Canvas, x: usize) {
    for (k, name) in gridcore::CLASS_NAMES.iter().enumerate() {
        let y = TITLE_H + 20 + k * 22;
        for dy in 0..12 {
            for dx in 0..18 {
                c.set(x + dx, y + dy, CLASS_COLOURS[k]);
            }
        }
        c.text(x + 24, y + 2, name, WHITE);
    }
    let y = TITLE_H + 20 + gridcore::CLASSES * 22;
    for dy in 0..12 {
        for dx in 0..18 {
            let edge = dy == 0 || dy == 11 || dx == 0 || dx == 17;
            c.set(
                x + dx,
                y + dy,
                if edge {
                    [120, 120, 120]
                } else {
                    UNLABELED_COLOUR
                },
            );
        }
    }
    c.text(x + 24, y + 2, "unlabeled", WHITE);
}

/// Writes class grids (`ROWS x COLS` class ids each) one above the other, each under its
/// caption, with one legend: e.g. a prediction above the sparse and dense ground truth.
pub fn write_semantic_panels(path: &Path, panels: &[(&str, &[u8])], title: &str) -> Result<()> {
    let panel_h = ROWS + TITLE_H;
    let mut c = Canvas::new(COLS + PANEL_W, TITLE_H + panels.len() * panel_h, [0, 0, 0]);
    c.text(8, 10, title, WHITE);
    for (p, (caption, classes)) in panels.iter().enumerate() {
        let y0 = TITLE_H + p * panel_h;
        c.text(8, y0 + 10, caption, WHITE);
        c.paint_classes(y0 + TITLE_H, classes);
    }
    draw_legend(&mut c, COLS + 10);
    c.save_png(path)
}

/// Writes a confusion matrix (rows: ground truth, columns: prediction) as a PNG heat map,
/// each row normalised by its ground-truth total, with class names and per-row percentages.
pub fn write_confusion_png(path: &Path, m: &gridcore::ConfusionMatrix, title: &str) -> Result<()> {
    let n = gridcore::CLASSES;
    let (cell, left, top) = (44usize, 120usize, 60usize);
    let (w, h) = (left + n * cell + 20, top + n * cell + 110);
    let mut c = Canvas::new(w, h, [250, 250, 250]);
    let ink = [20, 20, 20];
    c.text(8, 10, title, ink);
    c.text(left, top - 34, "prediction ->", ink);
    for g in 0..n {
        let row_total: u64 = m.counts[g].iter().sum::<u64>() + m.unpredicted[g];
        c.text(
            8,
            top + g * cell + cell / 2 - 4,
            gridcore::CLASS_NAMES[g],
            ink,
        );
        for p in 0..n {
            let f = if row_total > 0 {
                m.counts[g][p] as f32 / row_total as f32
            } else {
                0.0
            };
            let colour = if row_total > 0 {
                viridis(f)
            } else {
                [200, 200, 200]
            };
            for dy in 1..cell {
                for dx in 1..cell {
                    c.set(left + p * cell + dx, top + g * cell + dy, colour);
                }
            }
            if row_total > 0 && f >= 0.005 {
                let txt = format!("{:.0}", f * 100.0);
                let fg = if f > 0.6 { ink } else { WHITE };
                c.text(
                    left + p * cell + cell / 2 - 4 * txt.len(),
                    top + g * cell + cell / 2 - 4,
                    &txt,
                    fg,
                );
            }
        }
    }
    // Column labels: the first five letters of each class, under the matrix.
    for p in 0..n {
        let name: String = gridcore::CLASS_NAMES[p].chars().take(5).collect();
        c.text(left + p * cell + 2, top + n * cell + 8, &name, ink);
    }
    c.text(
        8,
        top + n * cell + 40,
        "rows: ground truth; cells: % of the row's labelled cells",
        ink,
    );
    c.text(
        8,
        top + n * cell + 56,
        "grey row: class absent from the ground truth",
        ink,
    );
    c.save_png(path)
}
