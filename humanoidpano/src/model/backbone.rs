//! Panoramic image encoders: a small CNN that trains on 2 CPU cores, and SegFormer's MiT-B0/B2 with its MLP
//! head (360BEV's `Segformer`, key names `encoder_backbone.*`). Image features only; no BEV, no heads.

use candle_core::{Module as _, ModuleT as _, Tensor};
use candle_nn::{BatchNorm, Conv2d, Conv2dConfig, Linear, VarBuilder};
use serde::{Deserialize, Serialize};

use super::conv::conv2d_im2col;
use super::ops::{LayerNorm, layer_norm, softmax_last_dim};

/// Which encoder, with its configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum BackboneConfig {
    TinyCnn(TinyCnnConfig),
    Mit(MitConfig),
}

impl BackboneConfig {
    /// Channels of the stride-4 feature map the backbone returns.
    pub fn out_channels(&self) -> usize {
        match self {
            Self::TinyCnn(c) => c.channels.last().copied().unwrap_or(0),
            Self::Mit(c) => c.out_channels,
        }
    }

    /// Total downsampling from image to feature map.
    pub fn stride(&self) -> usize {
        match self {
            Self::TinyCnn(c) => c.strides.iter().product(),
            Self::Mit(_) => 4,
        }
    }
}

/// Conv 3x3 + BatchNorm + ReLU stages; columns are padded circularly (the panorama is periodic), rows with
/// zeros.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TinyCnnConfig {
    pub in_channels: usize,
    pub channels: Vec<usize>,
    pub strides: Vec<usize>,
}

impl Default for TinyCnnConfig {
    fn default() -> Self {
        Self { in_channels: 4, channels: vec![16, 16, 32, 32], strides: vec![2, 1, 2, 1] }
    }
}

/// Pads `[B, C, H, W]` by `p` columns circularly and `p` rows with zeros.
pub fn pad_pano(x: &Tensor, p: usize) -> candle_core::Result<Tensor> {
    if p == 0 {
        return Ok(x.clone());
    }
    let w = x.dim(3)?;
    if p > w {
        candle_core::bail!("pad_pano: pad {p} wider than the map ({w})");
    }
    let left = x.narrow(3, w - p, p)?;
    let right = x.narrow(3, 0, p)?;
    Tensor::cat(&[&left, x, &right], 3)?.pad_with_zeros(2, p, p)
}

#[derive(Clone, Debug)]
pub struct ConvBnRelu {
    pub conv: Conv2d,
    pub bn: BatchNorm,
    stride: usize,
}

impl ConvBnRelu {
    fn new(cin: usize, cout: usize, stride: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let cfg = Conv2dConfig { padding: 0, stride, ..Default::default() };
        let conv = candle_nn::conv2d_no_bias(cin, cout, 3, cfg, vb.pp("conv"))?;
        let bn = candle_nn::batch_norm(cout, 1e-5, vb.pp("bn"))?;
        Ok(Self { conv, bn, stride })
    }

    fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let y = conv2d_im2col(&pad_pano(x, 1)?, self.conv.weight(), self.stride)?;
        self.bn.forward_t(&y, train)?.relu()
    }
}

/// `layers.N.{conv, bn}`.
#[derive(Clone, Debug)]
pub struct TinyCnn {
    pub layers: Vec<ConvBnRelu>,
}

impl TinyCnn {
    pub fn new(cfg: &TinyCnnConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        if cfg.channels.is_empty() || cfg.channels.len() != cfg.strides.len() {
            candle_core::bail!("tiny cnn: {} channels vs {} strides", cfg.channels.len(), cfg.strides.len());
        }
        let mut cin = cfg.in_channels;
        let mut layers = Vec::new();
        for (i, (&c, &s)) in cfg.channels.iter().zip(&cfg.strides).enumerate() {
            layers.push(ConvBnRelu::new(cin, c, s, vb.pp("layers").pp(i))?);
            cin = c;
        }
        Ok(Self { layers })
    }

    /// `[B, C_in, H, W] -> [B, C_out, H / stride, W / stride]`.
    pub fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let mut x = x.clone();
        for l in &self.layers {
            x = l.forward(&x, train)?;
        }
        Ok(x)
    }
}

/// SegFormer's Mix Transformer with the all-MLP head of 360BEV's `Segformer` (returns the fused map).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MitConfig {
    pub in_channels: usize,
    pub embed_dims: [usize; 4],
    pub num_heads: [usize; 4],
    pub mlp_ratios: [usize; 4],
    pub depths: [usize; 4],
    pub sr_ratios: [usize; 4],
    pub decoder_dim: usize,
    /// Channels of `linear_fuse` (64 in 360BEV).
    pub out_channels: usize,
}

impl MitConfig {
    /// `mit_b0_kd` of 360BEV.
    pub fn b0(in_channels: usize) -> Self {
        Self {
            in_channels,
            embed_dims: [32, 64, 160, 256],
            num_heads: [1, 2, 5, 8],
            mlp_ratios: [4, 4, 4, 4],
            depths: [2, 2, 2, 2],
            sr_ratios: [8, 4, 2, 1],
            decoder_dim: 256,
            out_channels: 64,
        }
    }

    /// `Segformer()` defaults of 360BEV (MiT-B2).
    pub fn b2(in_channels: usize) -> Self {
        Self {
            in_channels,
            embed_dims: [64, 128, 320, 512],
            num_heads: [1, 2, 5, 8],
            mlp_ratios: [4, 4, 4, 4],
            depths: [3, 4, 6, 3],
            sr_ratios: [8, 4, 2, 1],
            decoder_dim: 768,
            out_channels: 64,
        }
    }
}

#[derive(Clone, Debug)]
pub struct OverlapPatchEmbed {
    pub proj: Conv2d,
    pub norm: LayerNorm,
}

impl OverlapPatchEmbed {
    fn new(patch: usize, stride: usize, cin: usize, dim: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let cfg = Conv2dConfig { padding: patch / 2, stride, ..Default::default() };
        Ok(Self {
            proj: candle_nn::conv2d(cin, dim, patch, cfg, vb.pp("proj"))?,
            norm: layer_norm(dim, 1e-5, vb.pp("norm"))?,
        })
    }

    /// `[B, C, H, W] -> ([B, H'W', dim], H', W')`.
    fn forward(&self, x: &Tensor) -> candle_core::Result<(Tensor, usize, usize)> {
        let x = self.proj.forward(x)?;
        let (_, _, h, w) = x.dims4()?;
        let x = x.flatten_from(2)?.transpose(1, 2)?;
        Ok((self.norm.forward(&x)?, h, w))
    }
}

#[derive(Clone, Debug)]
pub struct EfficientAttention {
    pub q: Linear,
    pub kv: Linear,
    pub proj: Linear,
    pub sr: Option<(Conv2d, LayerNorm)>,
    num_heads: usize,
}

impl EfficientAttention {
    fn new(dim: usize, num_heads: usize, sr_ratio: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let sr = if sr_ratio > 1 {
            let cfg = Conv2dConfig { stride: sr_ratio, ..Default::default() };
            Some((
                candle_nn::conv2d(dim, dim, sr_ratio, cfg, vb.pp("sr"))?,
                layer_norm(dim, 1e-5, vb.pp("norm"))?,
            ))
        } else {
            None
        };
        Ok(Self {
            q: candle_nn::linear(dim, dim, vb.pp("q"))?,
            kv: candle_nn::linear(dim, 2 * dim, vb.pp("kv"))?,
            proj: candle_nn::linear(dim, dim, vb.pp("proj"))?,
            sr,
            num_heads,
        })
    }

    /// `[B, N, C] -> [B, N, C]` with keys and values spatially reduced by `sr_ratio`.
    fn forward(&self, x: &Tensor, h: usize, w: usize) -> candle_core::Result<Tensor> {
        let (b, n, c) = x.dims3()?;
        let nh = self.num_heads;
        let hd = c / nh;
        let q = self.q.forward(x)?.reshape((b, n, nh, hd))?.transpose(1, 2)?.contiguous()?;
        let kv_in = match &self.sr {
            Some((conv, norm)) => {
                let x_ = x.transpose(1, 2)?.reshape((b, c, h, w))?;
                let x_ = conv.forward(&x_)?.flatten_from(2)?.transpose(1, 2)?;
                norm.forward(&x_)?
            }
            None => x.clone(),
        };
        let m = kv_in.dim(1)?;
        let kv = self.kv.forward(&kv_in)?.reshape((b, m, 2, nh, hd))?.permute((2, 0, 3, 1, 4))?;
        let k = kv.get(0)?.contiguous()?;
        let v = kv.get(1)?.contiguous()?;
        let attn = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? * (hd as f64).powf(-0.5))?;
        let attn = softmax_last_dim(&attn)?;
        let y = attn.matmul(&v)?.transpose(1, 2)?.reshape((b, n, c))?;
        self.proj.forward(&y)
    }
}

#[derive(Clone, Debug)]
pub struct MixFfn {
    pub fc1: Linear,
    pub dwconv: Conv2d,
    pub fc2: Linear,
}

impl MixFfn {
    fn new(dim: usize, hidden: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let cfg = Conv2dConfig { padding: 1, groups: hidden, ..Default::default() };
        Ok(Self {
            fc1: candle_nn::linear(dim, hidden, vb.pp("fc1"))?,
            dwconv: candle_nn::conv2d(hidden, hidden, 3, cfg, vb.pp("dwconv").pp("dwconv"))?,
            fc2: candle_nn::linear(hidden, dim, vb.pp("fc2"))?,
        })
    }

    fn forward(&self, x: &Tensor, h: usize, w: usize) -> candle_core::Result<Tensor> {
        let x = self.fc1.forward(x)?;
        let (b, n, c) = x.dims3()?;
        debug_assert_eq!(n, h * w);
        let x = x.transpose(1, 2)?.reshape((b, c, h, w))?;
        let x = self.dwconv.forward(&x)?.flatten_from(2)?.transpose(1, 2)?;
        self.fc2.forward(&x.gelu_erf()?)
    }
}

#[derive(Clone, Debug)]
pub struct MitBlock {
    pub norm1: LayerNorm,
    pub attn: EfficientAttention,
    pub norm2: LayerNorm,
    pub mlp: MixFfn,
}

impl MitBlock {
    fn forward(&self, x: &Tensor, h: usize, w: usize) -> candle_core::Result<Tensor> {
        let x = x.add(&self.attn.forward(&self.norm1.forward(x)?, h, w)?)?;
        x.add(&self.mlp.forward(&self.norm2.forward(&x)?, h, w)?)
    }
}

/// `patch_embed{1..4}`, `block{1..4}.N`, `norm{1..4}`, `linear_c{1..4}.proj`, `linear_fuse`.
#[derive(Clone, Debug)]
pub struct MixVisionTransformer {
    pub patch_embeds: Vec<OverlapPatchEmbed>,
    pub blocks: Vec<Vec<MitBlock>>,
    pub norms: Vec<LayerNorm>,
    pub linear_c: Vec<Linear>,
    pub linear_fuse: Conv2d,
    cfg: MitConfig,
}

impl MixVisionTransformer {
    pub fn new(cfg: &MitConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let mut patch_embeds = Vec::new();
        let mut blocks = Vec::new();
        let mut norms = Vec::new();
        let mut linear_c = Vec::new();
        let mut cin = cfg.in_channels;
        for s in 0..4 {
            let dim = cfg.embed_dims[s];
            let (patch, stride) = if s == 0 { (7, 4) } else { (3, 2) };
            patch_embeds.push(OverlapPatchEmbed::new(
                patch,
                stride,
                cin,
                dim,
                vb.pp(format!("patch_embed{}", s + 1)),
            )?);
            let mut stage = Vec::new();
            for i in 0..cfg.depths[s] {
                let vb = vb.pp(format!("block{}", s + 1)).pp(i);
                stage.push(MitBlock {
                    norm1: layer_norm(dim, 1e-6, vb.pp("norm1"))?,
                    attn: EfficientAttention::new(dim, cfg.num_heads[s], cfg.sr_ratios[s], vb.pp("attn"))?,
                    norm2: layer_norm(dim, 1e-6, vb.pp("norm2"))?,
                    mlp: MixFfn::new(dim, dim * cfg.mlp_ratios[s], vb.pp("mlp"))?,
                });
            }
            blocks.push(stage);
            norms.push(layer_norm(dim, 1e-6, vb.pp(format!("norm{}", s + 1)))?);
            linear_c.push(candle_nn::linear(
                dim,
                cfg.decoder_dim,
                vb.pp(format!("linear_c{}", s + 1)).pp("proj"),
            )?);
            cin = dim;
        }
        let linear_fuse = candle_nn::conv2d(
            4 * cfg.decoder_dim,
            cfg.out_channels,
            1,
            Default::default(),
            vb.pp("linear_fuse"),
        )?;
        Ok(Self { patch_embeds, blocks, norms, linear_c, linear_fuse, cfg: cfg.clone() })
    }

    /// `[B, C_in, H, W] -> [B, out_channels, H / 4, W / 4]` (the fused MLP-head map).
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let b = x.dim(0)?;
        let mut x = x.clone();
        let mut outs = Vec::with_capacity(4);
        for s in 0..4 {
            let (mut t, h, w) = self.patch_embeds[s].forward(&x)?;
            for blk in &self.blocks[s] {
                t = blk.forward(&t, h, w)?;
            }
            let t = self.norms[s].forward(&t)?;
            x = t.reshape((b, h, w, self.cfg.embed_dims[s]))?.permute((0, 3, 1, 2))?.contiguous()?;
            outs.push(x.clone());
        }
        let (h1, w1) = (outs[0].dim(2)?, outs[0].dim(3)?);
        let mut fused = Vec::with_capacity(4);
        for s in (0..4).rev() {
            let c = &outs[s];
            let (_, _, h, w) = c.dims4()?;
            let y = self.linear_c[s].forward(&c.flatten_from(2)?.transpose(1, 2)?)?;
            let y = y.transpose(1, 2)?.reshape((b, self.cfg.decoder_dim, h, w))?;
            let y = if (h, w) == (h1, w1) { y } else { y.upsample_bilinear2d(h1, w1, false)? };
            fused.push(y);
        }
        self.linear_fuse.forward(&Tensor::cat(&fused, 1)?)
    }
}

/// The configured encoder.
#[derive(Clone, Debug)]
pub enum Backbone {
    TinyCnn(TinyCnn),
    Mit(Box<MixVisionTransformer>),
}

impl Backbone {
    pub fn new(cfg: &BackboneConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(match cfg {
            BackboneConfig::TinyCnn(c) => Self::TinyCnn(TinyCnn::new(c, vb)?),
            BackboneConfig::Mit(c) => Self::Mit(Box::new(MixVisionTransformer::new(c, vb)?)),
        })
    }

    pub fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        match self {
            Self::TinyCnn(m) => m.forward(x, train),
            Self::Mit(m) => m.forward(x),
        }
    }
}
