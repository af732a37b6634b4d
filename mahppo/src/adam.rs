//! Adam on plain tensors, so its moments can be checkpointed (tch's optimiser keeps them out
//! of reach). The moments are single flat tensors over all parameters and the gradients are
//! gathered into one flat tensor per step: a handful of large ops instead of a dozen small ops
//! per parameter tensor, which matters because per-op overhead dominates at these sizes.

use tch::{Kind, Tensor};

/// Adam state for a fixed list of parameters.
#[derive(Debug)]
pub struct Adam {
    params: Vec<Tensor>,
    sizes: Vec<i64>,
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

impl Adam {
    /// Adam over `params` (in a fixed order: checkpoints rely on it).
    pub fn new(params: Vec<Tensor>, lr: f64, beta1: f64, beta2: f64, eps: f64) -> Self {
        let sizes: Vec<i64> = params.iter().map(Tensor::numel).map(|n| n as i64).collect();
        let total: i64 = sizes.iter().sum();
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

    /// Total number of parameter values.
    pub fn len(&self) -> i64 {
        self.sizes.iter().sum()
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Clears every parameter's gradient.
    pub fn zero_grad(&mut self) {
        for p in &self.params {
            let mut g = p.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
    }

    /// All gradients as one flat tensor (zeros for parameters without a gradient).
    fn flat_grad(&self) -> Tensor {
        let parts: Vec<Tensor> = self
            .params
            .iter()
            .map(|p| {
                let g = p.grad();
                if g.defined() {
                    g.view(-1)
                } else {
                    p.zeros_like().view(-1)
                }
            })
            .collect();
        Tensor::cat(&parts, 0)
    }

    /// One Adam step with bias correction, after clipping the global gradient L2 norm to
    /// `max_grad_norm` (0 = no clipping). Returns the norm before clipping.
    pub fn step(&mut self, max_grad_norm: f64) -> f64 {
        self.steps += 1;
        let t = self.steps as i32;
        let bias1 = 1.0 - self.beta1.powi(t);
        let bias2 = 1.0 - self.beta2.powi(t);
        tch::no_grad(|| {
            let mut g = self.flat_grad();
            let norm = g.norm().double_value(&[]);
            if max_grad_norm > 0.0 && norm > max_grad_norm {
                g *= max_grad_norm / (norm + 1e-6);
            }
            let _ = self
                .m
                .g_mul_scalar_(self.beta1)
                .g_add_(&(&g * (1.0 - self.beta1)));
            let _ = self
                .v
                .g_mul_scalar_(self.beta2)
                .g_add_(&(g.square() * (1.0 - self.beta2)));
            let update = (&self.m * (self.lr / bias1)) / ((&self.v / bias2).sqrt() + self.eps);
            let mut offset = 0;
            for (p, &n) in self.params.iter_mut().zip(&self.sizes) {
                let _ = p.g_sub_(&update.narrow(0, offset, n).view_as(p));
                offset += n;
            }
            norm
        })
    }
}
