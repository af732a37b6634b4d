//! Obstructed areas (SPEC §2): axis-aligned squares in which a GU's links suffer extra loss.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// One obstructed square.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObstructedArea {
    /// Lower x edge (m).
    pub x_min_m: f64,
    /// Lower y edge (m).
    pub y_min_m: f64,
    /// Side (m).
    pub side_m: f64,
}

impl ObstructedArea {
    /// Whether the point (x, y) lies inside the square (edges included).
    #[inline]
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        x_m >= self.x_min_m
            && x_m <= self.x_min_m + self.side_m
            && y_m >= self.y_min_m
            && y_m <= self.y_min_m + self.side_m
    }

    /// A square of side `side_m` placed uniformly fully inside [0, X] × [0, Y].
    pub fn random<R: Rng + ?Sized>(rng: &mut R, side_m: f64, area_x_m: f64, area_y_m: f64) -> Self {
        Self {
            x_min_m: rng.random::<f64>() * (area_x_m - side_m),
            y_min_m: rng.random::<f64>() * (area_y_m - side_m),
            side_m,
        }
    }
}

/// Whether a GU at (x, y) is inside any of `areas`.
#[inline]
pub fn is_obstructed(areas: &[ObstructedArea], x_m: f64, y_m: f64) -> bool {
    areas.iter().any(|a| a.contains(x_m, y_m))
}
