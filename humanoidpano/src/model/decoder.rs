//! The BEV decoder of 360BEV (`Decoder`: `layer.{0,1,3,4,6,7}`, `obj_layer.{0,1,3}`): BEV features to
//! L x R x C logits. Convolutions and batch norms only; no attention, no loss. Runs channels-last (the
//! view transform's layout), which keeps every convolution one matrix product over block copies.

use candle_core::{ModuleT as _, Tensor};
use candle_nn::{BatchNorm, Conv2d, Conv2dConfig, VarBuilder};
use serde::{Deserialize, Serialize};

use super::conv::conv2d_same_channels_last;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DecoderConfig {
    /// Widths of the three `layer` convolutions (360BEV: 128, 64, 48) and of `obj_layer.0` (the last one).
    pub channels: [usize; 3],
    /// Kernel of the first convolution (360BEV: 7).
    pub first_kernel: usize,
    /// Dilation of the four convolutions with a spatial kernel (`layer.0`, `layer.3`, `layer.6`,
    /// `obj_layer.0`; 360BEV: all 1). Larger dilations let the decoder fill the cells between sparse
    /// LiDAR queries without changing any weight's shape.
    pub dilations: [usize; 4],
}

impl Default for DecoderConfig {
    fn default() -> Self {
        Self { channels: [128, 64, 48], first_kernel: 7, dilations: [1; 4] }
    }
}

#[derive(Clone, Debug)]
struct ConvBn {
    conv: Conv2d,
    bn: BatchNorm,
    dilation: usize,
}

impl ConvBn {
    fn new(
        cin: usize,
        cout: usize,
        k: usize,
        dilation: usize,
        conv_vb: VarBuilder,
        bn_vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let dilation = dilation.max(1);
        let cfg = Conv2dConfig { padding: dilation * (k / 2), dilation, ..Default::default() };
        Ok(Self {
            conv: candle_nn::conv2d_no_bias(cin, cout, k, cfg, conv_vb)?,
            bn: candle_nn::batch_norm(cout, 1e-5, bn_vb)?,
            dilation,
        })
    }

    /// `[B, R, C, Ci] -> [B, R, C, Co]`; batch norm over all B R C cells as `BatchNorm2d` does.
    fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let y = conv2d_same_channels_last(x, self.conv.weight(), self.dilation)?;
        let (b, r, c, co) = y.dims4()?;
        self.bn.forward_t(&y.reshape((b * r * c, co))?, train)?.relu()?.reshape((b, r, c, co))
    }
}

#[derive(Clone, Debug)]
pub struct Decoder {
    layer: [ConvBn; 3],
    obj_hidden: ConvBn,
    obj_out: Conv2d,
}

impl Decoder {
    pub fn new(
        cfg: &DecoderConfig,
        embed: usize,
        n_classes: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let [c0, c1, c2] = cfg.channels;
        let l = vb.pp("layer");
        let o = vb.pp("obj_layer");
        let k = cfg.first_kernel.max(1) | 1;
        let [d0, d1, d2, d3] = cfg.dilations;
        let layer = [
            ConvBn::new(embed, c0, k, d0, l.pp("0"), l.pp("1"))?,
            ConvBn::new(c0, c1, 3, d1, l.pp("3"), l.pp("4"))?,
            ConvBn::new(c1, c2, 3, d2, l.pp("6"), l.pp("7"))?,
        ];
        let obj_hidden = ConvBn::new(c2, c2, 3, d3, o.pp("0"), o.pp("1"))?;
        let obj_out = candle_nn::conv2d(c2, n_classes, 1, Default::default(), o.pp("3"))?;
        Ok(Self { layer, obj_hidden, obj_out })
    }

    /// `memory [B, R, C, E]` (channels-last) -> logits `[B, L, R, C]`.
    pub fn forward(&self, memory: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let mut x = memory.clone();
        for l in &self.layer {
            x = l.forward(&x, train)?;
        }
        let x = self.obj_hidden.forward(&x, train)?;
        // obj_layer.3 is a 1x1 convolution: a matrix product over the cells.
        let (b, r, c, ch) = x.dims4()?;
        let w = self.obj_out.weight();
        let l = w.dim(0)?;
        let mut y = x.reshape((b * r * c, ch))?.matmul(&w.reshape((l, ch))?.t()?)?;
        if let Some(bias) = self.obj_out.bias() {
            y = y.broadcast_add(bias)?;
        }
        y.reshape((b, r, c, l))?.permute((0, 3, 1, 2))?.contiguous()
    }
}
