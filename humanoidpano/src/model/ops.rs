//! Layer norm and softmax through candle ops that have a backward pass. candle-nn's `LayerNorm` (on
//! contiguous input) and `ops::softmax_last_dim` run fused kernels applied with `apply_op*_no_bwd`: the
//! gradient stops there without an error, so nothing before them trains. These give the same values (to
//! float rounding) with gradients; the model uses them everywhere, in training and at prediction alike.

use candle_core::{D, Module, Tensor};
use candle_nn::{Init, VarBuilder};

/// PyTorch's `nn.LayerNorm` over the last axis (`weight`, `bias`; the keys candle-nn's `layer_norm` uses).
#[derive(Clone, Debug)]
pub struct LayerNorm {
    pub weight: Tensor,
    pub bias: Tensor,
    pub eps: f32,
}

impl Module for LayerNorm {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        candle_nn::ops::layer_norm_slow(x, &self.weight, &self.bias, self.eps)
    }
}

/// A layer norm over `size` features: weight 1, bias 0 when new (as candle-nn's and PyTorch's).
pub fn layer_norm(size: usize, eps: f64, vb: VarBuilder) -> candle_core::Result<LayerNorm> {
    let weight = vb.get_with_hints(size, "weight", Init::Const(1.0))?;
    let bias = vb.get_with_hints(size, "bias", Init::Const(0.0))?;
    Ok(LayerNorm { weight, bias, eps: eps as f32 })
}

/// Softmax over the last axis, differentiable (max-subtracted, as candle-nn's `ops::softmax`).
pub fn softmax_last_dim(x: &Tensor) -> candle_core::Result<Tensor> {
    candle_nn::ops::softmax(x, D::Minus1)
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Var};
    use candle_nn::VarMap;

    use super::*;

    /// The same values as candle-nn's fused kernels, and a gradient where theirs have none.
    #[test]
    fn layer_norm_and_softmax_match_candle_and_carry_gradients() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::randn(0f32, 2.0, (3, 5, 8), &dev).unwrap()).unwrap();
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let ours = layer_norm(8, 1e-5, vb.pp("n")).unwrap();
        let theirs = candle_nn::LayerNorm::new(ours.weight.clone(), ours.bias.clone(), 1e-5);
        let diff = |a: &Tensor, b: &Tensor| {
            (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap()
        };
        let (a, b) = (ours.forward(x.as_tensor()).unwrap(), theirs.forward(x.as_tensor()).unwrap());
        assert!(diff(&a, &b) < 1e-5, "layer norm {}", diff(&a, &b));
        let (s, t) = (
            softmax_last_dim(x.as_tensor()).unwrap(),
            candle_nn::ops::softmax_last_dim(x.as_tensor()).unwrap(),
        );
        assert!(diff(&s, &t) < 1e-6, "softmax {}", diff(&s, &t));
        // A loss through each: the input and the norm's weight get gradients; through candle-nn's fused
        // kernels the input gets none.
        let coeff = Tensor::randn(0f32, 1.0, (3, 5, 8), &dev).unwrap();
        for y in [a, s] {
            let grads = (y * &coeff).unwrap().sum_all().unwrap().backward().unwrap();
            let g = grads.get(x.as_tensor()).expect("a gradient of the input");
            assert!(g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0);
        }
        let grads = (b * &coeff).unwrap().sum_all().unwrap().backward().unwrap();
        assert!(grads.get(x.as_tensor()).is_none(), "candle-nn's fused layer norm has no backward");
        let grads =
            (ours.forward(x.as_tensor()).unwrap() * &coeff).unwrap().sum_all().unwrap().backward().unwrap();
        assert!(grads.get(&ours.weight).is_some() && grads.get(&ours.bias).is_some());
    }
}
