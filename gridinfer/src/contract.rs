//! The model contract, versions 1 and 2: what a semantic grid model's ONNX file must hold, read
//! from the file and checked.
//!
//! Both versions: string metadata `semgrid.contract` (`1` or `2`), `semgrid.backbone`,
//! `semgrid.inputs` (the C layer names in channel order, comma-separated), `semgrid.normalisation`
//! (a JSON list of C objects `{"transform": "identity" | "log1p", "mean": m, "std": s}`: the
//! value fed is `(transform(v) - mean) / std`, NaN becomes 0 after that), `semgrid.classes`
//! (the 12 class names in id order) and `semgrid.training` (JSON).
//!
//! - Version 1: one input `grid` `[N, C, 501, 1001]` f32 (N dynamic), the channels normalised
//!   by the consumer; one output `logits` `[N, 12, 501, 1001]` f32.
//! - Version 2: one input `layers` `[N, 5, 501, 1001]` f32, the five layers as gridcore writes
//!   them (the graph selects and normalises the channels); two outputs, `classes`
//!   `[N, 501, 1001]` u8 (the argmax) and `logits` `[N, 12, 501, 1001]` f32.

use gridcore::{Layer, CLASSES, CLASS_NAMES, COLS, ROWS};

/// How one channel's raw layer values become the values the model is fed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalisation {
    /// `ln(1 + v)` before the standardisation (observability), or `v` as it is.
    pub log1p: bool,
    /// Subtracted after the transform.
    pub mean: f64,
    /// Divided by after subtracting the mean (positive, finite).
    pub std: f64,
}

impl Normalisation {
    /// The value fed for raw layer value `v`, computed in f64 and rounded to f32 once (as the
    /// training package does): NaN (no data) becomes 0.
    #[inline(always)]
    pub fn apply(&self, v: f32) -> f32 {
        let v = f64::from(v);
        let t = if self.log1p { v.ln_1p() } else { v };
        let x = (t - self.mean) / self.std;
        if x.is_nan() {
            0.0
        } else {
            x as f32
        }
    }
}

/// A model's contract, as read from its file and checked.
#[derive(Clone, Debug, PartialEq)]
pub struct Contract {
    /// The contract version, 1 or 2.
    pub version: u32,
    /// The layers fed, in channel order.
    pub inputs: Vec<Layer>,
    /// One per channel.
    pub normalisation: Vec<Normalisation>,
    /// `m3l`, `x41`, `x65` or a custom name.
    pub backbone: String,
    /// The training summary (JSON text), as the file has it.
    pub training: String,
}

/// The metadata key of each contract field.
pub const KEYS: [&str; 6] = [
    "semgrid.contract",
    "semgrid.backbone",
    "semgrid.inputs",
    "semgrid.normalisation",
    "semgrid.classes",
    "semgrid.training",
];

/// One tensor of the graph as the contract sees it: name, element type, shape (-1 for a
/// dynamic dimension).
#[derive(Clone, Debug)]
pub struct Port {
    /// Its name.
    pub name: String,
    /// Whether its elements are f32.
    pub f32: bool,
    /// Whether its elements are u8.
    pub u8: bool,
    /// Its dimensions; -1 where dynamic.
    pub shape: Vec<i64>,
}

/// Checks a model's ports and metadata (`get(key)` gives a metadata value) against contract
/// version 1 or 2, as its `semgrid.contract` says. The error names what is wrong.
pub fn check(
    inputs: &[Port],
    outputs: &[Port],
    get: impl Fn(&str) -> Option<String>,
) -> Result<Contract, String> {
    let value = |key: &str| get(key).ok_or_else(|| format!("metadata key {key} is missing"));
    let version = match value("semgrid.contract")?.trim() {
        "1" => 1,
        "2" => 2,
        other => {
            return Err(format!(
                "semgrid.contract is {other:?}; this build reads contract versions 1 and 2"
            ))
        }
    };
    let names = value("semgrid.inputs")?;
    let layers = names
        .split(',')
        .map(|n| {
            let n = n.trim();
            Layer::ALL
                .iter()
                .copied()
                .find(|l| l.name() == n)
                .ok_or_else(|| format!("semgrid.inputs names {n:?}, which is no layer (layers: intensity, min_detected_height, max_detected_height, observability, min_observed_height)"))
        })
        .collect::<Result<Vec<Layer>, String>>()?;
    let norm_text = value("semgrid.normalisation")?;
    let norm = parse_normalisation(&norm_text)?;
    if norm.len() != layers.len() {
        return Err(format!(
            "semgrid.normalisation has {} entries for the {} channels of semgrid.inputs",
            norm.len(),
            layers.len()
        ));
    }
    let classes = value("semgrid.classes")?;
    let classes: Vec<&str> = classes.split(',').map(str::trim).collect();
    if classes != CLASS_NAMES {
        return Err(format!(
            "semgrid.classes is {classes:?}; the contract needs the 12 classes {CLASS_NAMES:?} in this order"
        ));
    }
    let backbone = value("semgrid.backbone")?;
    let training = value("semgrid.training")?;
    if serde_json::from_str::<serde_json::Value>(&training).is_err() {
        return Err("semgrid.training is not JSON".to_string());
    }

    match version {
        1 => check_ports_v1(inputs, outputs, layers.len())?,
        _ => check_ports_v2(inputs, outputs)?,
    }
    Ok(Contract {
        version,
        inputs: layers,
        normalisation: norm,
        backbone,
        training,
    })
}

fn check_ports_v1(inputs: &[Port], outputs: &[Port], channels: usize) -> Result<(), String> {
    let [input] = inputs else {
        return Err(format!(
            "the model has {} inputs; the contract has one, grid",
            inputs.len()
        ));
    };
    let [output] = outputs else {
        return Err(format!(
            "the model has {} outputs; the contract has one, logits",
            outputs.len()
        ));
    };
    check_port(input, "grid", channels as i64, "input")?;
    check_port(output, "logits", CLASSES as i64, "output")
}

fn check_ports_v2(inputs: &[Port], outputs: &[Port]) -> Result<(), String> {
    let [input] = inputs else {
        return Err(format!(
            "the model has {} inputs; contract version 2 has one, layers",
            inputs.len()
        ));
    };
    check_port(input, "layers", gridcore::LAYER_COUNT as i64, "input")?;
    let find = |name: &str| outputs.iter().find(|p| p.name == name);
    let (Some(classes), Some(logits), 2) = (find("classes"), find("logits"), outputs.len()) else {
        let names: Vec<&str> = outputs.iter().map(|p| p.name.as_str()).collect();
        return Err(format!(
            "the outputs are {names:?}; contract version 2 has two, classes and logits"
        ));
    };
    check_port(logits, "logits", CLASSES as i64, "output")?;
    if !classes.u8 {
        return Err("the output classes is not uint8".to_string());
    }
    let ok = classes.shape.len() == 3
        && (classes.shape[0] == -1 || classes.shape[0] > 0)
        && classes.shape[1..] == [ROWS as i64, COLS as i64];
    if !ok {
        return Err(format!(
            "the output classes has shape {:?}; the contract needs [N, {ROWS}, {COLS}]",
            classes.shape
        ));
    }
    Ok(())
}

fn check_port(p: &Port, name: &str, channels: i64, what: &str) -> Result<(), String> {
    if p.name != name {
        return Err(format!(
            "the {what} is named {:?}; the contract names it {name:?}",
            p.name
        ));
    }
    if !p.f32 {
        return Err(format!("the {what} {name} is not float32"));
    }
    let want = [channels, ROWS as i64, COLS as i64];
    // N may be dynamic (-1) or fixed; the others are fixed.
    let ok = p.shape.len() == 4 && (p.shape[0] == -1 || p.shape[0] > 0) && p.shape[1..] == want;
    if !ok {
        return Err(format!(
            "the {what} {name} has shape {:?}; the contract needs [N, {channels}, {ROWS}, {COLS}]",
            p.shape
        ));
    }
    Ok(())
}

fn parse_normalisation(text: &str) -> Result<Vec<Normalisation>, String> {
    let bad = |why: String| format!("semgrid.normalisation: {why}");
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| bad(format!("not JSON ({e})")))?;
    let list = v
        .as_array()
        .ok_or_else(|| bad("not a JSON list".to_string()))?;
    list.iter()
        .enumerate()
        .map(|(i, o)| {
            let transform = o.get("transform").and_then(|t| t.as_str());
            let log1p = match transform {
                Some("identity") => false,
                Some("log1p") => true,
                other => {
                    return Err(bad(format!(
                        "entry {i}: transform {other:?}, expected \"identity\" or \"log1p\""
                    )))
                }
            };
            let num = |k: &str| {
                o.get(k)
                    .and_then(|x| x.as_f64())
                    .ok_or_else(|| bad(format!("entry {i}: {k} is not a number")))
            };
            let (mean, std) = (num("mean")?, num("std")?);
            if !(mean.is_finite() && std.is_finite() && std > 0.0) {
                return Err(bad(format!(
                    "entry {i}: mean {mean} / std {std} (std must be positive, both finite)"
                )));
            }
            Ok(Normalisation { log1p, mean, std })
        })
        .collect()
}
