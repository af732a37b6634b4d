//! Parameters as one flat `f32` buffer plus a named layout, for the transport and checkpoints.

use tch::nn::VarStore;
use tch::Tensor;

/// The named shapes of a network's parameters, in buffer order (sorted by name).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WeightsLayout {
    /// (name, shape) in buffer order.
    pub entries: Vec<(String, Vec<i64>)>,
}

/// Weights that do not fit the network.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    /// Another network (other sizes, algorithm or scenario).
    #[error("weights layout hash {actual:#018x} does not match this network's {expected:#018x} (another algorithm, network size or scenario)")]
    Hash {
        /// This network's.
        expected: u64,
        /// The weights'.
        actual: u64,
    },
    /// The buffer has the wrong length.
    #[error("weights buffer has {actual} values, the layout needs {expected}")]
    Length {
        /// Needed.
        expected: usize,
        /// Given.
        actual: usize,
    },
}

impl WeightsLayout {
    /// The layout of every variable in `vs`.
    pub fn of(vs: &VarStore) -> Self {
        let mut entries: Vec<(String, Vec<i64>)> = vs
            .variables()
            .into_iter()
            .map(|(name, t)| (name, t.size()))
            .collect();
        entries.sort();
        Self { entries }
    }

    /// Total number of values.
    pub fn len(&self) -> usize {
        self.entries
            .iter()
            .map(|(_, s)| s.iter().product::<i64>() as usize)
            .sum()
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// FNV-1a hash (the `fnv` crate's) of names and shapes: equal hashes mean interchangeable
    /// weights.
    pub fn hash(&self) -> u64 {
        use std::hash::Hasher;
        let mut h = fnv::FnvHasher::default();
        for (name, shape) in &self.entries {
            h.write(name.as_bytes());
            h.write(&[0]);
            for d in shape {
                h.write(&d.to_le_bytes());
            }
        }
        h.finish()
    }
}

/// The variables of `vs` in layout order (shallow: they share storage with `vs`).
pub(crate) fn ordered(vs: &VarStore, layout: &WeightsLayout) -> Vec<Tensor> {
    let vars = vs.variables();
    layout
        .entries
        .iter()
        .map(|(name, _)| vars[name].shallow_clone())
        .collect()
}

/// All parameters of `vs` as one flat buffer in layout order.
pub fn export(vs: &VarStore, layout: &WeightsLayout) -> Vec<f32> {
    let mut out = Vec::with_capacity(layout.len());
    for t in ordered(vs, layout) {
        let v: Vec<f32> = Vec::try_from(t.detach().contiguous().view(-1)).expect("f32 parameters");
        out.extend_from_slice(&v);
    }
    out
}

/// Loads a flat buffer made by [`export`] for a network with layout hash `hash`.
pub fn import(
    vs: &VarStore,
    layout: &WeightsLayout,
    hash: u64,
    values: &[f32],
) -> Result<(), LayoutError> {
    if hash != layout.hash() {
        return Err(LayoutError::Hash {
            expected: layout.hash(),
            actual: hash,
        });
    }
    if values.len() != layout.len() {
        return Err(LayoutError::Length {
            expected: layout.len(),
            actual: values.len(),
        });
    }
    let mut offset = 0;
    tch::no_grad(|| {
        for (t, (_, shape)) in ordered(vs, layout).iter_mut().zip(&layout.entries) {
            let n = shape.iter().product::<i64>() as usize;
            t.copy_(&Tensor::from_slice(&values[offset..offset + n]).view(shape.as_slice()));
            offset += n;
        }
    });
    Ok(())
}
