//! Ground: a flat plane or height-field terrain (rough, slope, steps), deterministic per seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The ground under the robot. World z is up; the terrain surface passes through z = 0 at the
/// origin so that the named poses stand on it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Terrain {
    /// A flat plane at z = 0.
    Flat,
    /// Random rough terrain: uniform random heights on a grid of `resolution_m`, smoothed by one
    /// 3x3 box filter, scaled so that the peak deviation is `amplitude_m`, and faded to flat
    /// within 0.5 to 1 m of the origin so that the robot starts level.
    Rough {
        /// Peak height deviation, m (e.g. 0.03).
        amplitude_m: f64,
        /// Seed of the heights (ChaCha8).
        seed: u64,
        /// Side length of the square patch, m (default 20).
        #[serde(default = "default_size")]
        size_m: f64,
        /// Grid spacing, m (default 0.1).
        #[serde(default = "default_resolution")]
        resolution_m: f64,
    },
    /// A plane rising along +x with the given slope angle (flat for x < 1 m).
    Slope {
        /// Slope angle, rad.
        angle_rad: f64,
        /// Side length of the square patch, m (default 20).
        #[serde(default = "default_size")]
        size_m: f64,
    },
    /// Stairs rising along +x from x = 1 m.
    Steps {
        /// Step rise, m.
        height_m: f64,
        /// Step run, m.
        length_m: f64,
        /// Side length of the square patch, m (default 20).
        #[serde(default = "default_size")]
        size_m: f64,
    },
}

fn default_size() -> f64 {
    20.0
}

fn default_resolution() -> f64 {
    0.1
}

impl Terrain {
    /// Nominal height of the terrain surface at world `(x, y)`, m: exact for flat, slope and
    /// steps; rough terrain reports its mean, 0.
    pub fn height(&self, x: f64, _y: f64) -> f64 {
        match self {
            Terrain::Flat => 0.0,
            Terrain::Slope { angle_rad, .. } => (x - 1.0).max(0.0) * angle_rad.tan(),
            Terrain::Steps { height_m, length_m, .. } => {
                if x < 1.0 {
                    0.0
                } else {
                    (((x - 1.0) / length_m).floor() + 1.0) * height_m
                }
            }
            Terrain::Rough { .. } => 0.0,
        }
    }

    /// The height grid: `n x n` samples over the square `[-size/2, size/2]^2`, row index along
    /// world x, column index along world y. `None` for flat ground.
    pub fn grid(&self) -> Option<(usize, f64, Vec<f64>)> {
        let (size, res) = match self {
            Terrain::Flat => return None,
            Terrain::Rough { size_m, resolution_m, .. } => (*size_m, *resolution_m),
            Terrain::Slope { size_m, .. } => (*size_m, 0.05),
            Terrain::Steps { size_m, length_m, .. } => (*size_m, (length_m / 10.0).min(0.05)),
        };
        let n = ((size / res).round() as usize).max(2) + 1;
        let coord = |i: usize| -size / 2.0 + size * i as f64 / (n - 1) as f64;
        let mut h = vec![0.0; n * n];
        match self {
            Terrain::Rough { amplitude_m, seed, .. } => {
                let mut rng = ChaCha8Rng::seed_from_u64(*seed);
                let raw: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..=1.0) * amplitude_m).collect();
                // One 3x3 box filter pass (bumps a few cells wide), then scaled to the amplitude.
                for i in 0..n {
                    for j in 0..n {
                        let (mut sum, mut count) = (0.0, 0.0);
                        for di in -1i64..=1 {
                            for dj in -1i64..=1 {
                                let (a, b) = (i as i64 + di, j as i64 + dj);
                                if a >= 0 && b >= 0 && (a as usize) < n && (b as usize) < n {
                                    sum += raw[a as usize * n + b as usize];
                                    count += 1.0;
                                }
                            }
                        }
                        let (x, y) = (coord(i), coord(j));
                        let r = (x * x + y * y).sqrt();
                        let fade = ((r - 0.5) / 0.5).clamp(0.0, 1.0);
                        h[i * n + j] = sum / count * fade;
                    }
                }
                let peak = h.iter().fold(0.0f64, |a, b| a.max(b.abs()));
                if peak > 0.0 {
                    for x in &mut h {
                        *x *= amplitude_m / peak;
                    }
                }
            }
            _ => {
                for i in 0..n {
                    for j in 0..n {
                        h[i * n + j] = self.height(coord(i), coord(j));
                    }
                }
            }
        }
        Some((n, size, h))
    }
}
