//! How far the polar mode's dense layers are from the exact ones, by the measures docs/accuracy.md
//! states tolerances for.

use gridcore::{GridLayers, Layer};

/// Polar-versus-exact error of one scan.
#[derive(Clone, Copy, Debug)]
pub struct PolarError {
    /// `sum |polar - exact| / sum exact` of observability.
    pub observability_l1: f64,
    /// Share of all cells where `observability > 0` agrees.
    pub mask_agreement: f64,
    /// Median |polar - exact| min observed height over cells observed by both \[m\].
    pub min_height_p50: f64,
    /// 99th percentile of the same \[m\].
    pub min_height_p99: f64,
    /// Share of the cells observed by both whose min observed heights are within 2 cm.
    pub min_height_within_2cm: f64,
}

/// Compares polar layers with exact layers of the same scan.
pub fn polar_error(exact: &GridLayers<'_>, polar: &GridLayers<'_>) -> PolarError {
    let (oe, op) = (
        exact.layer(Layer::Observability),
        polar.layer(Layer::Observability),
    );
    let (he, hp) = (
        exact.layer(Layer::MinObservedHeight),
        polar.layer(Layer::MinObservedHeight),
    );
    let mut sum_abs = 0.0f64;
    let mut sum = 0.0f64;
    let mut agree = 0usize;
    let mut dh = Vec::new();
    for i in 0..oe.len() {
        sum_abs += (f64::from(op[i]) - f64::from(oe[i])).abs();
        sum += f64::from(oe[i]);
        agree += usize::from((oe[i] > 0.0) == (op[i] > 0.0));
        if oe[i] > 0.0 && op[i] > 0.0 && he[i].is_finite() && hp[i].is_finite() {
            dh.push((f64::from(hp[i]) - f64::from(he[i])).abs());
        }
    }
    dh.sort_by(f64::total_cmp);
    let pct = |q: f64| {
        dh.get(((dh.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    PolarError {
        observability_l1: if sum > 0.0 { sum_abs / sum } else { 0.0 },
        mask_agreement: agree as f64 / oe.len().max(1) as f64,
        min_height_p50: pct(0.5),
        min_height_p99: pct(0.99),
        min_height_within_2cm: dh.iter().filter(|&&d| d <= 0.02).count() as f64
            / dh.len().max(1) as f64,
    }
}
