//! Randomness the model owns, so that one seed gives the same weights twice: initial tensors drawn from our
//! own generator instead of candle's (whose CPU generator cannot be seeded), and dropout masks from a
//! generator the trainer reseeds every step. No training loop here.

use std::sync::{Arc, Mutex, PoisonError};

use candle_core::{DType, Device, Shape, Tensor, Var};
use candle_nn::init::{Init, NormalOrUniform};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{VarBuilder, VarMap};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

/// 64-bit FNV-1a of `text`: the stream of a variable's generator, so that each variable's values depend on
/// the seed and its name only (not on the order in which the layers are built).
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// The generator of variable `name` under `seed`.
fn generator(seed: u64, name: &str) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(fnv1a(name));
    rng
}

/// A standard normal draw (Box-Muller; `1 - u` keeps the logarithm's argument in (0, 1]).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random();
    let v: f64 = rng.random();
    (-2.0 * (1.0 - u).ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// `count` values drawn as `init` asks (the same distributions as candle's `Init::var`), from `rng`.
fn draw(init: Init, shape: &Shape, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let count = shape.elem_count();
    let uniform = |rng: &mut ChaCha8Rng, lo: f64, up: f64| lo + (up - lo) * rng.random::<f64>();
    match init {
        Init::Const(value) => vec![value; count],
        Init::Uniform { lo, up } => (0..count).map(|_| uniform(rng, lo, up)).collect(),
        Init::Randn { mean, stdev } => (0..count).map(|_| mean + stdev * standard_normal(rng)).collect(),
        Init::Kaiming { dist, fan, non_linearity } => {
            let std = non_linearity.gain() / (fan.for_shape(shape).max(1) as f64).sqrt();
            match dist {
                NormalOrUniform::Uniform => {
                    let bound = 3f64.sqrt() * std;
                    (0..count).map(|_| uniform(rng, -bound, bound)).collect()
                }
                NormalOrUniform::Normal => (0..count).map(|_| std * standard_normal(rng)).collect(),
            }
        }
    }
}

/// A [`VarMap`] whose new variables are drawn from a generator of our own, seeded by `seed` and the
/// variable's name; a variable already in the map is returned as it is (as `VarMap::get` does).
struct SeededVarMap {
    varmap: VarMap,
    seed: u64,
}

impl SimpleBackend for SeededVarMap {
    fn get(
        &self,
        shape: Shape,
        name: &str,
        init: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let mut data = self.varmap.data().lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(var) = data.get(name) {
            if var.shape() != &shape {
                candle_core::bail!("shape mismatch on {name}: {shape:?} <> {:?}", var.shape());
            }
            return Ok(var.as_tensor().clone());
        }
        let values = draw(init, &shape, &mut generator(self.seed, name));
        let tensor = Tensor::from_vec(values, shape, dev)?.to_dtype(dtype)?;
        let var = Var::from_tensor(&tensor)?;
        let out = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(out)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> candle_core::Result<Tensor> {
        candle_core::bail!("`get_unchecked` of {name}: a seeded VarMap creates variables with `get` only")
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap.data().lock().unwrap_or_else(PoisonError::into_inner).contains_key(name)
    }
}

/// A VarBuilder that fills `varmap` with variables drawn from `seed` (same seed, same names: same values).
pub fn seeded_var_builder(varmap: &VarMap, seed: u64, dtype: DType, device: &Device) -> VarBuilder<'static> {
    VarBuilder::from_backend(Box::new(SeededVarMap { varmap: varmap.clone(), seed }), dtype, device.clone())
}

/// The generator of a model's dropout masks, shared by all its dropout layers (cloning shares it). Starts
/// from seed 0; [`Self::reseed`] restarts it.
#[derive(Clone, Debug)]
pub struct DropoutRng(Arc<Mutex<ChaCha8Rng>>);

impl Default for DropoutRng {
    fn default() -> Self {
        Self(Arc::new(Mutex::new(ChaCha8Rng::seed_from_u64(0))))
    }
}

impl DropoutRng {
    /// Restarts the sequence of masks from `seed`.
    pub fn reseed(&self, seed: u64) {
        *self.0.lock().unwrap_or_else(PoisonError::into_inner) = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Inverted dropout (as `candle_nn::ops::dropout`): each element zeroed with probability `p`, the rest
    /// scaled by 1 / (1 - p), the mask drawn from this generator.
    pub fn dropout(&self, x: &Tensor, p: f32) -> candle_core::Result<Tensor> {
        if !(0.0..1.0).contains(&p) {
            candle_core::bail!("dropout probability {p} is not in [0, 1)");
        }
        let scale = 1.0 / (1.0 - p);
        let mask: Vec<f32> = {
            let mut rng = self.0.lock().unwrap_or_else(PoisonError::into_inner);
            (0..x.elem_count()).map(|_| if rng.random::<f32>() >= p { scale } else { 0.0 }).collect()
        };
        x.mul(&Tensor::from_vec(mask, x.shape(), x.device())?.to_dtype(x.dtype())?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(varmap: &VarMap, name: &str) -> Vec<f32> {
        let data = varmap.data().lock().unwrap();
        data[name].as_tensor().flatten_all().unwrap().to_vec1().unwrap()
    }

    #[test]
    fn one_seed_draws_the_same_variables_in_any_order_and_another_seed_differs() {
        let init = Init::Uniform { lo: -0.5, up: 0.5 };
        let build = |seed: u64, names: &[&str]| {
            let varmap = VarMap::new();
            let vb = seeded_var_builder(&varmap, seed, DType::F32, &Device::Cpu);
            for name in names {
                vb.get_with_hints((3, 4), name, init).unwrap();
            }
            varmap
        };
        let a = build(7, &["a.weight", "b.weight"]);
        let b = build(7, &["b.weight", "a.weight"]);
        let c = build(8, &["a.weight", "b.weight"]);
        assert_eq!(values(&a, "a.weight"), values(&b, "a.weight"));
        assert_eq!(values(&a, "b.weight"), values(&b, "b.weight"));
        assert_ne!(values(&a, "a.weight"), values(&a, "b.weight"), "each name has its own stream");
        assert_ne!(values(&a, "a.weight"), values(&c, "a.weight"));
        assert!(values(&a, "a.weight").iter().all(|v| (-0.5..0.5).contains(v)));
    }

    #[test]
    fn draws_follow_the_requested_distributions() {
        let shape = Shape::from((64, 256));
        let mut rng = generator(1, "x");
        let stats = |v: &[f64]| {
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            (mean, (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt())
        };
        let (mean, sd) = stats(&draw(Init::Randn { mean: 2.0, stdev: 0.5 }, &shape, &mut rng));
        assert!((mean - 2.0).abs() < 0.02 && (sd - 0.5).abs() < 0.02, "{mean} {sd}");
        // Kaiming uniform with fan-in 256 and ReLU's gain sqrt(2): U(-b, b), b = sqrt(3) sqrt(2 / 256).
        let v = draw(candle_nn::init::DEFAULT_KAIMING_UNIFORM, &shape, &mut rng);
        let bound = 3f64.sqrt() * (2.0f64 / 256.0).sqrt();
        assert!(v.iter().all(|x| x.abs() <= bound));
        assert!((stats(&v).1 - bound / 3f64.sqrt()).abs() < 0.005);
        assert_eq!(draw(Init::Const(0.25), &Shape::from(3), &mut rng), vec![0.25; 3]);
    }

    #[test]
    fn dropout_masks_repeat_after_a_reseed_and_keep_the_mean() {
        let rng = DropoutRng::default();
        let x = Tensor::ones((100, 100), DType::F32, &Device::Cpu).unwrap();
        rng.reseed(3);
        let a: Vec<f32> = rng.dropout(&x, 0.1).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = rng.dropout(&x, 0.1).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        rng.clone().reseed(3);
        let again: Vec<f32> = rng.dropout(&x, 0.1).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(a, again, "a clone shares the generator");
        assert_ne!(a, b);
        let dropped = a.iter().filter(|&&v| v == 0.0).count();
        assert!((800..1200).contains(&dropped), "{dropped} of 10000 dropped at p = 0.1");
        assert!(a.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.9).abs() < 1e-6));
        assert!(rng.dropout(&x, 1.0).is_err());
    }
}
