//! Multi-layer perceptrons on flat f32 parameter vectors.
//!
//! An [`Mlp`] is a stack of dense layers `a_{l+1} = f_l(a_l·W_lᵀ + b_l)` with
//! `W_l` stored row-major as `[out, in]` and `b_l` as `[out]` — the layout of
//! PyTorch's `nn.Linear`, so the tensors load there unchanged. All parameters
//! live in ONE flat `Vec<f32>` (layer by layer, W then b), and so do the
//! gradients: Adam ([`super::Adam`]) and the soft target update
//! ([`super::soft_update`]) work on those flat slices.
//!
//! Batched forward/backward go through [`super::gemm()`] (matrixmultiply);
//! [`Mlp::forward_one`] is the daemon's per-tick path: batch 1, plain loops,
//! no allocation (buffers live in a preallocated [`Scratch`]).
//!
//! Invariants: `dims.len() == acts.len() + 1`; `params.len() ==
//! Σ_l (dims[l]·dims[l+1] + dims[l+1])`.

use driftguard_sitl::rng::{self, Rng};

use super::NnError;
use super::gemm::{Op, check_len, gemm};

/// Element-wise activation of a layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// max(0, z).
    Relu,
    /// tanh(z) (the actor's bounded output).
    Tanh,
    /// z (the critic's value output).
    Identity,
}

impl Activation {
    #[inline]
    fn apply(self, z: f32) -> f32 {
        match self {
            Self::Relu => z.max(0.0),
            Self::Tanh => z.tanh(),
            Self::Identity => z,
        }
    }

    /// Derivative expressed through the activation's output `a = f(z)`.
    #[inline]
    fn derivative_from_output(self, a: f32) -> f32 {
        match self {
            Self::Relu => {
                if a > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Self::Tanh => 1.0 - a * a,
            Self::Identity => 1.0,
        }
    }

    /// Stable lowercase name (used in model metadata).
    pub fn name(self) -> &'static str {
        match self {
            Self::Relu => "relu",
            Self::Tanh => "tanh",
            Self::Identity => "identity",
        }
    }
}

/// A dense feed-forward network with its parameters in one flat vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    dims: Vec<usize>,
    acts: Vec<Activation>,
    params: Vec<f32>,
    /// Start of layer l's W in `params`; its b follows W.
    offsets: Vec<usize>,
}

/// Activations kept by a batched forward pass for the backward pass.
#[derive(Debug, Clone, Default)]
pub struct Cache {
    batch: usize,
    /// `a[0]` is the input, `a[l+1]` the output of layer l (post-activation).
    a: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_prev: Vec<f32>,
}

impl Cache {
    /// The network output of the last [`Mlp::forward`] (`batch × out`).
    pub fn output(&self) -> &[f32] {
        self.a.last().map_or(&[], Vec::as_slice)
    }
}

/// Preallocated buffers for the allocation-free batch-1 forward.
#[derive(Debug, Clone)]
pub struct Scratch {
    x: Vec<f32>,
    y: Vec<f32>,
}

impl Mlp {
    /// A network with the given layer widths and activations, parameters zero.
    ///
    /// # Errors
    /// [`NnError::Architecture`] if `dims.len() != acts.len() + 1`, there are
    /// no layers, or a width is zero.
    pub fn zeros(dims: &[usize], acts: &[Activation]) -> Result<Self, NnError> {
        if dims.len() < 2 || dims.len() != acts.len() + 1 || dims.contains(&0) {
            return Err(NnError::Architecture {
                dims: dims.to_vec(),
                layers: acts.len(),
            });
        }
        let mut offsets = Vec::with_capacity(acts.len());
        let mut n = 0;
        for l in 0..acts.len() {
            offsets.push(n);
            n += dims[l] * dims[l + 1] + dims[l + 1];
        }
        Ok(Self {
            dims: dims.to_vec(),
            acts: acts.to_vec(),
            params: vec![0.0; n],
            offsets,
        })
    }

    /// A network initialised like PyTorch's `nn.Linear` (W, b ~ U(±1/√in)),
    /// except that the last layer is drawn from U(±`last_bound`) as in the
    /// DDPG paper (Lillicrap et al. 2016, §7: ±3e-3), so initial outputs are
    /// near zero.
    ///
    /// # Errors
    /// As [`Mlp::zeros`].
    pub fn init(
        dims: &[usize],
        acts: &[Activation],
        last_bound: f32,
        rng: &mut Rng,
    ) -> Result<Self, NnError> {
        let mut net = Self::zeros(dims, acts)?;
        let n_layers = net.acts.len();
        for (l, &fan_in) in dims.iter().take(n_layers).enumerate() {
            let bound = if l + 1 == n_layers {
                f64::from(last_bound)
            } else {
                1.0 / (fan_in as f64).sqrt()
            };
            let (start, end) = net.layer_range(l);
            for p in &mut net.params[start..end] {
                *p = rng::uniform_in(rng, -bound, bound) as f32;
            }
        }
        Ok(net)
    }

    fn layer_range(&self, l: usize) -> (usize, usize) {
        let start = self.offsets[l];
        (
            start,
            start + self.dims[l] * self.dims[l + 1] + self.dims[l + 1],
        )
    }

    /// Layer widths, input first.
    pub fn dims(&self) -> &[usize] {
        &self.dims
    }

    /// Activations, one per layer.
    pub fn activations(&self) -> &[Activation] {
        &self.acts
    }

    /// Number of layers.
    pub fn n_layers(&self) -> usize {
        self.acts.len()
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.dims[0]
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.dims[self.dims.len() - 1]
    }

    /// All parameters, flat.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// All parameters, flat, mutable.
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Number of parameters.
    pub fn n_params(&self) -> usize {
        self.params.len()
    }

    /// Layer l's weight (`[out, in]` row-major) and bias (`[out]`).
    pub fn layer(&self, l: usize) -> (&[f32], &[f32]) {
        let start = self.offsets[l];
        let nw = self.dims[l] * self.dims[l + 1];
        let w = &self.params[start..start + nw];
        let b = &self.params[start + nw..start + nw + self.dims[l + 1]];
        (w, b)
    }

    /// Overwrite layer l's weight and bias.
    ///
    /// # Errors
    /// [`NnError::Shape`] if a length differs from the layer's.
    pub fn set_layer(&mut self, l: usize, w: &[f32], b: &[f32]) -> Result<(), NnError> {
        let start = self.offsets[l];
        let nw = self.dims[l] * self.dims[l + 1];
        check_len("layer weight", w.len(), nw)?;
        check_len("layer bias", b.len(), self.dims[l + 1])?;
        self.params[start..start + nw].copy_from_slice(w);
        self.params[start + nw..start + nw + self.dims[l + 1]].copy_from_slice(b);
        Ok(())
    }

    /// Batched forward pass of `batch` rows of `x` (`batch × in`, row-major);
    /// the activations stay in `cache` for [`Mlp::backward`], and the output
    /// (`batch × out`) is returned.
    ///
    /// # Errors
    /// [`NnError::Shape`] if `x.len() != batch · in`.
    pub fn forward<'c>(
        &self,
        x: &[f32],
        batch: usize,
        cache: &'c mut Cache,
    ) -> Result<&'c [f32], NnError> {
        check_len("mlp input", x.len(), batch * self.in_dim())?;
        cache.batch = batch;
        cache.a.resize_with(self.dims.len(), Vec::new);
        cache.a[0].clear();
        cache.a[0].extend_from_slice(x);
        for l in 0..self.acts.len() {
            let (n_in, n_out) = (self.dims[l], self.dims[l + 1]);
            let (w, b) = self.layer(l);
            let (head, tail) = cache.a.split_at_mut(l + 1);
            let input = &head[l];
            let out = &mut tail[0];
            out.resize(batch * n_out, 0.0);
            // Bias first, then Z ← X·Wᵀ + 1·Z.
            for row in out.chunks_exact_mut(n_out) {
                row.copy_from_slice(b);
            }
            gemm(batch, n_in, n_out, 1.0, input, Op::N, w, Op::T, 1.0, out)?;
            let act = self.acts[l];
            for z in out.iter_mut() {
                *z = act.apply(*z);
            }
        }
        Ok(cache.output())
    }

    /// Backward pass through the activations of the last [`Mlp::forward`]:
    /// given `d_out = ∂L/∂output` (`batch × out`), writes `∂L/∂params` into
    /// `grads` (overwritten, same layout as [`Mlp::params`]) and, if given,
    /// `∂L/∂input` into `d_input` (`batch × in`).
    ///
    /// # Errors
    /// [`NnError::Shape`] if a length does not match the cached batch.
    pub fn backward(
        &self,
        cache: &mut Cache,
        d_out: &[f32],
        grads: &mut [f32],
        mut d_input: Option<&mut [f32]>,
    ) -> Result<(), NnError> {
        let batch = cache.batch;
        check_len("mlp cache", cache.a.len(), self.dims.len())?;
        check_len("mlp d_out", d_out.len(), batch * self.out_dim())?;
        check_len("mlp grads", grads.len(), self.params.len())?;
        if let Some(d) = d_input.as_deref() {
            check_len("mlp d_input", d.len(), batch * self.in_dim())?;
        }
        let Cache {
            a,
            delta,
            delta_prev,
            ..
        } = cache;
        delta.clear();
        delta.extend_from_slice(d_out);
        for l in (0..self.acts.len()).rev() {
            let (n_in, n_out) = (self.dims[l], self.dims[l + 1]);
            let act = self.acts[l];
            // dZ = dA ⊙ f'(a).
            for (d, &y) in delta.iter_mut().zip(&a[l + 1]) {
                *d *= act.derivative_from_output(y);
            }
            let start = self.offsets[l];
            let nw = n_in * n_out;
            let (gw, rest) = grads[start..].split_at_mut(nw);
            let gb = &mut rest[..n_out];
            // dW = dZᵀ·A_l  ([out, batch]·[batch, in]).
            gemm(n_out, batch, n_in, 1.0, delta, Op::T, &a[l], Op::N, 0.0, gw)?;
            // db = Σ_rows dZ.
            gb.fill(0.0);
            for row in delta.chunks_exact(n_out) {
                for (g, d) in gb.iter_mut().zip(row) {
                    *g += d;
                }
            }
            if l > 0 || d_input.is_some() {
                let (w, _) = self.layer(l);
                // dA_l = dZ·W  ([batch, out]·[out, in]).
                let target: &mut [f32] = if l == 0 {
                    match d_input.as_deref_mut() {
                        Some(d) => d,
                        None => break,
                    }
                } else {
                    delta_prev.resize(batch * n_in, 0.0);
                    delta_prev
                };
                gemm(batch, n_out, n_in, 1.0, delta, Op::N, w, Op::N, 0.0, target)?;
                if l > 0 {
                    std::mem::swap(delta, delta_prev);
                }
            }
        }
        Ok(())
    }

    /// Buffers for [`Mlp::forward_one`], sized for this network.
    pub fn scratch(&self) -> Scratch {
        let w = self.dims.iter().copied().max().unwrap_or(0);
        Scratch {
            x: vec![0.0; w],
            y: vec![0.0; w],
        }
    }

    /// Batch-1 forward with no allocation: plain dot products, buffers from
    /// `scratch` (made by [`Mlp::scratch`] for this network or a wider one).
    /// Returns the output (`out` values), borrowed from `scratch`.
    ///
    /// # Errors
    /// [`NnError::Shape`] if `x.len() != in` or `scratch` is too small.
    pub fn forward_one<'s>(
        &self,
        x: &[f32],
        scratch: &'s mut Scratch,
    ) -> Result<&'s [f32], NnError> {
        check_len("mlp input", x.len(), self.in_dim())?;
        let w_max = self.dims.iter().copied().max().unwrap_or(0);
        if scratch.x.len() < w_max || scratch.y.len() < w_max {
            return Err(NnError::Shape {
                what: "mlp scratch",
                got: scratch.x.len().min(scratch.y.len()),
                want: w_max,
            });
        }
        scratch.x[..x.len()].copy_from_slice(x);
        for l in 0..self.acts.len() {
            let (n_in, n_out) = (self.dims[l], self.dims[l + 1]);
            let (w, b) = self.layer(l);
            let act = self.acts[l];
            let input = &scratch.x[..n_in];
            for ((y, row), &bias) in scratch.y[..n_out]
                .iter_mut()
                .zip(w.chunks_exact(n_in))
                .zip(b)
            {
                *y = act.apply(bias + dot(row, input));
            }
            std::mem::swap(&mut scratch.x, &mut scratch.y);
        }
        Ok(&scratch.x[..self.out_dim()])
    }
}

/// Dot product with eight independent partial sums (a fixed summation order,
/// so deterministic, and one the compiler can vectorise).
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut tail = 0.0f32;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn randn(n: usize, rng: &mut Rng) -> Vec<f32> {
        (0..n).map(|_| rng::gaussian(rng) as f32).collect()
    }

    /// L = Σ c ⊙ f(x) for fixed random c: ∂L/∂out = c.
    fn loss(net: &Mlp, x: &[f32], batch: usize, c: &[f32]) -> f64 {
        let mut cache = Cache::default();
        let y = net.forward(x, batch, &mut cache).unwrap();
        y.iter()
            .zip(c)
            .map(|(a, b)| f64::from(*a) * f64::from(*b))
            .sum()
    }

    /// Central difference of `f` at step `h`; `None` when the forward and
    /// backward one-sided differences disagree, i.e. a ReLU kink lies inside
    /// the stencil (the derivative is then undefined there, not wrong).
    pub(crate) fn central_difference(f: impl Fn(f32) -> f64, h: f32) -> Option<f64> {
        let (fp, f0, fm) = (f(h), f(0.0), f(-h));
        let h = f64::from(h);
        let forward = (fp - f0) / h;
        let backward = (f0 - fm) / h;
        let central = (fp - fm) / (2.0 * h);
        ((forward - backward).abs() <= 3e-3 * (1.0 + central.abs())).then_some(central)
    }

    /// Error of a backprop gradient against a finite difference, relative
    /// with an absolute floor of 1e-3: f32 forward passes and ReLU kinks
    /// just outside the stencil leave errors of a few 1e-4 on tiny entries.
    pub(crate) fn rel_err(fd: f64, bp: f32) -> f64 {
        let bp = f64::from(bp);
        (fd - bp).abs() / (0.1 + fd.abs().max(bp.abs()))
    }

    /// Central finite differences on every parameter and input (f32
    /// networks, step 1e-3), relative tolerance 1 %; stencils that straddle a
    /// ReLU kink are skipped, at most 10 % of them.
    pub(crate) fn check_gradients(dims: &[usize], acts: &[Activation], seed: u64) {
        let mut rng = rng::seeded(seed);
        let net = Mlp::init(dims, acts, 0.5, &mut rng).unwrap();
        let batch = 4;
        let x = randn(batch * dims[0], &mut rng);
        let c = randn(batch * net.out_dim(), &mut rng);
        let mut cache = Cache::default();
        net.forward(&x, batch, &mut cache).unwrap();
        let mut grads = vec![0.0; net.n_params()];
        let mut dx = vec![0.0; x.len()];
        net.backward(&mut cache, &c, &mut grads, Some(&mut dx))
            .unwrap();
        let h = 1e-3f32;
        let mut skipped = 0;
        for (i, &g) in grads.iter().enumerate() {
            let f = |d: f32| {
                let mut p = net.clone();
                p.params_mut()[i] += d;
                loss(&p, &x, batch, &c)
            };
            match central_difference(f, h) {
                Some(fd) => assert!(
                    rel_err(fd, g) < 0.01,
                    "{dims:?} param {i}: fd {fd} vs backprop {g}"
                ),
                None => skipped += 1,
            }
        }
        for i in 0..x.len() {
            let f = |d: f32| {
                let mut xp = x.clone();
                xp[i] += d;
                loss(&net, &xp, batch, &c)
            };
            match central_difference(f, h) {
                Some(fd) => assert!(
                    rel_err(fd, dx[i]) < 0.01,
                    "{dims:?} input {i}: fd {fd} vs backprop {}",
                    dx[i]
                ),
                None => skipped += 1,
            }
        }
        assert!(
            skipped * 10 <= net.n_params() + x.len(),
            "{skipped} kinked stencils"
        );
    }

    #[test]
    fn gradient_check_dense_relu() {
        check_gradients(&[7, 6], &[Activation::Relu], 11);
    }

    #[test]
    fn gradient_check_dense_tanh() {
        check_gradients(&[7, 6], &[Activation::Tanh], 12);
    }

    #[test]
    fn gradient_check_dense_identity() {
        check_gradients(&[7, 6], &[Activation::Identity], 13);
    }

    #[test]
    fn gradient_check_actor_shape() {
        check_gradients(
            &[9, 16, 16, 3],
            &[Activation::Relu, Activation::Relu, Activation::Tanh],
            14,
        );
    }

    #[test]
    fn gradient_check_smooth_deep_net() {
        // No kinks anywhere: every stencil is used.
        check_gradients(
            &[12, 16, 16, 2],
            &[Activation::Tanh, Activation::Tanh, Activation::Identity],
            16,
        );
    }

    #[test]
    fn gradient_check_critic_shape() {
        check_gradients(
            &[12, 16, 16, 1],
            &[Activation::Relu, Activation::Relu, Activation::Identity],
            17,
        );
    }

    #[test]
    fn a_wrong_gradient_is_caught() {
        // The check must be able to fail: perturb one backprop weight.
        let mut rng = rng::seeded(3);
        let net = Mlp::init(&[5, 4], &[Activation::Tanh], 0.5, &mut rng).unwrap();
        let x = randn(5, &mut rng);
        let c = randn(4, &mut rng);
        let mut cache = Cache::default();
        net.forward(&x, 1, &mut cache).unwrap();
        let mut g = vec![0.0; net.n_params()];
        net.backward(&mut cache, &c, &mut g, None).unwrap();
        let h = 1e-2f32;
        let mut p = net.clone();
        p.params_mut()[0] += h;
        let lp = loss(&p, &x, 1, &c);
        p.params_mut()[0] -= 2.0 * h;
        let lm = loss(&p, &x, 1, &c);
        let fd = (lp - lm) / (2.0 * f64::from(h));
        assert!((fd - f64::from(g[0])).abs() < 1e-3);
        assert!((fd - f64::from(g[0] * 1.1)).abs() > 1e-4 * fd.abs());
    }

    #[test]
    fn forward_one_matches_batched_forward() {
        let mut rng = rng::seeded(21);
        let net = Mlp::init(
            &[9, 64, 64, 3],
            &[Activation::Relu, Activation::Relu, Activation::Tanh],
            0.5,
            &mut rng,
        )
        .unwrap();
        let x = randn(9 * 8, &mut rng);
        let mut cache = Cache::default();
        let y = net.forward(&x, 8, &mut cache).unwrap().to_vec();
        let mut s = net.scratch();
        for r in 0..8 {
            let y1 = net.forward_one(&x[r * 9..(r + 1) * 9], &mut s).unwrap();
            for (a, b) in y1.iter().zip(&y[r * 3..(r + 1) * 3]) {
                assert!((a - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn architecture_errors() {
        assert!(matches!(
            Mlp::zeros(&[3], &[]),
            Err(NnError::Architecture { .. })
        ));
        assert!(matches!(
            Mlp::zeros(&[3, 0, 1], &[Activation::Relu, Activation::Identity]),
            Err(NnError::Architecture { .. })
        ));
        let net = Mlp::zeros(&[3, 2], &[Activation::Relu]).unwrap();
        assert_eq!(net.n_params(), 8);
        let mut s = net.scratch();
        assert!(matches!(
            net.forward_one(&[1.0, 2.0], &mut s),
            Err(NnError::Shape { .. })
        ));
    }
}
