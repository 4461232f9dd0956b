//! Reports laid out like the paper's tables: the label distribution (Table I) and per-class IoU
//! (Table II), as text, CSV and JSON.

use gridcore::{ConfusionMatrix, CLASSES, CLASS_NAMES};
use serde::Serialize;
use std::fmt::Write;

/// Cells per class (index 12: unlabeled) of a set of ground-truth grids.
pub type ClassHistogram = [u64; CLASSES + 1];

/// Counts the cells of each class in a grid; unlabeled and unknown ids go to index 12.
pub fn histogram(grid: &[u8]) -> ClassHistogram {
    let mut h = [0u64; CLASSES + 1];
    for &c in grid {
        h[usize::from(c).min(CLASSES)] += 1;
    }
    h
}

fn pct(n: u64, total: u64) -> f64 {
    if total == 0 {
        0.0
    } else {
        100.0 * n as f64 / total as f64
    }
}

/// The label distribution in % of cells, sparse and (when given) dense, like Table I.
pub fn label_distribution_table(
    sparse: &ClassHistogram,
    dense: Option<&ClassHistogram>,
    scans: usize,
) -> String {
    let (ts, td) = (
        sparse.iter().sum::<u64>(),
        dense.map_or(0, |d| d.iter().sum()),
    );
    let mut s = format!("Label distribution over {scans} scans (% of grid cells)\n");
    let _ = writeln!(
        s,
        "{:<14} {:>9} {:>9}",
        "class",
        "sparse",
        if dense.is_some() { "dense" } else { "" }
    );
    for k in 0..=CLASSES {
        let name = if k == CLASSES {
            "unlabeled"
        } else {
            CLASS_NAMES[k]
        };
        let d = dense.map_or(String::new(), |d| format!("{:>9.3}", pct(d[k], td)));
        let _ = writeln!(s, "{:<14} {:>9.3} {d}", name, pct(sparse[k], ts));
    }
    s
}

/// One evaluation's results, in the shape of the JSON report.
#[derive(Serialize, Debug)]
pub struct IouReport {
    /// "sparse" or "dense".
    pub eval: String,
    /// Scans evaluated.
    pub scans: usize,
    /// Labelled cells evaluated.
    pub cells: u64,
    /// Mean IoU over the present classes (`null` when none is present).
    pub miou: Option<f64>,
    /// IoU per class name, in class-id order (`null` for an absent class).
    pub iou: serde_json::Map<String, serde_json::Value>,
    /// Classes absent from ground truth and prediction, left out of the mean.
    pub absent: Vec<String>,
    /// `confusion[gt][pred]` cell counts.
    pub confusion: Vec<Vec<u64>>,
    /// Labelled cells predicted as no class, by ground-truth class.
    pub unpredicted: Vec<u64>,
}

impl IouReport {
    /// The report of a confusion matrix.
    pub fn new(m: &ConfusionMatrix, eval: &str, scans: usize) -> Self {
        Self {
            eval: eval.to_string(),
            scans,
            cells: m.total(),
            miou: m.miou(),
            iou: (0..CLASSES)
                .map(|k| (CLASS_NAMES[k].to_string(), serde_json::json!(m.iou(k))))
                .collect(),
            absent: (0..CLASSES)
                .filter(|&k| m.iou(k).is_none())
                .map(|k| CLASS_NAMES[k].to_string())
                .collect(),
            confusion: m.counts.iter().map(|r| r.to_vec()).collect(),
            unpredicted: m.unpredicted.to_vec(),
        }
    }
}

fn cell(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.3}"))
}

/// The per-class IoU table: a Table II style row (classes as columns, then mIoU) and the
/// per-class TP / FP / FN.
pub fn iou_table(m: &ConfusionMatrix, eval: &str, scans: usize) -> String {
    let mut s = format!("{eval} Eval: {scans} scans, {} labelled cells\n", m.total());
    let head: Vec<String> = CLASS_NAMES.iter().map(|n| format!("{n:>13}")).collect();
    let _ = writeln!(s, "{} {:>8}", head.join(""), "mIoU");
    let vals: Vec<String> = (0..CLASSES)
        .map(|k| format!("{:>13}", cell(m.iou(k))))
        .collect();
    let _ = writeln!(s, "{} {:>8}", vals.join(""), cell(m.miou()));
    let _ = writeln!(
        s,
        "\n{:<14} {:>7} {:>12} {:>12} {:>12}",
        "class", "IoU", "TP", "FP", "FN"
    );
    for (k, name) in CLASS_NAMES.iter().enumerate() {
        let (tp, fp, fn_) = m.tp_fp_fn(k);
        let _ = writeln!(
            s,
            "{:<14} {:>7} {tp:>12} {fp:>12} {fn_:>12}",
            name,
            cell(m.iou(k))
        );
    }
    let absent: Vec<&str> = (0..CLASSES)
        .filter(|&k| m.iou(k).is_none())
        .map(|k| CLASS_NAMES[k])
        .collect();
    let present = CLASSES - absent.len();
    let _ = write!(
        s,
        "mIoU {} over the {present} present classes",
        cell(m.miou())
    );
    if !absent.is_empty() {
        let _ = write!(
            s,
            "; absent (TP + FP + FN = 0, left out of the mean): {}",
            absent.join(", ")
        );
    }
    s.push('\n');
    s
}

/// The IoU table as CSV: `class,iou,tp,fp,fn`, then a `mIoU` row (empty fields for absent).
pub fn iou_csv(m: &ConfusionMatrix) -> String {
    let mut s = String::from("class,iou,tp,fp,fn\n");
    for (k, name) in CLASS_NAMES.iter().enumerate() {
        let (tp, fp, fn_) = m.tp_fp_fn(k);
        let _ = writeln!(
            s,
            "{},{},{tp},{fp},{fn_}",
            name,
            m.iou(k).map_or(String::new(), |v| format!("{v:.6}"))
        );
    }
    let _ = writeln!(
        s,
        "mIoU,{},,,",
        m.miou().map_or(String::new(), |v| format!("{v:.6}"))
    );
    s
}

/// The Sparse and the Dense Eval tables of `(matrix, scans)` where present, one after the
/// other (empty when both are absent).
pub fn eval_tables(
    sparse: Option<&(ConfusionMatrix, usize)>,
    dense: Option<&(ConfusionMatrix, usize)>,
) -> String {
    [("Sparse", sparse), ("Dense", dense)]
        .into_iter()
        .filter_map(|(kind, eval)| eval.map(|(m, scans)| iou_table(m, kind, *scans)))
        .collect()
}
