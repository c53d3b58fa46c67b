//! Ground truth against prediction for one frame's BEV maps: size checks, the ground truth on the
//! prediction's grid, the error map and the confusion matrix. The one place the viewer and the Rerun export
//! compare maps; draws nothing and reads no files.

use std::borrow::Cow;
use std::fmt;

use humanoidpano::metrics::{ConfusionMatrix, ErrorCell};
use recording::msgs::BevMap;

/// The largest grid compared, in cells (a damaged recording can claim any size).
pub const MAX_CELLS: usize = 4 << 20;

/// Which of the two maps an error is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapRole {
    GroundTruth,
    Prediction,
}

impl fmt::Display for MapRole {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MapRole::GroundTruth => "ground truth",
            MapRole::Prediction => "prediction",
        })
    }
}

/// Why two maps cannot be compared.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{role}: grid {rows}x{cols} is empty or above {MAX_CELLS} cells")]
    BadGrid { role: MapRole, rows: u32, cols: u32 },
    #[error("{role}: {labels} labels for {cells} cells")]
    LabelCount { role: MapRole, labels: usize, cells: usize },
    #[error("{role}: observed mask of {mask} for {cells} cells")]
    MaskCount { role: MapRole, mask: usize, cells: usize },
    #[error(
        "prediction grid {pred_rows}x{pred_cols} of {pred_res_m} m cannot be related to ground truth \
         {gt_rows}x{gt_cols} of {gt_res_m} m"
    )]
    UnrelatedGrids {
        gt_rows: u32,
        gt_cols: u32,
        gt_res_m: f32,
        pred_rows: u32,
        pred_cols: u32,
        pred_res_m: f32,
    },
    /// A label outside the class table (the confusion matrix refuses it).
    #[error(transparent)]
    Labels(#[from] humanoidpano::Error),
}

/// Checks that `map`'s arrays match its grid and that the grid is of a sane size.
pub fn check_map(map: &BevMap, role: MapRole) -> Result<(), CompareError> {
    let cells = map.cell_count();
    if map.rows == 0 || map.cols == 0 || cells > MAX_CELLS {
        return Err(CompareError::BadGrid { role, rows: map.rows, cols: map.cols });
    }
    if map.labels.len() != cells {
        return Err(CompareError::LabelCount { role, labels: map.labels.len(), cells });
    }
    if !map.observed.is_empty() && map.observed.len() != cells {
        return Err(CompareError::MaskCount { role, mask: map.observed.len(), cells });
    }
    Ok(())
}

/// `gt` on the grid of `pred`, after checking both: `gt` itself when the grids agree, else
/// [`BevMap::resampled_onto`] `pred`'s grid (nearest, as `hpano eval` scores a model whose grid differs from
/// the recorded one, e.g. the tiny model's 100 x 100 against a 200 x 200 ground truth).
pub fn gt_on_grid_of<'a>(gt: &'a BevMap, pred: &BevMap) -> Result<Cow<'a, BevMap>, CompareError> {
    check_map(gt, MapRole::GroundTruth)?;
    check_map(pred, MapRole::Prediction)?;
    if (gt.rows, gt.cols, gt.resolution_m) == (pred.rows, pred.cols, pred.resolution_m) {
        return Ok(Cow::Borrowed(gt));
    }
    gt.resampled_onto(pred).map(Cow::Owned).ok_or(CompareError::UnrelatedGrids {
        gt_rows: gt.rows,
        gt_cols: gt.cols,
        gt_res_m: gt.resolution_m,
        pred_rows: pred.rows,
        pred_cols: pred.cols,
        pred_res_m: pred.resolution_m,
    })
}

/// The error map on `pred`'s grid, row-major: unobserved where the (resampled) ground truth saw nothing,
/// else correct or wrong.
pub fn error_map(gt: &BevMap, pred: &BevMap) -> Result<Vec<ErrorCell>, CompareError> {
    let gt = gt_on_grid_of(gt, pred)?;
    Ok((0..gt.cell_count()).map(|k| ErrorCell::of(gt.labels[k], gt.is_observed(k), pred.labels[k])).collect())
}

/// The confusion matrix of one frame over the cells the (resampled) ground truth observed, void counted
/// (as 360BEV). A label outside the 21 classes is an error.
pub fn confusion(gt: &BevMap, pred: &BevMap) -> Result<ConfusionMatrix, CompareError> {
    let gt = gt_on_grid_of(gt, pred)?;
    let observed: Vec<bool> = (0..gt.cell_count()).map(|k| gt.is_observed(k)).collect();
    let mut matrix = ConfusionMatrix::default();
    matrix.add_slices(&gt.labels, &pred.labels, Some(&observed))?;
    Ok(matrix)
}

/// The share of observed cells of an error map that are correct (`None` when none is observed).
pub fn observed_accuracy(error: &[ErrorCell]) -> Option<f64> {
    let observed = error.iter().filter(|&&c| c != ErrorCell::Unobserved).count();
    let correct = error.iter().filter(|&&c| c == ErrorCell::Correct).count();
    (observed > 0).then(|| correct as f64 / observed as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ErrorCell::{Correct, Unobserved, Wrong};

    fn map(rows: u32, cols: u32, labels: Vec<u8>, observed: Vec<u8>) -> BevMap {
        BevMap { rows, cols, resolution_m: 0.5, labels, observed, ..Default::default() }
    }

    #[test]
    fn error_map_and_confusion_on_one_grid() {
        let gt = map(2, 2, vec![1, 2, 3, 4], vec![1, 1, 0, 1]);
        let pred = map(2, 2, vec![1, 5, 3, 4], vec![]);
        assert_eq!(error_map(&gt, &pred).unwrap(), [Correct, Wrong, Unobserved, Correct]);
        let matrix = confusion(&gt, &pred).unwrap();
        assert_eq!(matrix.total(), 3);
        assert_eq!((matrix.count(1, 1), matrix.count(2, 5), matrix.count(4, 4)), (1, 1, 1));
        assert_eq!(observed_accuracy(&error_map(&gt, &pred).unwrap()), Some(2.0 / 3.0));
        assert_eq!(observed_accuracy(&[Unobserved]), None);
        assert!(matches!(gt_on_grid_of(&gt, &gt).unwrap(), Cow::Borrowed(_)));
    }

    #[test]
    fn ground_truth_is_resampled_onto_a_coarser_prediction_grid() {
        // 4x4 cells of 0.5 m: row-major labels 0..16, the last row unobserved. The prediction's 2x2 cells of
        // 1 m have centres (+-0.5, +-0.5), inside fine cells (1, 1), (1, 3), (3, 1), (3, 3).
        let mut observed = vec![1u8; 16];
        observed[12..].fill(0);
        let gt = map(4, 4, (0..16).collect(), observed);
        let pred =
            BevMap { rows: 2, cols: 2, resolution_m: 1.0, labels: vec![5, 7, 13, 0], ..Default::default() };
        let on_pred = gt_on_grid_of(&gt, &pred).unwrap();
        assert_eq!((on_pred.rows, on_pred.cols), (2, 2));
        assert_eq!(on_pred.labels, [5, 7, 13, 15]);
        assert_eq!(on_pred.observed, [1, 1, 0, 0]);
        assert_eq!(error_map(&gt, &pred).unwrap(), [Correct, Correct, Unobserved, Unobserved]);
        assert_eq!(confusion(&gt, &pred).unwrap().total(), 2);
        let unrelated = BevMap { resolution_m: f32::NAN, ..pred };
        assert!(matches!(gt_on_grid_of(&gt, &unrelated), Err(CompareError::UnrelatedGrids { .. })));
    }

    #[test]
    fn malformed_maps_are_named() {
        let gt = map(2, 2, vec![1, 2, 3, 4], vec![]);
        let short = map(2, 2, vec![1, 2, 3], vec![]);
        assert!(matches!(
            error_map(&gt, &short),
            Err(CompareError::LabelCount { role: MapRole::Prediction, labels: 3, cells: 4 })
        ));
        let mask = map(2, 2, vec![0; 4], vec![1; 3]);
        assert!(matches!(
            error_map(&mask, &gt),
            Err(CompareError::MaskCount { role: MapRole::GroundTruth, mask: 3, cells: 4 })
        ));
        let empty = map(0, 0, vec![], vec![]);
        assert!(matches!(check_map(&empty, MapRole::GroundTruth), Err(CompareError::BadGrid { .. })));
        let huge = BevMap { rows: 1 << 16, cols: 1 << 16, ..Default::default() };
        assert!(matches!(check_map(&huge, MapRole::Prediction), Err(CompareError::BadGrid { .. })));
        let bad_class = map(2, 2, vec![0, 0, 0, 99], vec![]);
        assert!(matches!(confusion(&gt, &bad_class), Err(CompareError::Labels(_))));
        // The error map does not need valid class ids: it only compares labels.
        assert_eq!(error_map(&gt, &bad_class).unwrap()[3], Wrong);
    }
}
