//! Convolution as one matrix product over shifted views (im2col from candle ops), for the small CNN and the
//! BEV decoder: candle's CPU backward of `conv2d` runs a naive `conv_transpose2d` that dominated training,
//! and its strided copies dominated the decoder. Same weights and results as `candle_nn::Conv2d`.

use candle_core::Tensor;

/// `x_padded [B, C, Hp, Wp]` (already padded), `weight [Co, C, kh, kw]` -> `[B, Co, Ho, Wo]` with
/// `Ho = (Hp - kh) / stride + 1`: the cross-correlation `conv2d` computes, as `weight [Co, C kh kw]` times
/// the stacked shifted views `[B, C kh kw, Ho Wo]`. Differentiable through candle's own ops (narrow, stack,
/// index_select, matmul), whose backward passes are copies and matrix products.
pub fn conv2d_im2col(x_padded: &Tensor, weight: &Tensor, stride: usize) -> candle_core::Result<Tensor> {
    let (b, c, hp, wp) = x_padded.dims4()?;
    let (co, ci, kh, kw) = weight.dims4()?;
    if ci != c {
        candle_core::bail!("conv: input has {c} channels, weight expects {ci}");
    }
    if stride == 0 || hp < kh || wp < kw {
        candle_core::bail!("conv: {hp}x{wp} input, {kh}x{kw} kernel, stride {stride}");
    }
    let (ho, wo) = ((hp - kh) / stride + 1, (wp - kw) / stride + 1);
    let x = x_padded.contiguous()?;
    let mut taps = Vec::with_capacity(kh * kw);
    if stride == 1 {
        for dy in 0..kh {
            for dx in 0..kw {
                taps.push(x.narrow(2, dy, ho)?.narrow(3, dx, wo)?);
            }
        }
    } else {
        // Strided taps by index_select on the contiguous input: rows dy, dy + s, ..., then columns.
        let picks = |offset: usize, n: usize| {
            let idx: Vec<u32> = (0..n).map(|i| (offset + i * stride) as u32).collect();
            Tensor::from_vec(idx, n, x.device())
        };
        for dy in 0..kh {
            let rows = x.index_select(&picks(dy, ho)?, 2)?;
            for dx in 0..kw {
                taps.push(rows.index_select(&picks(dx, wo)?, 3)?);
            }
        }
    }
    // [B, C, kh*kw, Ho, Wo] -> [B, C*kh*kw, Ho*Wo]: channel-major, then kernel row, then column, as the
    // weight's own layout flattens.
    let patches = Tensor::stack(&taps, 2)?.reshape((b, c * kh * kw, ho * wo))?;
    let w = weight.reshape((co, ci * kh * kw))?;
    w.broadcast_left(b)?.matmul(&patches)?.reshape((b, co, ho, wo))
}

/// Same-size ("same" zero padding, stride 1) convolution of a channels-last map: `x [B, H, W, C]`,
/// `weight [Co, C, k, k]` (k odd), taps `dilation` cells apart -> `[B, H, W, Co]`.
///
/// Padded by p = dilation (k / 2) and flattened to `[B, (H + 2p) (W + 2p), C]`, every tap (dy, dx) is one
/// contiguous run of rows shifted by `dilation (dy (W + 2p) + dx)`, so the patches are a concatenation of
/// k^2 block copies. The product is computed for every column of the padded rows; the 2p border columns
/// (which read across the row ends) are cut off afterwards.
pub fn conv2d_same_channels_last(
    x: &Tensor,
    weight: &Tensor,
    dilation: usize,
) -> candle_core::Result<Tensor> {
    let (b, h, w, c) = x.dims4()?;
    let (co, ci, kh, kw) = weight.dims4()?;
    if ci != c || kh != kw || kh % 2 == 0 || dilation == 0 {
        candle_core::bail!(
            "conv: {c}-channel input, weight {co}x{ci}x{kh}x{kw}, dilation {dilation} (odd square kernels, \
             dilation >= 1)"
        );
    }
    let d = dilation;
    let p = d * (kh / 2);
    let wp = w + 2 * p;
    // [B, H, W, C] -> [B, H + 2p, W + 2p, C] -> [B, (H + 2p) Wp + 2p, C] (p extra zeros at either end, for
    // the first and last taps of the border columns).
    let flat = x
        .pad_with_zeros(1, p, p)?
        .pad_with_zeros(2, p, p)?
        .reshape((b, (h + 2 * p) * wp, c))?
        .pad_with_zeros(1, p, p)?;
    let n = h * wp;
    let mut taps = Vec::with_capacity(kh * kw);
    for dy in 0..kh {
        for dx in 0..kw {
            taps.push(flat.narrow(1, d * (dy * wp + dx), n)?);
        }
    }
    // [B, H Wp, k^2 C] with index (dy k + dx) C + c; the weight flattened in the same order.
    let patches = Tensor::cat(&taps, 2)?.reshape((b * n, kh * kw * c))?;
    let w_flat = weight.permute((0, 2, 3, 1))?.reshape((co, kh * kw * c))?;
    let y = patches.matmul(&w_flat.t()?)?.reshape((b, h, wp, co))?;
    y.narrow(2, p, w)
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Module as _};
    use candle_nn::{Conv2d, Conv2dConfig};

    use super::*;

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    #[test]
    fn matches_candle_conv2d_with_padding_and_strides() {
        let dev = Device::Cpu;
        for (k, stride, h, w) in [(3, 1, 7, 9), (3, 2, 8, 10), (3, 2, 7, 9), (1, 1, 4, 5), (5, 1, 6, 6)] {
            let x = Tensor::randn(0f32, 1.0, (2, 3, h, w), &dev).unwrap();
            let weight = Tensor::randn(0f32, 1.0, (4, 3, k, k), &dev).unwrap();
            let p = k / 2;
            let reference =
                Conv2d::new(weight.clone(), None, Conv2dConfig { padding: p, stride, ..Default::default() })
                    .forward(&x)
                    .unwrap();
            let padded = x.pad_with_zeros(2, p, p).unwrap().pad_with_zeros(3, p, p).unwrap();
            let got = conv2d_im2col(&padded, &weight, stride).unwrap();
            assert_eq!(got.dims(), reference.dims(), "k {k} stride {stride}");
            assert!(max_diff(&got, &reference) < 1e-4, "k {k} stride {stride}");
        }
    }

    #[test]
    fn gradients_match_candle_conv2d() {
        let dev = Device::Cpu;
        let x = candle_core::Var::randn(0f32, 1.0, (1, 2, 6, 8), &dev).unwrap();
        let weight = candle_core::Var::randn(0f32, 1.0, (3, 2, 3, 3), &dev).unwrap();
        let target = Tensor::randn(0f32, 1.0, (1, 3, 3, 4), &dev).unwrap();
        let loss = |y: Tensor| (y - &target).unwrap().sqr().unwrap().sum_all().unwrap();
        let padded = x.pad_with_zeros(2, 1, 1).unwrap().pad_with_zeros(3, 1, 1).unwrap();
        let ours = loss(conv2d_im2col(&padded, &weight, 2).unwrap()).backward().unwrap();
        let reference = loss(x.conv2d(&weight, 1, 2, 1, 1).unwrap()).backward().unwrap();
        for v in [x.as_tensor(), weight.as_tensor()] {
            let (a, b) = (ours.get(v).unwrap(), reference.get(v).unwrap());
            assert!(max_diff(a, b) < 1e-4);
        }
    }

    #[test]
    fn channels_last_matches_candle_conv2d_and_its_gradients() {
        let dev = Device::Cpu;
        for (k, d, h, w) in [(3, 1, 5, 7), (1, 1, 3, 4), (7, 1, 9, 8), (3, 2, 6, 7), (3, 4, 5, 11)] {
            let x = candle_core::Var::randn(0f32, 1.0, (2, 3, h, w), &dev).unwrap();
            let weight = candle_core::Var::randn(0f32, 1.0, (4, 3, k, k), &dev).unwrap();
            let target = Tensor::randn(0f32, 1.0, (2, 4, h, w), &dev).unwrap();
            let loss = |y: &Tensor| (y - &target).unwrap().sqr().unwrap().sum_all().unwrap();
            let reference = x.conv2d(&weight, d * (k / 2), 1, d, 1).unwrap();
            let nhwc = x.permute((0, 2, 3, 1)).unwrap();
            let got = conv2d_same_channels_last(&nhwc, &weight, d).unwrap().permute((0, 3, 1, 2)).unwrap();
            assert_eq!(got.dims(), reference.dims(), "k {k} d {d}");
            assert!(max_diff(&got, &reference) < 1e-4, "k {k} d {d}");
            let (ours, theirs) = (loss(&got).backward().unwrap(), loss(&reference).backward().unwrap());
            for v in [x.as_tensor(), weight.as_tensor()] {
                assert!(max_diff(ours.get(v).unwrap(), theirs.get(v).unwrap()) < 1e-3, "k {k} d {d}");
            }
        }
    }

    #[test]
    fn rejects_mismatched_channels_and_tiny_inputs() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((1, 2, 4, 4), DType::F32, &dev).unwrap();
        assert!(conv2d_im2col(&x, &Tensor::zeros((1, 3, 3, 3), DType::F32, &dev).unwrap(), 1).is_err());
        assert!(conv2d_im2col(&x, &Tensor::zeros((1, 2, 5, 5), DType::F32, &dev).unwrap(), 1).is_err());
        assert!(conv2d_im2col(&x, &Tensor::zeros((1, 2, 3, 3), DType::F32, &dev).unwrap(), 0).is_err());
        let even = Tensor::zeros((1, 4, 2, 2), DType::F32, &dev).unwrap();
        assert!(conv2d_same_channels_last(&x, &even, 1).is_err());
        let odd = Tensor::zeros((1, 2, 3, 3), DType::F32, &dev).unwrap();
        assert!(conv2d_same_channels_last(&x.permute((0, 2, 3, 1)).unwrap(), &odd, 0).is_err());
    }
}
