//! Terrain: a flat plane, or a height field of sub-terrains in the manner of legged_gym /
//! IsaacLab rough terrain — a grid of tiles whose rows are difficulty levels and whose
//! columns are terrain types (random roughness, pyramid slopes, stairs up and down, discrete
//! obstacles), each with a flat platform at its centre where worlds spawn.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The kind of ground.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TerrainKind {
    Flat,
    Rough,
}

impl std::str::FromStr for TerrainKind {
    type Err = util::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "flat" => Ok(Self::Flat),
            "rough" => Ok(Self::Rough),
            _ => Err(util::UnknownName { what: "terrain", name: s.into(), choices: "flat, rough" }),
        }
    }
}

/// One sub-terrain type (a column of the grid).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TileType {
    Roughness,
    Slope,
    StairsUp,
    StairsDown,
    Obstacles,
}

const TILE_TYPES: [TileType; 5] =
    [TileType::Roughness, TileType::Slope, TileType::StairsUp, TileType::StairsDown, TileType::Obstacles];

/// Terrain generator settings; `Default` is flat ground. Sizes in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainConfig {
    pub kind: TerrainKind,
    /// Tile size along x and y.
    pub tile_size: f64,
    /// Difficulty levels (grid rows, along x).
    pub levels: usize,
    /// Tiles per level (grid columns, along y), shared out between the types by `proportions`.
    pub columns: usize,
    /// Height-field cell size.
    pub horizontal_scale: f64,
    /// Flat border around the grid.
    pub border: f64,
    /// Share of columns per type: roughness, slope, stairs up, stairs down, obstacles.
    pub proportions: [f64; 5],
    /// Amplitude of random roughness at the hardest level (uniform ± this).
    pub max_roughness: f64,
    /// Pyramid slope (rise over run) at the hardest level.
    pub max_slope: f64,
    /// Stair step height at difficulty 1 (the top level), `min_step_height` at difficulty 0;
    /// level ℓ has difficulty (ℓ + 1) / levels, so level 0's steps are already above the minimum.
    pub max_step_height: f64,
    pub min_step_height: f64,
    pub step_width: f64,
    /// Discrete obstacles: height at the hardest level, count per tile, size range.
    pub max_obstacle_height: f64,
    pub obstacles_per_tile: usize,
    pub obstacle_size: [f64; 2],
    /// Side of the flat square at each tile's centre.
    pub platform_size: f64,
    /// Seed of the generator.
    pub seed: u64,
    /// Rows of tiles beyond the last level, at the hardest level's difficulty, so that a
    /// world walking straight ahead from the top level stays on rough ground (the evaluation
    /// protocol's; training has none).
    #[serde(skip_serializing_if = "is_zero")]
    pub extra_levels: usize,
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

/// The types' names, in `proportions` order.
pub const TILE_TYPE_NAMES: [&str; 5] = ["roughness", "slope", "stairs up", "stairs down", "obstacles"];

impl TileType {
    /// Its place in `proportions` (and `TILE_TYPE_NAMES`).
    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        TILE_TYPE_NAMES[self.index()]
    }
}

impl Default for TerrainConfig {
    fn default() -> Self {
        Self {
            kind: TerrainKind::Flat,
            tile_size: 4.0,
            levels: 5,
            columns: 10,
            horizontal_scale: 0.05,
            border: 2.0,
            proportions: [0.2, 0.2, 0.2, 0.2, 0.2],
            max_roughness: 0.03,
            max_slope: 0.3,
            max_step_height: 0.08,
            min_step_height: 0.02,
            step_width: 0.3,
            max_obstacle_height: 0.08,
            obstacles_per_tile: 20,
            obstacle_size: [0.2, 0.5],
            platform_size: 1.0,
            seed: 1,
            extra_levels: 0,
        }
    }
}

impl TerrainConfig {
    /// Checks the settings; the message names the field.
    pub fn validate(&self) -> Result<(), crate::SimError> {
        let positive = [
            ("tile_size", self.tile_size),
            ("horizontal_scale", self.horizontal_scale),
            ("step_width", self.step_width),
            ("platform_size", self.platform_size),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::SimError::Config(format!("terrain.{name} = {v} must be > 0")));
            }
        }
        if self.levels == 0 || self.columns == 0 {
            return Err(crate::SimError::Config("terrain.levels and terrain.columns must be >= 1".into()));
        }
        if self.proportions.iter().any(|p| !(p.is_finite() && *p >= 0.0))
            || self.proportions.iter().sum::<f64>() <= 0.0
        {
            return Err(crate::SimError::Config(format!(
                "terrain.proportions = {:?} must be >= 0 with a positive sum",
                self.proportions
            )));
        }
        let cells = self.tile_size / self.horizontal_scale;
        if (cells - cells.round()).abs() > 1e-6 * cells.max(1.0) {
            // The grid rounds a tile to whole cells while tile_center and tile_at use the exact
            // size: spawn points and the per-tile table would drift off the generated tiles.
            return Err(crate::SimError::Config(format!(
                "terrain.tile_size = {} must be a whole number of terrain.horizontal_scale = {} cells",
                self.tile_size, self.horizontal_scale
            )));
        }
        if self.platform_size > self.tile_size {
            return Err(crate::SimError::Config(
                "terrain.platform_size must not exceed terrain.tile_size".into(),
            ));
        }
        Ok(())
    }
}

/// A generated height field: heights in metres on a regular grid, MuJoCo's layout (row `r`
/// at `y = y0 + r h`, column `c` at `x = x0 + c h`, row-major).
#[derive(Debug, Clone)]
pub struct Terrain {
    pub config: TerrainConfig,
    pub nrow: usize,
    pub ncol: usize,
    pub heights: Vec<f64>,
    /// World position of grid point (row 0, column 0).
    pub x0: f64,
    pub y0: f64,
    /// Type of each grid column of tiles.
    pub tile_types: Vec<TileType>,
}

impl Terrain {
    /// Generates the grid; the same config (seed included) gives the same heights.
    pub fn generate(config: &TerrainConfig) -> Result<Self, crate::SimError> {
        config.validate()?;
        let h = config.horizontal_scale;
        let cells = |len: f64| (len / h).round() as usize;
        let (tile, border) = (cells(config.tile_size), cells(config.border));
        let rows = config.levels + config.extra_levels;
        let ncol = rows * tile + 2 * border + 1; // x: levels
        let nrow = config.columns * tile + 2 * border + 1; // y: tiles per level
        let len_x = (ncol - 1) as f64 * h;
        let len_y = (nrow - 1) as f64 * h;
        let mut t = Self {
            config: config.clone(),
            nrow,
            ncol,
            heights: vec![0.0; nrow * ncol],
            x0: -len_x / 2.0,
            y0: -len_y / 2.0,
            tile_types: column_types(config),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        for level in 0..rows {
            for col in 0..config.columns {
                let difficulty = (level.min(config.levels - 1) as f64 + 1.0) / config.levels as f64;
                let tile_heights = generate_tile(config, t.tile_types[col], difficulty, tile + 1, &mut rng);
                for r in 0..=tile {
                    for c in 0..=tile {
                        let (gr, gc) = (border + col * tile + r, border + level * tile + c);
                        t.heights[gr * ncol + gc] = tile_heights[r * (tile + 1) + c];
                    }
                }
            }
        }
        Ok(t)
    }

    /// Ground height at world `(x, y)`: the height field's bilinear interpolation (exact on
    /// flat patches, grid points and ramps along a grid axis); 0 outside.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        let h = self.config.horizontal_scale;
        let (fc, fr) = ((x - self.x0) / h, (y - self.y0) / h);
        if fc < 0.0 || fr < 0.0 || fc > (self.ncol - 1) as f64 || fr > (self.nrow - 1) as f64 {
            return 0.0;
        }
        let (c, r) = ((fc.floor() as usize).min(self.ncol - 2), (fr.floor() as usize).min(self.nrow - 2));
        let (u, v) = (fc - c as f64, fr - r as f64);
        let z = |r: usize, c: usize| self.heights[r * self.ncol + c];
        (1.0 - v) * ((1.0 - u) * z(r, c) + u * z(r, c + 1))
            + v * ((1.0 - u) * z(r + 1, c) + u * z(r + 1, c + 1))
    }

    /// Rows of tiles along x: the levels and the extra rows beyond them.
    pub fn rows(&self) -> usize {
        self.config.levels + self.config.extra_levels
    }

    /// World position of the centre of tile (`level`, `column`), on its platform.
    pub fn tile_center(&self, level: usize, column: usize) -> [f64; 3] {
        let s = self.config.tile_size;
        let x = -(self.rows() as f64) * s / 2.0 + (level as f64 + 0.5) * s;
        let y = -(self.config.columns as f64) * s / 2.0 + (column as f64 + 0.5) * s;
        [x, y, self.height_at(x, y)]
    }

    /// The tile under world `(x, y)`: its difficulty level (an extra row counts as the last
    /// level) and column; `None` on the border or off the grid.
    pub fn tile_at(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let s = self.config.tile_size;
        let (fx, fy) =
            ((x + self.rows() as f64 * s / 2.0) / s, (y + self.config.columns as f64 * s / 2.0) / s);
        if !(fx >= 0.0 && fy >= 0.0 && fx < self.rows() as f64 && fy < self.config.columns as f64) {
            return None;
        }
        Some(((fx as usize).min(self.config.levels - 1), fy as usize))
    }

    /// Lowest and highest height.
    pub fn range(&self) -> (f64, f64) {
        self.heights.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)))
    }

    /// Half-extents of the field along x and y (MuJoCo's `size[0]`, `size[1]`).
    pub fn half_extents(&self) -> [f64; 2] {
        let h = self.config.horizontal_scale;
        [(self.ncol - 1) as f64 * h / 2.0, (self.nrow - 1) as f64 * h / 2.0]
    }
}

/// Columns shared out between the types by the proportions, in type order.
fn column_types(config: &TerrainConfig) -> Vec<TileType> {
    let total: f64 = config.proportions.iter().sum();
    let mut edges = Vec::new();
    let mut acc = 0.0;
    for p in config.proportions {
        acc += p / total;
        edges.push(acc);
    }
    (0..config.columns)
        .map(|col| {
            let f = (col as f64 + 0.5) / config.columns as f64;
            let k = edges.iter().position(|&e| f <= e + 1e-12).unwrap_or(TILE_TYPES.len() - 1);
            TILE_TYPES[k]
        })
        .collect()
}

/// Heights of one tile, `n × n` points (row-major, rows along y), difficulty in (0, 1].
fn generate_tile(
    cfg: &TerrainConfig,
    kind: TileType,
    difficulty: f64,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<f64> {
    let h = cfg.horizontal_scale;
    let mut z = vec![0.0; n * n];
    let center = (n - 1) as f64 * h / 2.0;
    let half_platform = cfg.platform_size / 2.0;
    // Distance from the tile centre in the max norm, per point.
    let ring = |r: usize, c: usize| ((r as f64 * h - center).abs()).max((c as f64 * h - center).abs());
    match kind {
        TileType::Roughness => {
            let a = cfg.max_roughness * difficulty;
            for (k, v) in z.iter_mut().enumerate() {
                if ring(k / n, k % n) > half_platform {
                    *v = rng.gen_range(-a..=a);
                }
            }
        }
        TileType::Slope => {
            // A pyramid rising towards the platform, then flat on it.
            let s = cfg.max_slope * difficulty;
            for (k, v) in z.iter_mut().enumerate() {
                let d = ring(k / n, k % n);
                *v = s * (center - d.max(half_platform));
            }
        }
        TileType::StairsUp | TileType::StairsDown => {
            let step = cfg.min_step_height + (cfg.max_step_height - cfg.min_step_height) * difficulty;
            let sign = if kind == TileType::StairsUp { 1.0 } else { -1.0 };
            for (k, v) in z.iter_mut().enumerate() {
                let d = ring(k / n, k % n);
                let steps_in = ((center - d.max(half_platform)) / cfg.step_width).floor().max(0.0);
                // StairsUp climbs towards the platform, StairsDown descends towards it.
                *v = sign * step * steps_in;
            }
        }
        TileType::Obstacles => {
            let top = cfg.max_obstacle_height * difficulty;
            let cells = |len: f64| ((len / h).round() as usize).max(1);
            for _ in 0..cfg.obstacles_per_tile {
                let (w, l) = (
                    rng.gen_range(cfg.obstacle_size[0]..=cfg.obstacle_size[1]),
                    rng.gen_range(cfg.obstacle_size[0]..=cfg.obstacle_size[1]),
                );
                let (wc, lc) = (cells(w).min(n - 1), cells(l).min(n - 1));
                let (r0, c0) = (rng.gen_range(0..n - wc), rng.gen_range(0..n - lc));
                let height = rng.gen_range(-top..=top);
                for r in r0..r0 + wc {
                    for c in c0..c0 + lc {
                        if ring(r, c) > half_platform {
                            z[r * n + c] = height;
                        }
                    }
                }
            }
        }
    }
    z
}
