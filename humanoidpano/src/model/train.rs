//! Training math: the masked (soft-target) cross-entropy over observed cells and an AdamW trainer over the
//! model's parameters (batch-norm statistics excluded). No data loading, no augmentation, no files.

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer as _, ParamsAdamW, VarMap};

use super::seeded::seeded_var_builder;
use super::view_transform::QuerySet;
use super::{HumanoidPano, ModelConfig};

/// One training example on the model grid.
#[derive(Clone, Debug)]
pub struct Example {
    /// `[C_in, H, W]`.
    pub image: Tensor,
    pub queries: QuerySet,
    /// `[L, R, C]` target distribution per cell (one-hot, or mixed under AUG).
    pub target: Tensor,
    /// `[R, C]`, 1 where the loss counts (observed and labelled).
    pub mask: Tensor,
}

/// Soft targets `[L, R*C]` (as `[L, R, C]`) and mask from per-cell labels (None = not counted).
pub fn one_hot_targets(
    labels: &[Option<u8>],
    n_classes: usize,
    rows: usize,
    cols: usize,
    device: &Device,
) -> candle_core::Result<(Tensor, Tensor)> {
    if labels.len() != rows * cols {
        candle_core::bail!("targets: {} labels for a {rows}x{cols} grid", labels.len());
    }
    let n = rows * cols;
    let mut probs = vec![0f32; n_classes * n];
    let mut mask = vec![0f32; n];
    for (i, l) in labels.iter().enumerate() {
        if let Some(l) = *l
            && (l as usize) < n_classes
        {
            probs[l as usize * n + i] = 1.0;
            mask[i] = 1.0;
        }
    }
    Ok((
        Tensor::from_vec(probs, (n_classes, rows, cols), device)?,
        Tensor::from_vec(mask, (rows, cols), device)?,
    ))
}

/// Mean over masked cells of `-sum_L target * log_softmax(logits)`.
/// `logits, target [B, L, R, C]`, `mask [B, R, C]`; 0 when nothing is masked in.
pub fn masked_cross_entropy(logits: &Tensor, target: &Tensor, mask: &Tensor) -> candle_core::Result<Tensor> {
    let logp = candle_nn::ops::log_softmax(logits, 1)?;
    let per_cell = (target * logp)?.sum(1)?.neg()?; // [B, R, C]
    let total = (per_cell * mask)?.sum_all()?;
    let count = mask.sum_all()?.to_scalar::<f32>()?;
    total / (count.max(1.0) as f64)
}

/// Class-weighted [`masked_cross_entropy`], as PyTorch's `cross_entropy(weight=w)` with soft targets:
/// `sum_cells mask * sum_L w_L t_L (-log p_L) / sum_cells mask * sum_L w_L t_L`. With every weight 1 it is
/// the unweighted loss. `class_weights` has one entry per class (the logits' dimension 1).
pub fn weighted_masked_cross_entropy(
    logits: &Tensor,
    target: &Tensor,
    mask: &Tensor,
    class_weights: &[f32],
) -> candle_core::Result<Tensor> {
    let n_classes = logits.dim(1)?;
    if class_weights.len() != n_classes {
        candle_core::bail!("class weights: {} for {n_classes} classes", class_weights.len());
    }
    let w = Tensor::from_slice(class_weights, (1, n_classes, 1, 1), logits.device())?;
    let weighted = target.broadcast_mul(&w)?; // [B, L, R, C]
    let logp = candle_nn::ops::log_softmax(logits, 1)?;
    let per_cell = (&weighted * logp)?.sum(1)?.neg()?; // [B, R, C]
    let total = (per_cell * mask)?.sum_all()?;
    let norm = (weighted.sum(1)? * mask)?.sum_all()?.to_scalar::<f32>()?;
    total / (norm.max(1e-6) as f64)
}

/// Per-class weights for an imbalanced label histogram (`counts[L]` = labelled cells of class L):
/// `(median / count_L)^power` with the median over the classes that occur, clipped to
/// `[1 / max_weight, max_weight]`; classes that never occur get 1 (they have no targets). `power` 0 gives
/// all ones, 1 is SegNet's median-frequency balancing, 0.5 a milder version.
pub fn balanced_class_weights(counts: &[u64], power: f64, max_weight: f32) -> Vec<f32> {
    let mut present: Vec<u64> = counts.iter().copied().filter(|&c| c > 0).collect();
    if present.is_empty() {
        return vec![1.0; counts.len()];
    }
    present.sort_unstable();
    let median = present[present.len() / 2] as f64;
    let max = max_weight.max(1.0) as f64;
    counts
        .iter()
        .map(|&c| if c == 0 { 1.0 } else { (median / c as f64).powf(power).clamp(1.0 / max, max) as f32 })
        .collect()
}

/// Mean loss of `model` on `examples` (train mode affects dropout and batch norm), class-weighted when
/// `class_weights` is given.
pub fn batch_loss(
    model: &HumanoidPano,
    examples: &[Example],
    train: bool,
    class_weights: Option<&[f32]>,
) -> candle_core::Result<Tensor> {
    let images = Tensor::stack(&examples.iter().map(|e| e.image.clone()).collect::<Vec<_>>(), 0)?;
    let queries: Vec<QuerySet> = examples.iter().map(|e| e.queries.clone()).collect();
    let out = model.forward(&images, &queries, train)?;
    let target = Tensor::stack(&examples.iter().map(|e| e.target.clone()).collect::<Vec<_>>(), 0)?;
    let mask = Tensor::stack(&examples.iter().map(|e| e.mask.clone()).collect::<Vec<_>>(), 0)?;
    match class_weights {
        Some(w) => weighted_masked_cross_entropy(&out.logits, &target, &mask, w),
        None => masked_cross_entropy(&out.logits, &target, &mask),
    }
}

/// AdamW hyper-parameters (360BEV: lr 6e-5, weight decay 0.01, eps 1e-8; the tiny model uses a larger lr)
/// and the seed of the initial weights and of the dropout masks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainerParams {
    pub lr: f64,
    pub weight_decay: f64,
    pub eps: f64,
    pub seed: u64,
}

impl Default for TrainerParams {
    fn default() -> Self {
        Self { lr: 2e-3, weight_decay: 0.01, eps: 1e-8, seed: 0 }
    }
}

/// A model built on a fresh [`VarMap`] with its optimizer.
pub struct Trainer {
    pub varmap: VarMap,
    pub model: HumanoidPano,
    optimizer: AdamW,
    pub step: u64,
    /// Per-class loss weights (None: plain cross-entropy).
    pub class_weights: Option<Vec<f32>>,
    seed: u64,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer").field("model", &self.model.config().name).field("step", &self.step).finish()
    }
}

impl Trainer {
    /// A freshly initialised model, its initial weights drawn from `params.seed` by our own generator
    /// (candle's CPU generator cannot be seeded): the same seed and config give the same weights.
    pub fn new(cfg: &ModelConfig, params: TrainerParams) -> candle_core::Result<Self> {
        let device = Device::Cpu;
        let varmap = VarMap::new();
        let vb = seeded_var_builder(&varmap, params.seed, DType::F32, &device);
        let model = HumanoidPano::new(cfg, vb)?;
        let optimizer = AdamW::new(
            trainable_vars(&varmap),
            ParamsAdamW {
                lr: params.lr,
                weight_decay: params.weight_decay,
                eps: params.eps,
                ..Default::default()
            },
        )?;
        Ok(Self { varmap, model, optimizer, step: 0, class_weights: None, seed: params.seed })
    }

    pub fn set_learning_rate(&mut self, lr: f64) {
        self.optimizer.set_learning_rate(lr);
    }

    /// One AdamW step on `examples`; returns the loss before the step. The step's dropout masks are drawn
    /// from the seed and the step number, so a run resumed at step N draws what the whole run drew there.
    pub fn train_step(&mut self, examples: &[Example]) -> candle_core::Result<f32> {
        let step_seed = self.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ self.step;
        self.model.encoder.dropout_rng.reseed(step_seed);
        let loss = batch_loss(&self.model, examples, true, self.class_weights.as_deref())?;
        self.optimizer.backward_step(&loss)?;
        self.step += 1;
        loss.to_scalar::<f32>()
    }
}

/// Every variable except batch-norm running statistics (they are updated by the forward pass, not by AdamW).
pub fn trainable_vars(varmap: &VarMap) -> Vec<candle_core::Var> {
    let data = varmap.data().lock().expect("varmap lock");
    let mut named: Vec<_> =
        data.iter().filter(|(k, _)| !(k.ends_with("running_mean") || k.ends_with("running_var"))).collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    named.into_iter().map(|(_, v)| v.clone()).collect()
}

/// Per batch element: class ids (row-major cells) and the max softmax probability per cell.
pub type Predictions = (Vec<Vec<u8>>, Vec<Vec<f32>>);

/// The logit adjustment that divides class weights back out of a class-weighted model's softmax, to the
/// power `tau` (post-hoc logit adjustment, Menon et al., "Long-tail learning via logit adjustment", 2021):
/// `-tau ln w_L` per class. Weighted cross-entropy fits softmax probabilities proportional to `w_L p(L | x)`;
/// `tau` 1 gives back the prior of the training labels (the accuracy-optimal choice), 0 leaves the
/// balanced prediction, values between trade accuracy on frequent classes against recall of rare ones.
/// Non-positive or non-finite weights count as 1.
pub fn logit_adjustment(class_weights: &[f32], tau: f32) -> Vec<f32> {
    class_weights.iter().map(|&w| if w.is_finite() && w > 0.0 { -tau * w.ln() } else { 0.0 }).collect()
}

/// `logits [B, L, R, C]` plus a per-class `adjustment [L]` (see [`logit_adjustment`]).
pub fn adjust_logits(logits: &Tensor, adjustment: &[f32]) -> candle_core::Result<Tensor> {
    let l = logits.dim(1)?;
    if adjustment.len() != l {
        candle_core::bail!("logit adjustment: {} values for {l} classes", adjustment.len());
    }
    logits.broadcast_add(&Tensor::from_slice(adjustment, (1, l, 1, 1), logits.device())?)
}

/// [`predict`] of the logits with an optional [`logit_adjustment`] added first.
pub fn predict_adjusted(logits: &Tensor, adjustment: Option<&[f32]>) -> candle_core::Result<Predictions> {
    match adjustment {
        Some(a) => predict(&adjust_logits(logits, a)?),
        None => predict(logits),
    }
}

/// Per-cell argmax `[B, R, C]` (u8 class ids) and max softmax probability of logits `[B, L, R, C]`.
pub fn predict(logits: &Tensor) -> candle_core::Result<Predictions> {
    let probs = candle_nn::ops::softmax(logits, 1)?;
    let ids = probs.argmax(1)?.to_dtype(DType::U32)?.flatten_from(1)?.to_vec2::<u32>()?;
    let conf = probs.max(1)?.flatten_from(1)?.to_vec2::<f32>()?;
    Ok((ids.into_iter().map(|r| r.into_iter().map(|c| c.min(255) as u8).collect()).collect(), conf))
}
