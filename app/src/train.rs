//! `hpano train`: AdamW on recorded frames (masked cross-entropy, the paper's AUG when asked), checkpoints
//! and resume; also the `--config` and `--logit-adjust` arguments that `infer` and `eval` share.
//! Frames become samples in `pipeline::model_io`; the run itself is `pipeline::train`.

use std::path::PathBuf;

use anyhow::{Context as _, Result, bail};
use humanoidpano::model::train::logit_adjustment;
use humanoidpano::model::weights::Weights;
use humanoidpano::model::{ModelConfig, SamplerPadding};
use pipeline::model_io::{ACCUMULATE_KEY, DepthOptions, load_samples};
use pipeline::train::{TrainEvent, TrainOptions, train};

use crate::progress;

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Training recordings or rosbag2 bag folders (hpano synth output or real logs with
    /// /humanoidpano/bev/gt).
    #[arg(long, num_args = 1.., required = true)]
    pub data: Vec<PathBuf>,
    /// Model preset (tiny, mit_b0, mit_b2) or a JSON ModelConfig file.
    #[arg(long, default_value = "tiny")]
    pub config: String,
    /// Output weights (safetensors); rewritten after every epoch (the checkpoint).
    #[arg(long)]
    pub out: PathBuf,
    /// The paper's AUG: random flip, yaw rotation and mixing of panorama, depth and BEV target.
    #[arg(long)]
    pub aug: bool,
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    #[arg(long, default_value_t = 2)]
    pub batch: usize,
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
    /// Seed of the initial weights, the dropout masks, the data order and the augmentation draws: the same
    /// command with the same seed writes the same weights.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Continue from a checkpoint written by this command (its config wins; optimizer moments restart).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Use every N-th frame (consecutive 10 Hz frames are nearly identical).
    #[arg(long, default_value_t = 1)]
    pub frame_stride: usize,
    /// Ablation: switch off SDA (learned offsets and weights) — the base row of Table 4.
    #[arg(long)]
    pub no_sda: bool,
    /// Ablation: switch off SGC (spherical offsets).
    #[arg(long)]
    pub no_sgc: bool,
    /// 360BEV's zero padding instead of the column wrap.
    #[arg(long)]
    pub zero_padding: bool,
    /// Apply the attention's value projection to the image features (360BEV builds it but leaves the call
    /// out, and so does every preset by default).
    #[arg(long)]
    pub value_proj: bool,
    #[command(flatten)]
    pub accumulate: Accumulate,
    /// Class-balanced loss: weight class L by (median class count / count of L)^POWER over the training
    /// frames' labelled cells, clipped to [1/10, 10]. 0 (the default) is plain cross-entropy, 1 SegNet's
    /// median-frequency balancing.
    #[arg(long, default_value_t = 0.0)]
    pub class_balance: f64,
}

/// A model config from a preset name or a JSON file.
pub(crate) fn config_from_arg(arg: &str) -> Result<ModelConfig> {
    if let Some(cfg) = ModelConfig::preset(arg) {
        return Ok(cfg);
    }
    let text =
        std::fs::read_to_string(arg).with_context(|| format!("config {arg}: not a preset or a file"))?;
    let cfg: ModelConfig = serde_json::from_str(&text).with_context(|| format!("config {arg}"))?;
    cfg.validate().map_err(|e| anyhow::anyhow!("config {arg}: {e}"))?;
    Ok(cfg)
}

/// The `--accumulate SECONDS` of `hpano train`, `infer`, `eval`, `view` and `review`.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct Accumulate {
    /// Add the scans of the last SECONDS (0 to 10) to each frame's LiDAR depth, moved into the frame with
    /// the recording's odometry; every scan is de-skewed to its panorama stamp either way. Default: 0 for
    /// `train`, the window the weights were trained with for the others.
    #[arg(long = "accumulate", value_name = "SECONDS")]
    pub seconds: Option<f64>,
}

impl Accumulate {
    /// The depth options: the given window, else the one `weights` were trained with, else 0. A window in
    /// the weights that is not a number is an error, as a bad class-weight note is.
    pub(crate) fn options(self, weights: Option<&Weights>) -> Result<DepthOptions> {
        let trained = match weights.and_then(|w| w.metadata.get(ACCUMULATE_KEY)) {
            Some(note) => Some(note.trim().parse::<f64>().with_context(|| {
                format!("weights file: `{ACCUMULATE_KEY}` is {note:?}, not a number of seconds")
            })?),
            None => None,
        };
        Ok(DepthOptions::new(self.seconds.or(trained).unwrap_or(0.0))?)
    }
}

/// The `--logit-adjust TAU` of `hpano infer` and `hpano eval`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct LogitAdjust {
    /// Divide the class weights of the training loss back out of the softmax, to this power (0: the
    /// class-balanced prediction; 1: the training labels' prior, the most accurate; see docs/model.md).
    #[arg(long = "logit-adjust", default_value_t = 0.0)]
    pub tau: f32,
}

impl LogitAdjust {
    /// Per-class logit offsets that divide `weights`' training-loss class weights back out
    /// (`model::train::logit_adjustment`); None for TAU 0.
    pub(crate) fn offsets(self, weights: &Weights) -> Result<Option<Vec<f32>>> {
        let tau = self.tau;
        if !(tau.is_finite() && (0.0..=2.0).contains(&tau)) {
            bail!("--logit-adjust must be in [0, 2], got {tau}");
        }
        if tau == 0.0 {
            return Ok(None);
        }
        let class_weights = weights.class_weights()?.with_context(|| {
            format!(
                "--logit-adjust {tau}: the weights were trained without class weights (`--class-balance`)"
            )
        })?;
        Ok(Some(logit_adjustment(&class_weights, tau)))
    }
}

pub fn run(args: TrainArgs) -> Result<()> {
    let (mut cfg, resume) = match &args.resume {
        Some(path) => {
            let w = Weights::load(path).with_context(|| format!("resuming from {}", path.display()))?;
            (w.config.clone(), Some(w))
        }
        None => (config_from_arg(&args.config)?, None),
    };
    if resume.is_none() {
        let attn = &mut cfg.view_transform.attention;
        attn.sda &= !args.no_sda;
        attn.sgc &= !args.no_sgc;
        if args.zero_padding {
            attn.padding = SamplerPadding::Zeros;
        }
        attn.use_value_proj |= args.value_proj;
        let mut tags = Vec::new();
        if args.no_sda {
            tags.push("nosda");
        }
        if args.no_sgc {
            tags.push("nosgc");
        }
        if args.aug {
            tags.push("aug");
        }
        if !tags.is_empty() {
            cfg.name = format!("{}-{}", cfg.name, tags.join("-"));
        }
    }
    if args.batch == 0 || args.epochs == 0 {
        bail!("--batch and --epochs must be positive");
    }
    if !(args.class_balance.is_finite() && (0.0..=2.0).contains(&args.class_balance)) {
        bail!("--class-balance must be in [0, 2], got {}", args.class_balance);
    }
    let depth = args.accumulate.options(None)?;
    let mut bars = progress::FileBars::new("loading");
    let samples = load_samples(&args.data, &cfg, args.frame_stride, &depth, &mut |p| bars.show(p))?;
    if samples.is_empty() {
        bail!("no frame with /humanoidpano/bev/gt in {:?}", args.data);
    }
    eprintln!(
        "{} training frames, model {} ({}x{} input, {}x{} BEV)",
        samples.len(),
        cfg.name,
        cfg.image_width,
        cfg.image_height,
        cfg.grid.rows,
        cfg.grid.cols
    );
    let options = TrainOptions {
        out: args.out.clone(),
        epochs: args.epochs,
        batch: args.batch,
        lr: args.lr,
        seed: args.seed,
        aug: args.aug,
        class_balance: args.class_balance,
        accumulate_s: depth.accumulate_s,
    };
    let mut bar = None;
    train(&cfg, &samples, resume.as_ref(), &options, &mut |event| match event {
        TrainEvent::ClassWeights(weights) => {
            let shown: Vec<String> = weights.iter().map(|w| format!("{w:.2}")).collect();
            eprintln!("class weights: {}", shown.join(" "));
        }
        TrainEvent::Resumed { epoch } => eprintln!("resumed {} at epoch {epoch}", cfg.name),
        TrainEvent::EpochStart { epoch, steps } => {
            bar = Some(progress::bar(steps as u64, &format!("epoch {}", epoch + 1)));
        }
        TrainEvent::Step { epoch, mean_loss, .. } => {
            if let Some(bar) = &bar {
                bar.set_message(format!("epoch {} loss {mean_loss:.3}", epoch + 1));
                bar.inc(1);
            }
        }
        TrainEvent::EpochEnd { epoch, mean_loss, lr } => {
            if let Some(bar) = bar.take() {
                bar.finish_and_clear();
            }
            eprintln!("epoch {}/{}: mean loss {mean_loss:.4} (lr {lr:.2e})", epoch + 1, args.epochs);
        }
    })?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use humanoidpano::model::input::GridSpec;
    use humanoidpano::model::train::{Trainer, TrainerParams};
    use humanoidpano::model::weights::{CLASS_WEIGHTS_KEY, save_varmap};

    use super::*;

    /// An untrained small model, saved with whatever metadata notes a test gives.
    struct Untrained {
        cfg: ModelConfig,
        trainer: Trainer,
        dir: tempfile::TempDir,
    }

    impl Untrained {
        fn new() -> Self {
            let mut cfg = ModelConfig::tiny();
            cfg.image_width = 32;
            cfg.image_height = 16;
            cfg.grid = GridSpec { rows: 4, cols: 4, resolution_m: 0.5, z_clip_m: 0.8 };
            let trainer = Trainer::new(&cfg, TrainerParams::default()).unwrap();
            Self { cfg, trainer, dir: tempfile::tempdir().unwrap() }
        }

        fn saved_with(&self, notes: &[(&str, String)]) -> Weights {
            let path = self.dir.path().join("w.safetensors");
            save_varmap(&path, &self.cfg, &self.trainer.varmap, notes).unwrap();
            Weights::load(&path).unwrap()
        }
    }

    #[test]
    fn logit_adjust_needs_class_weights_and_a_sane_tau() {
        let model = Untrained::new();
        let weights_with = |note: &str| model.saved_with(&[(CLASS_WEIGHTS_KEY, note.to_string())]);
        let unweighted = weights_with("none");
        assert_eq!(LogitAdjust { tau: 0.0 }.offsets(&unweighted).unwrap(), None);
        let err = LogitAdjust { tau: 0.5 }.offsets(&unweighted).unwrap_err().to_string();
        assert!(err.contains("without class weights"), "{err}");
        let note: Vec<String> =
            (0..model.cfg.n_classes).map(|k| if k == 2 { "0.1".into() } else { "1".into() }).collect();
        let weighted = weights_with(&note.join(","));
        let a = LogitAdjust { tau: 0.5 }.offsets(&weighted).unwrap().unwrap();
        assert!((a[2] - 0.5 * 10f32.ln()).abs() < 1e-6 && a[0] == 0.0);
        for bad in [f32::NAN, -0.1, 2.5] {
            assert!(LogitAdjust { tau: bad }.offsets(&weighted).is_err(), "{bad}");
        }
    }

    /// The window comes from the flag, else the weights, else 0; a window in the weights that is not a
    /// number, or out of range, is an error naming the key or the flag.
    #[test]
    fn the_accumulation_window_comes_from_the_flag_then_the_weights() {
        let model = Untrained::new();
        let weights_with = |note: Option<&str>| {
            let notes: Vec<(&str, String)> =
                note.map(|n| (ACCUMULATE_KEY, n.to_string())).into_iter().collect();
            model.saved_with(&notes)
        };
        let (unset, flag) = (Accumulate { seconds: None }, Accumulate { seconds: Some(0.3) });
        let trained = weights_with(Some("0.5"));
        assert_eq!(unset.options(None).unwrap().accumulate_s, 0.0);
        assert_eq!(unset.options(Some(&trained)).unwrap().accumulate_s, 0.5);
        assert_eq!(flag.options(Some(&trained)).unwrap().accumulate_s, 0.3);
        assert_eq!(unset.options(Some(&weights_with(None))).unwrap().accumulate_s, 0.0);
        let err = unset.options(Some(&weights_with(Some("half")))).unwrap_err().to_string();
        assert!(err.contains(ACCUMULATE_KEY) && err.contains("half"), "{err}");
        let err = unset.options(Some(&weights_with(Some("12")))).unwrap_err().to_string();
        assert!(err.contains("--accumulate"), "{err}");
    }
}
