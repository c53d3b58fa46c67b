//! The SDA kernel of Eq. 6: weighted bilinear samples of a feature map at heads x points locations per
//! query, as a candle custom op with an exact CPU backward. Owns no weights and no geometry.
//!
//! Locations are continuous feature pixels (u, v) with pixel (i, j) covering [i, i+1) x [j, j+1), i.e.
//! PyTorch's `grid_sample(align_corners=False)` after `u = (gx + 1) W / 2`. Index-space coordinates are
//! `x = u - 0.5`, `y = v - 0.5`; the four neighbours of `(floor x, floor y)` are blended.

use candle_core::{CpuStorage, CustomOp3, DType, Layout, Shape, Tensor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// What the sampler reads outside the feature map.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SamplerPadding {
    /// `conventions.md`: columns wrap modulo W (the 0 / W seam is the robot's back), rows clamp.
    #[default]
    WrapColumns,
    /// 360BEV's `grid_sample` default: every neighbour outside the map reads zero, no wrap.
    Zeros,
}

/// Shape of one sampling problem: a value map of `height x width` cells with `heads x head_dim` channels,
/// `queries x heads x points` samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SamplerShape {
    pub height: usize,
    pub width: usize,
    pub heads: usize,
    pub head_dim: usize,
    pub queries: usize,
    pub points: usize,
}

/// One bilinear neighbour: flat cell index into the value map (`row * width + col`) and its weight.
/// Neighbours that read zero padding are omitted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tap {
    pub cell: usize,
    pub weight: f32,
    /// d weight / d u and d weight / d v.
    pub dweight_du: f32,
    pub dweight_dv: f32,
}

/// The up to four taps of a bilinear read at continuous pixel (u, v). Non-finite locations read nothing.
pub fn bilinear_taps(u: f32, v: f32, width: usize, height: usize, padding: SamplerPadding) -> Vec<Tap> {
    let mut taps = Vec::with_capacity(4);
    for_each_tap(u, v, width, height, padding, |t| taps.push(t));
    taps
}

#[inline]
fn for_each_tap(
    u: f32,
    v: f32,
    width: usize,
    height: usize,
    padding: SamplerPadding,
    mut f: impl FnMut(Tap),
) {
    if !(u.is_finite() && v.is_finite()) || width == 0 || height == 0 {
        return;
    }
    let (w, h) = (width as i64, height as i64);
    // Rows (and, with zero padding, columns) far away read padding either way: clamped, they cannot
    // overflow the integer conversion. Wrapped columns are reduced modulo the width instead, at any
    // offset (360 degrees and more), in f64: the floor and the fraction of an f32 are exact there, so a
    // location inside the map reads bit for bit what it read before, and the wrapped column is exact.
    let limit = 4.0 * (width.max(height) as f32) + 4.0;
    let y = (v - 0.5).clamp(-limit, limit);
    let y0 = y.floor();
    let fy = y - y0;
    let y0 = y0 as i64;
    let (x0, fx) = match padding {
        SamplerPadding::WrapColumns => {
            let x = f64::from(u - 0.5);
            let x0 = x.floor();
            (x0.rem_euclid(width as f64) as i64 % w, (x - x0) as f32)
        }
        SamplerPadding::Zeros => {
            let x = (u - 0.5).clamp(-limit, limit);
            let x0 = x.floor();
            (x0 as i64, x - x0)
        }
    };
    // (dx, dy, weight, dweight/dx, dweight/dy)
    let corners = [
        (0, 0, (1.0 - fx) * (1.0 - fy), -(1.0 - fy), -(1.0 - fx)),
        (1, 0, fx * (1.0 - fy), 1.0 - fy, -fx),
        (0, 1, (1.0 - fx) * fy, -fy, 1.0 - fx),
        (1, 1, fx * fy, fy, fx),
    ];
    for (dx, dy, weight, dwx, dwy) in corners {
        let (cx, cy) = (x0 + dx, y0 + dy);
        let cell = match padding {
            SamplerPadding::WrapColumns => {
                let col = cx.rem_euclid(w);
                let row = cy.clamp(0, h - 1);
                row * w + col
            }
            SamplerPadding::Zeros => {
                if cx < 0 || cx >= w || cy < 0 || cy >= h {
                    continue;
                }
                cy * w + cx
            }
        };
        f(Tap { cell: cell as usize, weight, dweight_du: dwx, dweight_dv: dwy });
    }
}

/// The custom op: `value [B, H*W, heads, head_dim]`, `locations [B, Nq, heads, points, 2]` ((u, v) feature
/// pixels), `weights [B, Nq, heads, points]` -> `[B, Nq, heads * head_dim]`.
#[derive(Clone, Copy, Debug)]
pub struct SdaSampler {
    pub height: usize,
    pub width: usize,
    pub padding: SamplerPadding,
}

struct Dims {
    batch: usize,
    shape: SamplerShape,
}

impl SdaSampler {
    fn dims(&self, value: &Shape, locations: &Shape, weights: &Shape) -> candle_core::Result<Dims> {
        let (batch, cells, heads, head_dim) = value.dims4()?;
        if cells != self.height * self.width {
            candle_core::bail!(
                "sda sampler: value has {cells} cells, feature map is {}x{}",
                self.width,
                self.height
            );
        }
        let dims = locations.dims();
        if dims.len() != 5 || dims[0] != batch || dims[2] != heads || dims[4] != 2 {
            candle_core::bail!("sda sampler: locations {locations:?} do not fit value {value:?}");
        }
        let (queries, points) = (dims[1], dims[3]);
        if weights.dims() != [batch, queries, heads, points] {
            candle_core::bail!("sda sampler: weights {weights:?} do not fit locations {locations:?}");
        }
        Ok(Dims {
            batch,
            shape: SamplerShape { height: self.height, width: self.width, heads, head_dim, queries, points },
        })
    }

    /// Forward pass on plain slices (contiguous, row-major as in the op's doc).
    pub fn forward_slices(
        &self,
        shape: SamplerShape,
        batch: usize,
        value: &[f32],
        locations: &[f32],
        weights: &[f32],
    ) -> Vec<f32> {
        let SamplerShape { height, width, heads, head_dim, queries, points } = shape;
        let channels = heads * head_dim;
        let mut out = vec![0f32; batch * queries * channels];
        let padding = self.padding;
        out.par_chunks_mut(channels.max(1) * 64).enumerate().for_each(|(chunk, out_chunk)| {
            let first = chunk * 64;
            for (k, out_q) in out_chunk.chunks_mut(channels.max(1)).enumerate() {
                let bq = first + k;
                let b = bq / queries.max(1);
                let value_b = &value[b * height * width * channels..(b + 1) * height * width * channels];
                for h in 0..heads {
                    let out_h = &mut out_q[h * head_dim..(h + 1) * head_dim];
                    for p in 0..points {
                        let s = (bq * heads + h) * points + p;
                        let a = weights[s];
                        let (u, v) = (locations[2 * s], locations[2 * s + 1]);
                        for_each_tap(u, v, width, height, padding, |tap| {
                            let wgt = a * tap.weight;
                            let base = (tap.cell * heads + h) * head_dim;
                            for (o, &x) in out_h.iter_mut().zip(&value_b[base..base + head_dim]) {
                                *o += wgt * x;
                            }
                        });
                    }
                }
            }
        });
        out
    }

    /// Backward pass on plain slices: gradients of value, locations and weights given `grad_out`.
    pub fn backward_slices(
        &self,
        shape: SamplerShape,
        batch: usize,
        value: &[f32],
        locations: &[f32],
        weights: &[f32],
        grad_out: &[f32],
    ) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let SamplerShape { height, width, heads, head_dim, queries, points } = shape;
        let channels = heads * head_dim;
        let cells = height * width;
        let padding = self.padding;
        let mut grad_loc = vec![0f32; locations.len()];
        let mut grad_w = vec![0f32; weights.len()];
        // Location and weight gradients are per sample: parallel without conflicts.
        grad_loc.par_chunks_mut(2 * points).zip(grad_w.par_chunks_mut(points)).enumerate().for_each(
            |(bqh, (gl, gw))| {
                let h = bqh % heads;
                let bq = bqh / heads;
                let b = bq / queries.max(1);
                let value_b = &value[b * cells * channels..(b + 1) * cells * channels];
                let go = &grad_out[bq * channels + h * head_dim..bq * channels + (h + 1) * head_dim];
                for p in 0..points {
                    let s = bqh * points + p;
                    let a = weights[s];
                    let (u, v) = (locations[2 * s], locations[2 * s + 1]);
                    let (mut dw, mut du, mut dv) = (0f32, 0f32, 0f32);
                    for_each_tap(u, v, width, height, padding, |tap| {
                        let base = (tap.cell * heads + h) * head_dim;
                        let dot: f32 =
                            value_b[base..base + head_dim].iter().zip(go).map(|(x, g)| x * g).sum();
                        dw += tap.weight * dot;
                        du += tap.dweight_du * dot;
                        dv += tap.dweight_dv * dot;
                    });
                    gw[p] = dw;
                    gl[2 * p] = a * du;
                    gl[2 * p + 1] = a * dv;
                }
            },
        );
        // The value gradient scatters: one accumulator per batch element, heads in parallel.
        let mut grad_value = vec![0f32; value.len()];
        for b in 0..batch {
            let gv_b = &mut grad_value[b * cells * channels..(b + 1) * cells * channels];
            let per_head: Vec<Vec<f32>> = (0..heads)
                .into_par_iter()
                .map(|h| {
                    let mut acc = vec![0f32; cells * head_dim];
                    for q in 0..queries {
                        let bq = b * queries + q;
                        let go = &grad_out[bq * channels + h * head_dim..bq * channels + (h + 1) * head_dim];
                        for p in 0..points {
                            let s = (bq * heads + h) * points + p;
                            let a = weights[s];
                            let (u, v) = (locations[2 * s], locations[2 * s + 1]);
                            for_each_tap(u, v, width, height, padding, |tap| {
                                let wgt = a * tap.weight;
                                let dst = &mut acc[tap.cell * head_dim..(tap.cell + 1) * head_dim];
                                for (d, g) in dst.iter_mut().zip(go) {
                                    *d += wgt * g;
                                }
                            });
                        }
                    }
                    acc
                })
                .collect();
            for (h, acc) in per_head.iter().enumerate() {
                for cell in 0..cells {
                    let dst = &mut gv_b[(cell * heads + h) * head_dim..(cell * heads + h + 1) * head_dim];
                    for (d, s) in dst.iter_mut().zip(&acc[cell * head_dim..(cell + 1) * head_dim]) {
                        *d += s;
                    }
                }
            }
        }
        (grad_value, grad_loc, grad_w)
    }
}

fn contiguous_f32<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let data = match s {
        CpuStorage::F32(d) => d.as_slice(),
        _ => candle_core::bail!("sda sampler: {what} must be f32"),
    };
    match l.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("sda sampler: {what} must be contiguous"),
    }
}

impl CustomOp3 for SdaSampler {
    fn name(&self) -> &'static str {
        "sda-bilinear-sampler"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let Dims { batch, shape } = self.dims(l1.shape(), l2.shape(), l3.shape())?;
        let value = contiguous_f32(s1, l1, "value")?;
        let locations = contiguous_f32(s2, l2, "locations")?;
        let weights = contiguous_f32(s3, l3, "weights")?;
        let out = self.forward_slices(shape, batch, value, locations, weights);
        Ok((CpuStorage::F32(out), Shape::from((batch, shape.queries, shape.heads * shape.head_dim))))
    }

    fn bwd(
        &self,
        value: &Tensor,
        locations: &Tensor,
        weights: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let Dims { batch, shape } = self.dims(value.shape(), locations.shape(), weights.shape())?;
        let flat = |t: &Tensor| t.detach().to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>();
        let (gv, gl, gw) = self.backward_slices(
            shape,
            batch,
            &flat(value)?,
            &flat(locations)?,
            &flat(weights)?,
            &flat(grad_res)?,
        );
        let device = value.device();
        Ok((
            Some(Tensor::from_vec(gv, value.shape(), device)?),
            Some(Tensor::from_vec(gl, locations.shape(), device)?),
            Some(Tensor::from_vec(gw, weights.shape(), device)?),
        ))
    }
}

/// Applies the sampler (with backward): see [`SdaSampler`] for the shapes.
pub fn sda_sample(
    value: &Tensor,
    locations: &Tensor,
    weights: &Tensor,
    height: usize,
    width: usize,
    padding: SamplerPadding,
) -> candle_core::Result<Tensor> {
    let value = value.contiguous()?;
    let locations = locations.contiguous()?;
    let weights = weights.contiguous()?;
    value.apply_op3(&locations, &weights, SdaSampler { height, width, padding })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_at_a_pixel_centre_read_that_pixel_only() {
        let taps: Vec<_> = bilinear_taps(2.5, 1.5, 4, 3, SamplerPadding::Zeros)
            .into_iter()
            .filter(|t| t.weight > 0.0)
            .collect();
        assert_eq!(taps.len(), 1);
        assert_eq!(taps[0].cell, 4 + 2);
        assert_eq!(taps[0].weight, 1.0);
    }

    #[test]
    fn wrap_blends_across_the_seam_and_zeros_do_not() {
        // u = 0 lies half-way between column W-1 and column 0.
        let wrap = bilinear_taps(0.0, 0.5, 4, 1, SamplerPadding::WrapColumns);
        let mut cells: Vec<_> = wrap.iter().filter(|t| t.weight > 0.0).map(|t| (t.cell, t.weight)).collect();
        cells.sort_by_key(|c| c.0);
        assert_eq!(cells, vec![(0, 0.5), (3, 0.5)]);
        let zeros = bilinear_taps(0.0, 0.5, 4, 1, SamplerPadding::Zeros);
        let total: f32 = zeros.iter().map(|t| t.weight).sum();
        assert_eq!(total, 0.5);
    }

    #[test]
    fn wrapped_columns_wrap_at_any_offset() {
        let (w, h) = (16usize, 8usize);
        let near = bilinear_taps(3.25, 2.75, w, h, SamplerPadding::WrapColumns);
        for turns in [1.0f32, -1.0, 5.0, -7.0, 100.0, -1000.0] {
            let far = bilinear_taps(3.25 + turns * w as f32, 2.75, w, h, SamplerPadding::WrapColumns);
            assert_eq!(far, near, "{turns} turns round the panorama");
        }
        // Just left of the seam: columns w - 1 and 0, as a location one turn on.
        let seam = bilinear_taps(0.25, 0.5, w, h, SamplerPadding::WrapColumns);
        let read: Vec<_> = seam.iter().filter(|t| t.weight > 0.0).map(|t| (t.cell, t.weight)).collect();
        assert_eq!(read, [(w - 1, 0.25), (0, 0.75)]);
        assert_eq!(bilinear_taps(0.25 + 40.0 * w as f32, 0.5, w, h, SamplerPadding::WrapColumns), seam);
        // Huge offsets still give valid cells, and nothing for zero padding.
        for u in [1e20f32, -3e30, f32::MAX] {
            let taps = bilinear_taps(u, 2.0, w, h, SamplerPadding::WrapColumns);
            assert_eq!(taps.len(), 4);
            assert!(taps.iter().all(|t| t.cell < w * h && t.weight.is_finite()), "{u}: {taps:?}");
            assert!(bilinear_taps(u, 2.0, w, h, SamplerPadding::Zeros).is_empty());
        }
    }

    #[test]
    fn non_finite_locations_read_nothing() {
        assert!(bilinear_taps(f32::NAN, 0.5, 4, 4, SamplerPadding::WrapColumns).is_empty());
        assert!(bilinear_taps(1e30, 0.5, 4, 4, SamplerPadding::Zeros).is_empty());
    }
}
