//! A training run over samples of recordings (`model_io::load_samples`): the epoch loop with 360BEV's step
//! decay, the paper's AUG, class-balanced weights, resume and a checkpoint after every epoch. Reports
//! through a callback; prints nothing and parses no arguments.

use std::path::PathBuf;

use humanoidpano::augment::{AugmentConfig, AugmentParams, TrainingSample, augment};
use humanoidpano::model::ModelConfig;
use humanoidpano::model::candle_core::Device;
use humanoidpano::model::train::{Trainer, TrainerParams, balanced_class_weights};
use humanoidpano::model::weights::{CLASS_WEIGHTS_KEY, Weights, load_into_varmap, save_varmap};
use rand::seq::SliceRandom as _;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::model_io::{ACCUMULATE_KEY, class_counts, training_example};

/// How to train (`hpano train`'s options after its checks).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainOptions {
    /// The weights file, rewritten after every epoch (the checkpoint).
    pub out: PathBuf,
    pub epochs: usize,
    pub batch: usize,
    /// Learning rate of the first epochs (x0.7 per step, three steps over the run).
    pub lr: f64,
    /// Seed of the initial weights, the dropout masks, the data order and the augmentation draws.
    pub seed: u64,
    /// The paper's AUG.
    pub aug: bool,
    /// Power of the class-balanced loss weights (0: plain cross-entropy).
    pub class_balance: f64,
    /// The accumulation window the samples were made with (recorded in the weights file).
    pub accumulate_s: f64,
}

/// What a run reports as it goes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrainEvent<'a> {
    /// The class-balanced loss's weights, before the first epoch.
    ClassWeights(&'a [f32]),
    /// The run continues a checkpoint that had finished `epoch` epochs.
    Resumed {
        epoch: usize,
    },
    EpochStart {
        epoch: usize,
        steps: usize,
    },
    /// Step `step` (0-based) of `epoch` is done; the epoch's mean loss so far.
    Step {
        epoch: usize,
        step: usize,
        mean_loss: f64,
    },
    /// `epoch` is done and its checkpoint written.
    EpochEnd {
        epoch: usize,
        mean_loss: f64,
        lr: f64,
    },
}

/// Trains `cfg` (or the checkpoint `resume`, whose config `cfg` must be) on `samples`, writing a checkpoint
/// to `options.out` after every epoch. A resumed run skips the data-order draws of the epochs done, so it
/// continues the same sequence.
pub fn train(
    cfg: &ModelConfig,
    samples: &[TrainingSample],
    resume: Option<&Weights>,
    options: &TrainOptions,
    report: &mut dyn FnMut(TrainEvent<'_>),
) -> Result<()> {
    let device = Device::Cpu;
    let params = TrainerParams { lr: options.lr, seed: options.seed, ..Default::default() };
    let mut trainer = Trainer::new(cfg, params)?;
    if options.class_balance > 0.0 {
        let weights =
            balanced_class_weights(&class_counts(samples, cfg.n_classes), options.class_balance, 10.0);
        report(TrainEvent::ClassWeights(&weights));
        trainer.class_weights = Some(weights);
    }
    let weights_note = trainer.class_weights.as_ref().map_or_else(
        || "none".to_string(),
        |w| w.iter().map(|w| format!("{w:.4}")).collect::<Vec<_>>().join(","),
    );
    let mut first_epoch = 0;
    if let Some(w) = resume {
        load_into_varmap(&trainer.varmap, w)?;
        first_epoch = w.metadata.get("hpano.epoch").and_then(|e| e.parse::<usize>().ok()).unwrap_or(0);
        report(TrainEvent::Resumed { epoch: first_epoch });
    }
    let aug_cfg = AugmentConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut order: Vec<usize> = (0..samples.len()).collect();
    for _ in 0..first_epoch {
        order.shuffle(&mut rng);
    }
    let steps_per_epoch = samples.len().div_ceil(options.batch);
    // The step count decides the dropout masks: a resumed run continues where the checkpoint stopped.
    trainer.step = (first_epoch * steps_per_epoch) as u64;
    for epoch in first_epoch..options.epochs {
        // Step decay as 360BEV's scheduler (x0.7 per step), three steps over the run.
        let lr = options.lr * 0.7f64.powi((epoch / options.epochs.div_ceil(3).max(1)) as i32);
        trainer.set_learning_rate(lr);
        order.shuffle(&mut rng);
        report(TrainEvent::EpochStart { epoch, steps: steps_per_epoch });
        let mut sum = 0.0;
        for (step, chunk) in order.chunks(options.batch).enumerate() {
            let mut batch = Vec::with_capacity(chunk.len());
            for &i in chunk {
                let params = if options.aug {
                    aug_cfg.sample(&mut rng, cfg.image_width as u32)
                } else {
                    AugmentParams::default()
                };
                let other = params.mix_lambda.map(|_| &samples[rng.random_range(0..samples.len())]);
                let s = augment(&samples[i], other, &params, cfg.n_classes)?;
                batch.push(training_example(cfg, &s, &device)?);
            }
            sum += trainer.train_step(&batch)? as f64;
            report(TrainEvent::Step { epoch, step, mean_loss: sum / (step + 1) as f64 });
        }
        let mean = sum / steps_per_epoch as f64;
        save_varmap(
            &options.out,
            cfg,
            &trainer.varmap,
            &[
                ("hpano.epoch", (epoch + 1).to_string()),
                ("hpano.loss", format!("{mean:.5}")),
                ("hpano.train_frames", samples.len().to_string()),
                ("hpano.aug", options.aug.to_string()),
                ("hpano.class_balance", options.class_balance.to_string()),
                ("hpano.seed", options.seed.to_string()),
                (ACCUMULATE_KEY, options.accumulate_s.to_string()),
                (CLASS_WEIGHTS_KEY, weights_note.clone()),
            ],
        )?;
        report(TrainEvent::EpochEnd { epoch, mean_loss: mean, lr });
    }
    Ok(())
}
