//! BEV segmentation metrics as 360BEV computes them: one accumulated confusion matrix, Acc, per-class IoU /
//! recall / precision with NaN for empty classes, and NaN-means. No I/O, no reporting format.

use serde::{Deserialize, Serialize};

use crate::bev::BevLabels;
use crate::classes::{NUM_CLASSES, VOID};
use crate::error::{Error, Result};
use crate::image::check_len;

/// How the scores are read off the matrix.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MetricOptions {
    /// `--exclude-void`, as 360BEV's `ignore_index` (pytorch-semseg's `runningScore` deletes that row and
    /// column of the matrix): cells whose ground truth is void and cells predicted void are both left out,
    /// and void leaves the per-class lists (NaN) and the means.
    pub exclude_void: bool,
}

/// Scores of one evaluation. Per-class vectors are indexed by class id; NaN where undefined.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// trace / total (NaN for an empty matrix).
    pub acc: f64,
    pub m_iou: f64,
    pub m_recall: f64,
    pub m_precision: f64,
    pub iou: Vec<f64>,
    pub recall: Vec<f64>,
    pub precision: Vec<f64>,
}

/// One cell of a BEV error map: prediction against ground truth on the prediction's grid. The values are
/// the error layer's class ids in the Rerun export.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum ErrorCell {
    /// The ground truth did not observe the cell.
    Unobserved = 0,
    /// Observed, and the prediction agrees.
    Correct = 1,
    /// Observed, and the prediction differs.
    Wrong = 2,
}

impl ErrorCell {
    /// Every kind, in id order.
    pub const ALL: [ErrorCell; 3] = [ErrorCell::Unobserved, ErrorCell::Correct, ErrorCell::Wrong];

    /// The cell of ground truth `gt` (observed or not) against prediction `pred`.
    pub fn of(gt: u8, observed: bool, pred: u8) -> Self {
        if !observed {
            ErrorCell::Unobserved
        } else if gt == pred {
            ErrorCell::Correct
        } else {
            ErrorCell::Wrong
        }
    }

    /// Display name.
    pub fn name(self) -> &'static str {
        match self {
            ErrorCell::Unobserved => "unobserved",
            ErrorCell::Correct => "correct",
            ErrorCell::Wrong => "wrong",
        }
    }
}

/// Confusion matrix accumulated over all cells of all frames: `count(gt, pred)`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConfusionMatrix {
    num_classes: usize,
    /// Row-major, row = ground truth, column = prediction.
    counts: Vec<u64>,
}

impl Default for ConfusionMatrix {
    fn default() -> Self {
        Self { num_classes: NUM_CLASSES, counts: vec![0; NUM_CLASSES * NUM_CLASSES] }
    }
}

impl ConfusionMatrix {
    /// A zero matrix for `num_classes` classes (1..=256, since labels are `u8`).
    pub fn new(num_classes: usize) -> Result<Self> {
        if !(1..=256).contains(&num_classes) {
            return Err(Error::InvalidParameter {
                name: "num_classes",
                value: num_classes as f64,
                reason: "must be in 1..=256",
            });
        }
        Ok(Self { num_classes, counts: vec![0; num_classes * num_classes] })
    }

    pub fn num_classes(&self) -> usize {
        self.num_classes
    }

    fn check(&self, class: u8) -> Result<()> {
        if (class as usize) < self.num_classes {
            Ok(())
        } else {
            Err(Error::ClassOutOfRange { class, num_classes: self.num_classes })
        }
    }

    /// Adds one cell.
    pub fn add(&mut self, gt: u8, pred: u8) -> Result<()> {
        self.check(gt)?;
        self.check(pred)?;
        self.counts[gt as usize * self.num_classes + pred as usize] += 1;
        Ok(())
    }

    /// Adds every cell where `observed` is true (all cells when `None`). Validates everything first, so an
    /// error leaves the matrix unchanged.
    pub fn add_slices(&mut self, gt: &[u8], pred: &[u8], observed: Option<&[bool]>) -> Result<()> {
        check_len("prediction", gt.len(), pred.len())?;
        if let Some(mask) = observed {
            check_len("observed mask", gt.len(), mask.len())?;
        }
        let used = |k: usize| observed.is_none_or(|m| m.get(k).copied().unwrap_or(false));
        for (k, (&g, &p)) in gt.iter().zip(pred).enumerate() {
            if used(k) {
                self.check(g)?;
                self.check(p)?;
            }
        }
        let n = self.num_classes;
        for (k, (&g, &p)) in gt.iter().zip(pred).enumerate() {
            if used(k) {
                self.counts[g as usize * n + p as usize] += 1;
            }
        }
        Ok(())
    }

    /// Adds the observed cells of a ground-truth BEV map against a prediction on the same grid.
    pub fn add_bev(&mut self, gt: &BevLabels, pred: &[u8]) -> Result<()> {
        self.add_slices(&gt.labels, pred, Some(&gt.observed))
    }

    /// Adds another matrix (e.g. from another thread).
    pub fn merge(&mut self, other: &ConfusionMatrix) -> Result<()> {
        check_len("confusion matrix classes", self.num_classes, other.num_classes)?;
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
        Ok(())
    }

    /// Cells with ground truth `gt` predicted as `pred` (0 outside the table).
    pub fn count(&self, gt: u8, pred: u8) -> u64 {
        if (gt as usize) < self.num_classes && (pred as usize) < self.num_classes {
            self.counts[gt as usize * self.num_classes + pred as usize]
        } else {
            0
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The raw counts, row-major (row = ground truth).
    pub fn counts(&self) -> &[u64] {
        &self.counts
    }

    /// Acc, per-class IoU / recall / precision and their NaN-means.
    pub fn metrics(&self, options: MetricOptions) -> Metrics {
        let n = self.num_classes;
        // The void row and column both leave the matrix under `exclude_void`.
        let skip = |k: usize| options.exclude_void && k == VOID as usize;
        let mut trace = 0u64;
        let mut total = 0u64;
        let mut row_sum = vec![0u64; n];
        let mut col_sum = vec![0u64; n];
        for g in (0..n).filter(|&g| !skip(g)) {
            for p in (0..n).filter(|&p| !skip(p)) {
                let c = self.counts[g * n + p];
                row_sum[g] += c;
                col_sum[p] += c;
                total += c;
                if g == p {
                    trace += c;
                }
            }
        }
        let ratio = |num: u64, den: u64| if den == 0 { f64::NAN } else { num as f64 / den as f64 };
        let mut iou = vec![f64::NAN; n];
        let mut recall = vec![f64::NAN; n];
        let mut precision = vec![f64::NAN; n];
        for k in (0..n).filter(|&k| !skip(k)) {
            let tp = self.counts[k * n + k];
            let fn_ = row_sum[k] - tp;
            let fp = col_sum[k] - tp;
            iou[k] = ratio(tp, tp + fp + fn_);
            recall[k] = ratio(tp, tp + fn_);
            precision[k] = ratio(tp, tp + fp);
        }
        Metrics {
            acc: ratio(trace, total),
            m_iou: nan_mean(&iou),
            m_recall: nan_mean(&recall),
            m_precision: nan_mean(&precision),
            iou,
            recall,
            precision,
        }
    }
}

/// Mean of the non-NaN values (numpy's `nanmean`); NaN when there are none.
pub fn nan_mean(values: &[f64]) -> f64 {
    let (sum, count) = values.iter().filter(|x| !x.is_nan()).fold((0.0, 0usize), |(s, c), &x| (s + x, c + 1));
    if count == 0 { f64::NAN } else { sum / count as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn hand_computed_three_class_matrix() {
        // gt\pred   0  1  2
        //   0       3  1  0
        //   1       2  4  0
        //   2       0  0  0     (class 2 never appears in gt; predicted 0 times)
        let mut cm = ConfusionMatrix::new(3).unwrap();
        let gt = [0, 0, 0, 0, 1, 1, 1, 1, 1, 1];
        let pred = [0, 0, 0, 1, 0, 0, 1, 1, 1, 1];
        cm.add_slices(&gt, &pred, None).unwrap();
        assert_eq!(cm.count(0, 1), 1);
        assert_eq!(cm.count(1, 0), 2);
        let m = cm.metrics(MetricOptions::default());
        assert!(close(m.acc, 7.0 / 10.0));
        // IoU_0 = 3 / (3 + 2 + 1), IoU_1 = 4 / (4 + 1 + 2), IoU_2 = 0/0 = NaN.
        assert!(close(m.iou[0], 0.5) && close(m.iou[1], 4.0 / 7.0) && m.iou[2].is_nan());
        assert!(close(m.recall[0], 0.75) && close(m.recall[1], 4.0 / 6.0) && m.recall[2].is_nan());
        assert!(close(m.precision[0], 0.6) && close(m.precision[1], 0.8) && m.precision[2].is_nan());
        assert!(close(m.m_iou, (0.5 + 4.0 / 7.0) / 2.0));
        assert!(close(m.m_recall, (0.75 + 4.0 / 6.0) / 2.0));
        assert!(close(m.m_precision, 0.7));
    }

    #[test]
    fn class_predicted_but_never_true_has_zero_iou_not_nan() {
        let mut cm = ConfusionMatrix::new(3).unwrap();
        cm.add(1, 2).unwrap();
        cm.add(1, 1).unwrap();
        let m = cm.metrics(MetricOptions::default());
        // Class 2: TP 0, FP 1, FN 0 -> IoU 0, recall NaN, precision 0. Class 0 never seen: all NaN.
        assert!(close(m.iou[2], 0.0) && m.recall[2].is_nan() && close(m.precision[2], 0.0));
        assert!(m.iou[0].is_nan() && m.recall[0].is_nan() && m.precision[0].is_nan());
        assert!(close(m.m_iou, 0.25));
        assert!(close(m.acc, 0.5));
    }

    #[test]
    fn exclude_void_drops_the_void_row_and_column_as_ignore_index_does() {
        let mut cm = ConfusionMatrix::new(3).unwrap();
        // gt void predicted 1 and gt 1 predicted void (both ignored with exclude_void), gt 1 predicted 2,
        // and hits of 1 and 2.
        for (g, p) in [(0, 1), (1, 0), (1, 2), (1, 1), (2, 2)] {
            cm.add(g, p).unwrap();
        }
        let with = cm.metrics(MetricOptions::default());
        assert!(close(with.acc, 0.4));
        assert!(close(with.iou[0], 0.0) && close(with.iou[1], 0.25) && close(with.iou[2], 0.5));
        // pytorch-semseg's np.delete of row 0 and column 0 leaves [[1, 1], [0, 1]].
        let without = cm.metrics(MetricOptions { exclude_void: true });
        assert!(close(without.acc, 2.0 / 3.0));
        assert!(without.iou[0].is_nan() && without.recall[0].is_nan() && without.precision[0].is_nan());
        assert!(
            close(without.iou[1], 0.5) && close(without.recall[1], 0.5) && close(without.precision[1], 1.0)
        );
        assert!(
            close(without.iou[2], 0.5) && close(without.recall[2], 1.0) && close(without.precision[2], 0.5)
        );
        assert!(close(without.m_iou, 0.5));
    }

    #[test]
    fn bad_input_is_a_typed_error_and_leaves_the_matrix_alone() {
        let mut cm = ConfusionMatrix::default();
        assert_eq!(cm.add(21, 0), Err(Error::ClassOutOfRange { class: 21, num_classes: 21 }));
        assert!(cm.add_slices(&[1, 2], &[1], None).is_err());
        assert!(cm.add_slices(&[1, 2], &[1, 99], None).is_err());
        assert_eq!(cm.total(), 0);
        // Unobserved cells are not validated or counted.
        cm.add_slices(&[1, 2], &[1, 99], Some(&[true, false])).unwrap();
        assert_eq!(cm.total(), 1);
        assert!(ConfusionMatrix::new(0).is_err());
        assert!(cm.metrics(MetricOptions::default()).iou[5].is_nan());
        assert!(ConfusionMatrix::new(2).unwrap().metrics(MetricOptions::default()).acc.is_nan());
        assert!(nan_mean(&[f64::NAN]).is_nan());
        let mut other = ConfusionMatrix::default();
        other.merge(&cm).unwrap();
        assert_eq!(other, cm);
    }
}
