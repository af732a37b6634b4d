//! Adam on plain tensors, so its moments can be checkpointed (tch's optimiser keeps them out
//! of reach). The moments are single flat tensors over all parameters in order.
//!
//! The step runs in one pass of plain Rust over each parameter's values, gradient and moments
//! (gradient clipping, both moment updates, the bias-corrected step and clearing the gradient
//! for the next backward). Done as libtorch ops it took a dozen full-size temporaries and about
//! a hundred small ops per step, a quarter of a minibatch step at the paper's sizes; here it
//! is a few hundred microseconds.

use tch::{Kind, Tensor};

/// Adam state for a fixed list of parameters.
#[derive(Debug)]
pub struct Adam {
    params: Vec<Tensor>,
    sizes: Vec<usize>,
    /// First moments, flat over all parameters in order.
    pub m: Tensor,
    /// Second moments, flat over all parameters in order.
    pub v: Tensor,
    /// Steps taken.
    pub steps: u64,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

/// What [`Adam::snapshot`] copied.
#[derive(Debug)]
pub struct AdamSnapshot {
    params: Vec<Tensor>,
    m: Tensor,
    v: Tensor,
    steps: u64,
    lr: f64,
}

/// The values of a contiguous f32 CPU tensor, to update in place.
///
/// # Safety
/// Other handles may share the storage (`shallow_clone`, `grad()`): none of them may be read,
/// written or used by a libtorch op while the returned slice is alive.
unsafe fn values_mut(t: &mut Tensor) -> &mut [f32] {
    assert!(
        t.kind() == Kind::Float && t.is_contiguous() && t.device() == tch::Device::Cpu,
        "Adam works on contiguous f32 CPU tensors"
    );
    let n = t.numel();
    if n == 0 {
        return &mut [];
    }
    // SAFETY: a contiguous f32 tensor of `n` elements starts at `data_ptr`; exclusivity is
    // the caller's promise.
    unsafe { std::slice::from_raw_parts_mut(t.data_ptr().cast::<f32>(), n) }
}

/// Σ x² in f64, in eight independent lanes so the loop vectorises (one running sum is
/// bound by the latency of each addition).
fn sum_of_squares(x: &[f32]) -> f64 {
    let mut lanes = [0.0f64; 8];
    let chunks = x.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for (l, &v) in lanes.iter_mut().zip(c) {
            *l += f64::from(v) * f64::from(v);
        }
    }
    lanes.iter().sum::<f64>()
        + tail
            .iter()
            .map(|&v| f64::from(v) * f64::from(v))
            .sum::<f64>()
}

impl Adam {
    /// Adam over `params` (in a fixed order: checkpoints rely on it).
    pub fn new(params: Vec<Tensor>, lr: f64, beta1: f64, beta2: f64, eps: f64) -> Self {
        let sizes: Vec<usize> = params.iter().map(Tensor::numel).collect();
        let total = sizes.iter().sum::<usize>() as i64;
        let zeros = || Tensor::zeros([total], (Kind::Float, tch::Device::Cpu));
        Self {
            m: zeros(),
            v: zeros(),
            params,
            sizes,
            steps: 0,
            lr,
            beta1,
            beta2,
            eps,
        }
    }

    /// Sets the learning rate of the next steps (a schedule's value).
    pub fn set_learning_rate(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// Total number of parameter values.
    pub fn len(&self) -> i64 {
        self.sizes.iter().sum::<usize>() as i64
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A copy of everything a step changes: the parameters' values, both moments, the step
    /// count and the learning rate, so an update abandoned part-way can be undone.
    pub fn snapshot(&self) -> AdamSnapshot {
        tch::no_grad(|| AdamSnapshot {
            params: self.params.iter().map(Tensor::copy).collect(),
            m: self.m.copy(),
            v: self.v.copy(),
            steps: self.steps,
            lr: self.lr,
        })
    }

    /// Puts the parameters and the optimiser back as they were at `snapshot`, with no
    /// gradient pending.
    pub fn restore(&mut self, snapshot: &AdamSnapshot) {
        tch::no_grad(|| {
            for (p, saved) in self.params.iter_mut().zip(&snapshot.params) {
                p.copy_(saved);
            }
            self.m.copy_(&snapshot.m);
            self.v.copy_(&snapshot.v);
        });
        self.steps = snapshot.steps;
        self.lr = snapshot.lr;
        self.zero_grad();
    }

    /// Clears every parameter's gradient. [`Adam::step`] leaves them cleared too, so this is
    /// only needed before the first backward after gradients were accumulated elsewhere.
    pub fn zero_grad(&mut self) {
        for p in &self.params {
            let mut g = p.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
    }

    /// One Adam step with bias correction, after clipping the global gradient L2 norm to
    /// `max_grad_norm` (0 = no clipping); a parameter without a gradient counts as zero
    /// gradient. Clears the gradients afterwards, ready for the next backward. Returns the
    /// norm before clipping.
    pub fn step(&mut self, max_grad_norm: f64) -> f64 {
        self.steps += 1;
        let t = self.steps as i32;
        let bias1 = 1.0 - self.beta1.powi(t);
        let bias2 = 1.0 - self.beta2.powi(t);
        let mut grads: Vec<Tensor> = self.params.iter().map(Tensor::grad).collect();
        for (g, p) in grads.iter().zip(&self.params) {
            assert!(
                !g.defined() || g.size() == p.size(),
                "a gradient has the shape of its parameter"
            );
        }

        let norm = grads
            .iter_mut()
            .filter(|g| g.defined())
            .map(|g| {
                // SAFETY: read only, no op runs on the gradient meanwhile.
                sum_of_squares(unsafe { values_mut(g) })
            })
            .sum::<f64>()
            .sqrt();
        let scale = if max_grad_norm > 0.0 && norm > max_grad_norm {
            (max_grad_norm / (norm + 1e-6)) as f32
        } else {
            1.0
        };

        let (b1, b2) = (self.beta1 as f32, self.beta2 as f32);
        let (one_b1, one_b2) = ((1.0 - self.beta1) as f32, (1.0 - self.beta2) as f32);
        let step_size = (self.lr / bias1) as f32;
        let inv_bias2 = (1.0 / bias2) as f32;
        let eps = self.eps as f32;
        // SAFETY: m and v are distinct flat tensors nobody else touches during the step.
        let (m_all, v_all) = unsafe { (values_mut(&mut self.m), values_mut(&mut self.v)) };
        let mut offset = 0;
        for ((p, g), &n) in self.params.iter_mut().zip(&mut grads).zip(&self.sizes) {
            let m = &mut m_all[offset..offset + n];
            let v = &mut v_all[offset..offset + n];
            offset += n;
            // SAFETY: parameter and gradient are distinct storages; no autograd graph is
            // alive (the step runs after backward), so writing in place is invisible to it.
            let p = unsafe { values_mut(p) };
            let mut zero_grad = vec![0.0; if g.defined() { 0 } else { n }];
            let g = if g.defined() {
                // SAFETY: as above.
                unsafe { values_mut(g) }
            } else {
                &mut zero_grad[..]
            };
            for (((p, g), m), v) in p.iter_mut().zip(g.iter_mut()).zip(m).zip(v) {
                let gi = *g * scale;
                *m = b1 * *m + one_b1 * gi;
                *v = b2 * *v + one_b2 * (gi * gi);
                *p -= step_size * *m / ((*v * inv_bias2).sqrt() + eps);
                *g = 0.0;
            }
        }
        norm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adam written out in f64 from Kingma & Ba (Algorithm 1) with global-norm clipping.
    fn reference(
        params: &mut [Vec<f64>],
        grads_per_step: &[Vec<Vec<f64>>],
        lr: f64,
        (b1, b2, eps): (f64, f64, f64),
        max_norm: f64,
    ) {
        let mut m: Vec<Vec<f64>> = params.iter().map(|p| vec![0.0; p.len()]).collect();
        let mut v = m.clone();
        for (t, grads) in grads_per_step.iter().enumerate() {
            let t = t as i32 + 1;
            let norm = grads.iter().flatten().map(|g| g * g).sum::<f64>().sqrt();
            let scale = if norm > max_norm {
                max_norm / (norm + 1e-6)
            } else {
                1.0
            };
            for (i, p) in params.iter_mut().enumerate() {
                for j in 0..p.len() {
                    let g = grads[i][j] * scale;
                    m[i][j] = b1 * m[i][j] + (1.0 - b1) * g;
                    v[i][j] = b2 * v[i][j] + (1.0 - b2) * g * g;
                    let m_hat = m[i][j] / (1.0 - b1.powi(t));
                    let v_hat = v[i][j] / (1.0 - b2.powi(t));
                    p[j] -= lr * m_hat / (v_hat.sqrt() + eps);
                }
            }
        }
    }

    #[test]
    fn matches_the_textbook_update_with_clipping_and_clears_gradients() {
        let init = [vec![0.5, -1.0, 2.0, 0.25], vec![-0.3, 0.7]];
        let params: Vec<Tensor> = init
            .iter()
            .map(|p| {
                let v: Vec<f32> = p.iter().map(|&x| x as f32).collect();
                Tensor::from_slice(&v).set_requires_grad(true)
            })
            .collect();
        let mut adam = Adam::new(
            params.iter().map(Tensor::shallow_clone).collect(),
            0.1,
            0.9,
            0.999,
            1e-8,
        );
        // Loss Σ c_ij p_ij² with per-step coefficients: gradients 2 c p, norms large enough
        // on the first step to be clipped at 1.0.
        let coefs = [[3.0, 1.0], [0.2, -0.5], [1.0, 2.0]];
        let mut expected: Vec<Vec<f64>> = init.to_vec();
        let mut grads_per_step = Vec::new();
        let mut norms = Vec::new();
        for c in coefs {
            // Gradients at the current (reference) values, which track the tensors.
            grads_per_step.push(
                expected
                    .iter()
                    .zip(c)
                    .map(|(p, ci)| p.iter().map(|x| 2.0 * ci * x).collect())
                    .collect::<Vec<Vec<f64>>>(),
            );
            let loss = params
                .iter()
                .zip(c)
                .map(|(p, ci)| (p.square() * ci).sum(Kind::Float))
                .fold(Tensor::from(0.0f32), |a, b| a + b);
            loss.backward();
            norms.push(adam.step(1.0));
            for p in &params {
                assert!(
                    p.grad().abs().max().double_value(&[]) == 0.0,
                    "step clears the gradients"
                );
            }
            expected = init.to_vec();
            reference(&mut expected, &grads_per_step, 0.1, (0.9, 0.999, 1e-8), 1.0);
            for (p, e) in params.iter().zip(&expected) {
                let got = Vec::<f32>::try_from(p.detach()).unwrap();
                for (g, e) in got.iter().zip(e) {
                    assert!((f64::from(*g) - e).abs() < 1e-5, "{got:?} vs {e:?}");
                }
            }
        }
        assert!(norms[0] > 1.0, "the first step is clipped: {norms:?}");
        assert_eq!(adam.steps, 3);
    }
}
