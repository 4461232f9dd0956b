//! The confusion matrix over the 12 classes and its IoU arithmetic.

use crate::geometry::CELLS;
use crate::labels::{CLASSES, UNLABELED};
use crate::layers::{GridLayers, Layer};
use crate::Error;

/// Cell counts `counts[ground truth][prediction]`, summed over any number of grids. Cells whose
/// ground truth is unlabeled are skipped; a labelled cell predicted as anything outside `0..12`
/// counts in `unpredicted[ground truth]` (a false negative of that class, no class's false
/// positive).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConfusionMatrix {
    /// `counts[gt][pred]`.
    pub counts: [[u64; CLASSES]; CLASSES],
    /// Labelled cells predicted as no class, by ground-truth class.
    pub unpredicted: [u64; CLASSES],
}

impl Default for ConfusionMatrix {
    fn default() -> Self {
        Self {
            counts: [[0; CLASSES]; CLASSES],
            unpredicted: [0; CLASSES],
        }
    }
}

impl ConfusionMatrix {
    /// An empty matrix.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one grid pair (`CELLS` values each).
    pub fn add(&mut self, gt: &[u8], pred: &[u8]) -> Result<(), Error> {
        self.add_where(gt, pred, |_| true)
    }

    /// Adds one grid pair, skipping the cells the scan did not observe: observability 0 and no
    /// detection (Dense Eval). `gt` and `pred` must hold `CELLS` values each, as the layers do
    /// ([`Error::LengthMismatch`] otherwise).
    pub fn add_observed(
        &mut self,
        gt: &[u8],
        pred: &[u8],
        layers: &GridLayers<'_>,
    ) -> Result<(), Error> {
        let obs = layers.layer(Layer::Observability);
        let det = layers.layer(Layer::MinDetectedHeight);
        if obs.len() != CELLS || det.len() != CELLS {
            return Err(Error::BufferTooShort);
        }
        // The cells are indexed into the layers: a longer grid would read past them.
        if gt.len() != CELLS {
            return Err(Error::LengthMismatch);
        }
        self.add_where(gt, pred, |i| obs[i] > 0.0 || !det[i].is_nan())
    }

    fn add_where(
        &mut self,
        gt: &[u8],
        pred: &[u8],
        keep: impl Fn(usize) -> bool,
    ) -> Result<(), Error> {
        if gt.len() != pred.len() {
            return Err(Error::LengthMismatch);
        }
        for (i, (&g, &p)) in gt.iter().zip(pred).enumerate() {
            if g == UNLABELED || usize::from(g) >= CLASSES || !keep(i) {
                continue;
            }
            let g = usize::from(g);
            let c = match self.counts[g].get_mut(usize::from(p)) {
                Some(c) => c,
                None => &mut self.unpredicted[g],
            };
            *c = c.saturating_add(1);
        }
        Ok(())
    }

    /// Adds another matrix (counts saturate at `u64::MAX`: the fields are public, so any values
    /// may arrive here).
    pub fn merge(&mut self, other: &ConfusionMatrix) {
        for g in 0..CLASSES {
            for p in 0..CLASSES {
                self.counts[g][p] = self.counts[g][p].saturating_add(other.counts[g][p]);
            }
            self.unpredicted[g] = self.unpredicted[g].saturating_add(other.unpredicted[g]);
        }
    }

    /// `(TP, FP, FN)` of class `k`.
    pub fn tp_fp_fn(&self, k: usize) -> (u64, u64, u64) {
        if k >= CLASSES {
            return (0, 0, 0);
        }
        let tp = self.counts[k][k];
        let fp = sum((0..CLASSES).filter(|&g| g != k).map(|g| self.counts[g][k]));
        let fn_ = sum((0..CLASSES).filter(|&p| p != k).map(|p| self.counts[k][p]))
            .saturating_add(self.unpredicted[k]);
        (tp, fp, fn_)
    }

    /// `IoU_k = TP / (TP + FP + FN)`, or `None` when the class is absent (`TP + FP + FN = 0`).
    pub fn iou(&self, k: usize) -> Option<f64> {
        let (tp, fp, fn_) = self.tp_fp_fn(k);
        let d = tp.saturating_add(fp).saturating_add(fn_);
        (d > 0).then(|| tp as f64 / d as f64)
    }

    /// Mean IoU over the classes present; `None` when none is.
    pub fn miou(&self) -> Option<f64> {
        let (sum, n) = (0..CLASSES)
            .filter_map(|k| self.iou(k))
            .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
        (n > 0).then(|| sum / n as f64)
    }

    /// Labelled cells counted.
    pub fn total(&self) -> u64 {
        sum(self
            .counts
            .iter()
            .flatten()
            .chain(&self.unpredicted)
            .copied())
    }
}

/// A saturating sum: the counts are public fields and may hold anything.
fn sum(values: impl Iterator<Item = u64>) -> u64 {
    values.fold(0, u64::saturating_add)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_matrix() {
        // gt:   0 0 0 4 4 255 7
        // pred: 0 4 0 4 200 4  7
        let gt = [0u8, 0, 0, 4, 4, UNLABELED, 7];
        let pred = [0u8, 4, 0, 4, 200, 4, 7];
        let mut m = ConfusionMatrix::new();
        m.add(&gt, &pred).unwrap();
        assert_eq!(m.counts[0][0], 2);
        assert_eq!(m.counts[0][4], 1);
        assert_eq!(m.counts[4][4], 1);
        assert_eq!(m.unpredicted[4], 1);
        assert_eq!(m.total(), 6);
        // vehicle: TP 2, FP 0, FN 1 -> 2/3; road: TP 1, FP 1, FN 1 -> 1/3; building 1.
        assert_eq!(m.iou(0), Some(2.0 / 3.0));
        assert_eq!(m.iou(4), Some(1.0 / 3.0));
        assert_eq!(m.iou(7), Some(1.0));
        assert_eq!(m.iou(1), None);
        assert_eq!(m.miou(), Some((2.0 / 3.0 + 1.0 / 3.0 + 1.0) / 3.0));
        assert_eq!(m.add(&gt, &pred[..3]), Err(Error::LengthMismatch));
    }

    #[test]
    fn observed_grids_of_any_other_length_are_an_error_not_a_panic() {
        // Regression: a ground truth longer than the layers indexed past them and panicked.
        // Nothing observed: no detection (NaN), observability 0.
        let mut planes = std::vec![f32::NAN; crate::layers::LAYERS_LEN];
        let obs = Layer::Observability as usize * CELLS;
        planes[obs..obs + CELLS].fill(0.0);
        let layers = GridLayers::new(&planes).unwrap();
        let mut m = ConfusionMatrix::new();
        for n in [0, 1, CELLS - 1, CELLS + 1, 2 * CELLS] {
            let g = std::vec![0u8; n];
            assert_eq!(
                m.add_observed(&g, &g, &layers),
                Err(Error::LengthMismatch),
                "{n}"
            );
        }
        let g = std::vec![0u8; CELLS];
        assert_eq!(m.add_observed(&g, &g, &layers), Ok(()));
        assert_eq!(m.total(), 0, "nothing observed, nothing counted");
    }
}
