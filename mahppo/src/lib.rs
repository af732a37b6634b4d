//! MAHPPO-AM.
#![deny(missing_docs)]

/// Smoke.
pub fn smoke() -> f64 {
    let t = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
    t.sum(tch::Kind::Float).double_value(&[])
}

#[cfg(test)]
mod tests {
    #[test]
    fn smoke() {
        assert_eq!(super::smoke(), 6.0);
    }
}
