//! The HumanoidPano network (Sec. 3.2, Fig. 2) in candle: image encoder, PD attention view transform, BEV
//! decoder, traces of the attention, weights I/O and the training loss. Knows nothing about MCAP or UI.

pub mod attention;
pub mod backbone;
pub mod conv;
pub mod decoder;
pub mod input;
pub mod ops;
pub mod sampler;
pub mod seeded;
pub mod trace;
pub mod train;
pub mod view_transform;
pub mod weights;

/// The candle crates the model is built on, for callers that make tensors.
pub use candle_core;
pub use candle_nn;

use candle_core::{DType, Device, Module as _, Tensor};
use candle_nn::{Conv2d, VarBuilder};
use serde::{Deserialize, Serialize};

pub use attention::{AttentionConfig, AttentionIntermediates};
pub use backbone::{BackboneConfig, MitConfig, TinyCnnConfig};
pub use decoder::DecoderConfig;
pub use input::{BevQueries, GridSpec};
pub use sampler::SamplerPadding;
pub use trace::{SdaQueryTrace, SdaTrace};
pub use view_transform::{QuerySet, ViewTransformConfig};

use crate::classes::NUM_CLASSES;

/// The whole model's configuration; presets [`ModelConfig::tiny`], [`ModelConfig::mit_b0`],
/// [`ModelConfig::mit_b2`]. Stored as JSON in the metadata of every weights file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    pub name: String,
    pub n_classes: usize,
    /// Panorama size the network sees (W = 2 H); inputs are resampled to it.
    pub image_width: usize,
    pub image_height: usize,
    /// Feed the LiDAR depth image D as a fourth input channel (Eq. 1).
    pub depth_input: bool,
    pub grid: GridSpec,
    /// 360BEV's `mem_feature_dim`: channels of BEV queries and of `linear_fuse`'s output.
    pub embed_dims: usize,
    pub backbone: BackboneConfig,
    pub view_transform: ViewTransformConfig,
    pub decoder: DecoderConfig,
    /// Ground queries: every cell that no depth point falls in still gets a BEV query, with P at the cell
    /// centre on the floor (see [`BevQueries::from_heights`]) and the learned `bev_ground_query` as its
    /// initial query, so the attention reads the panorama for the cells a sparse LiDAR scan misses. Off
    /// in the paper's presets (360BEV's dense depth observes nearly every cell).
    #[serde(default)]
    pub ground_queries: bool,
    /// Camera height above the floor (metres) assumed for ground queries when the recording gives none.
    #[serde(default = "default_camera_height_m")]
    pub camera_height_m: f32,
}

fn default_camera_height_m() -> f32 {
    1.5
}

impl ModelConfig {
    /// Trains on 2 CPU cores: 256 x 128 panorama + depth, small CNN, 32-d queries, 2 layers, 100 x 100 BEV,
    /// and a decoder of 3x3 convolutions only (360BEV's 7x7 first kernel cost 5x the rest of the forward),
    /// dilated 1, 2, 4, 8 so that its 31-cell (3.1 m) receptive field spans the gaps between the cells that
    /// a sparse LiDAR scan observes.
    pub fn tiny() -> Self {
        let embed = 32;
        Self {
            name: "tiny".into(),
            n_classes: NUM_CLASSES,
            image_width: 256,
            image_height: 128,
            depth_input: true,
            grid: GridSpec { rows: 100, cols: 100, resolution_m: 0.1, z_clip_m: 0.8 },
            embed_dims: embed,
            backbone: BackboneConfig::TinyCnn(TinyCnnConfig::default()),
            view_transform: ViewTransformConfig {
                num_layers: 2,
                feedforward_channels: 64,
                ffn_dropout: 0.1,
                attention: AttentionConfig { embed_dims: embed, ..Default::default() },
            },
            decoder: DecoderConfig { channels: [32, 32, 32], first_kernel: 3, dilations: [1, 2, 4, 8] },
            ground_queries: true,
            camera_height_m: default_camera_height_m(),
        }
    }

    /// The paper's MiT-B0 setting (360BEV-Matterport: 1024 x 512 input, 500 x 500 cells at 0.02 m).
    pub fn mit_b0() -> Self {
        Self::paper("mit_b0", MitConfig::b0(3))
    }

    /// The paper's MiT-B2 setting.
    pub fn mit_b2() -> Self {
        Self::paper("mit_b2", MitConfig::b2(3))
    }

    fn paper(name: &str, mit: MitConfig) -> Self {
        let embed = 128;
        Self {
            name: name.into(),
            n_classes: NUM_CLASSES,
            image_width: 1024,
            image_height: 512,
            depth_input: false,
            grid: GridSpec { rows: 500, cols: 500, resolution_m: 0.02, z_clip_m: 0.8 },
            embed_dims: embed,
            backbone: BackboneConfig::Mit(mit),
            view_transform: ViewTransformConfig {
                attention: AttentionConfig { embed_dims: embed, ..Default::default() },
                ..Default::default()
            },
            decoder: DecoderConfig::default(),
            ground_queries: false,
            camera_height_m: default_camera_height_m(),
        }
    }

    /// A preset by name: `tiny`, `mit_b0`, `mit_b2`.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "tiny" => Some(Self::tiny()),
            "mit_b0" | "b0" => Some(Self::mit_b0()),
            "mit_b2" | "b2" => Some(Self::mit_b2()),
            _ => None,
        }
    }

    pub fn input_channels(&self) -> usize {
        if self.depth_input { 4 } else { 3 }
    }

    /// Feature map (height, width) for the configured image size.
    pub fn feature_hw(&self) -> (usize, usize) {
        let s = self.backbone.stride().max(1);
        (self.image_height.div_ceil(s), self.image_width.div_ceil(s))
    }

    pub fn validate(&self) -> candle_core::Result<()> {
        let ch = match &self.backbone {
            BackboneConfig::TinyCnn(c) => c.in_channels,
            BackboneConfig::Mit(c) => c.in_channels,
        };
        if ch != self.input_channels() {
            candle_core::bail!(
                "config: backbone takes {ch} channels, depth_input implies {}",
                self.input_channels()
            );
        }
        if self.view_transform.attention.embed_dims != self.embed_dims {
            candle_core::bail!(
                "config: attention embed {} != embed_dims {}",
                self.view_transform.attention.embed_dims,
                self.embed_dims
            );
        }
        if self.image_width == 0
            || self.image_height == 0
            || self.image_width > 8192
            || self.image_height > 4096
        {
            candle_core::bail!(
                "config: image size {}x{} outside 1..8192 x 1..4096",
                self.image_width,
                self.image_height
            );
        }
        if self.grid.rows == 0 || self.grid.cols == 0 || self.grid.rows * self.grid.cols > 1 << 22 {
            candle_core::bail!(
                "config: BEV grid {}x{} is empty or too large",
                self.grid.rows,
                self.grid.cols
            );
        }
        if !(self.grid.resolution_m > 0.0 && self.grid.resolution_m.is_finite()) {
            candle_core::bail!("config: BEV resolution {} must be positive", self.grid.resolution_m);
        }
        if self.decoder.dilations.iter().any(|&d| d == 0 || d > 64) {
            candle_core::bail!("config: decoder dilations {:?} outside 1..=64", self.decoder.dilations);
        }
        if !(self.camera_height_m.is_finite() && (0.0..=10.0).contains(&self.camera_height_m)) {
            candle_core::bail!("config: camera height {} m outside 0..=10", self.camera_height_m);
        }
        if self.n_classes == 0 || self.n_classes > 256 {
            candle_core::bail!("config: {} classes outside 1..=256", self.n_classes);
        }
        self.view_transform.attention.validate()
    }
}

/// The network: `encoder_backbone`, `linear_fuse`, `encoder` (view transform), `decoder`.
#[derive(Clone, Debug)]
pub struct HumanoidPano {
    pub encoder_backbone: backbone::Backbone,
    pub linear_fuse: Conv2d,
    pub encoder: view_transform::BevFormerEncoder,
    pub decoder: decoder::Decoder,
    /// `bev_ground_query [E]`, the initial query of ground queries (with `ground_queries`).
    pub ground_query: Option<Tensor>,
    cfg: ModelConfig,
}

/// One forward pass: logits and everything the viewer may draw.
#[derive(Clone, Debug)]
pub struct ModelOutput {
    /// `[B, L, R, C]`.
    pub logits: Tensor,
    /// `[B, E, Hf, Wf]`, the fused image features the attention samples.
    pub features: Tensor,
    /// Per layer, per batch element.
    pub layers: Vec<Vec<AttentionIntermediates>>,
}

impl HumanoidPano {
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        cfg.validate()?;
        let encoder_backbone = backbone::Backbone::new(&cfg.backbone, vb.pp("encoder_backbone"))?;
        let linear_fuse = candle_nn::conv2d(
            cfg.backbone.out_channels(),
            cfg.embed_dims,
            1,
            Default::default(),
            vb.pp("linear_fuse"),
        )?;
        let encoder = view_transform::BevFormerEncoder::new(&cfg.view_transform, vb.pp("encoder"))?;
        let decoder = decoder::Decoder::new(&cfg.decoder, cfg.embed_dims, cfg.n_classes, vb.pp("decoder"))?;
        // Like BEVFormer's `bev_embedding` (an nn.Embedding, N(0, 1)).
        let ground_query = if cfg.ground_queries {
            Some(vb.get_with_hints(
                cfg.embed_dims,
                "bev_ground_query",
                candle_nn::Init::Randn { mean: 0.0, stdev: 1.0 },
            )?)
        } else {
            None
        };
        Ok(Self { encoder_backbone, linear_fuse, encoder, decoder, ground_query, cfg: cfg.clone() })
    }

    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// Image features: `[B, C_in, H, W] -> [B, E, Hf, Wf]`.
    pub fn features(&self, images: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let f = self.encoder_backbone.forward(images, train)?;
        self.linear_fuse.forward(&f)
    }

    /// `images [B, C_in, H, W]` (see [`input::image_tensor`]), one [`QuerySet`] per image.
    pub fn forward(
        &self,
        images: &Tensor,
        queries: &[QuerySet],
        train: bool,
    ) -> candle_core::Result<ModelOutput> {
        let (b, c, h, w) = images.dims4()?;
        if c != self.cfg.input_channels() || h != self.cfg.image_height || w != self.cfg.image_width {
            candle_core::bail!(
                "model {}: input {c}x{h}x{w}, expected {}x{}x{}",
                self.cfg.name,
                self.cfg.input_channels(),
                self.cfg.image_height,
                self.cfg.image_width
            );
        }
        let features = self.features(images, train)?;
        let (_, e, fh, fw) = features.dims4()?;
        // [B, E, Hf, Wf] -> [B, Hf*Wf, E], row-major cells as the sampler expects.
        let flat = features.flatten_from(2)?.transpose(1, 2)?.contiguous()?;
        let (rows, cols) = (self.cfg.grid.rows, self.cfg.grid.cols);
        // 360BEV's BEV queries are zeros; positions enter through the reference points (and SGC's f_pos).
        // Ground queries start from the learned `bev_ground_query` instead.
        if queries.len() != b {
            candle_core::bail!("model: {} query sets for a batch of {b}", queries.len());
        }
        let zeros = Tensor::zeros((rows * cols, e), DType::F32, images.device())?;
        let initial = |q: &QuerySet| -> candle_core::Result<Tensor> {
            let n = q.ground_cells.dim(0)?;
            match &self.ground_query {
                Some(g) if n > 0 => zeros.index_add(
                    &q.ground_cells,
                    &g.reshape((1, e))?.broadcast_as((n, e))?.contiguous()?,
                    0,
                ),
                _ => Ok(zeros.clone()),
            }
        };
        let bev_query =
            Tensor::stack(&queries.iter().map(initial).collect::<candle_core::Result<Vec<_>>>()?, 0)?;
        let (memory, layers) = self.encoder.forward(&bev_query, &flat, queries, (fh, fw), train)?;
        // [B, R*C, E] -> [B, R, C, E], the decoder's channels-last layout.
        let memory = memory.reshape((b, rows, cols, e))?;
        let logits = self.decoder.forward(&memory, train)?;
        Ok(ModelOutput { logits, features, layers })
    }
}

/// The CPU device every tool uses.
pub fn cpu() -> Device {
    Device::Cpu
}
