//! The generated terrain, as MuJoCo sees it.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::mujoco_rs::mujoco_c as ffi;
use sim::terrain::TileType;
use sim::{Ground, Robot, RobotOptions, Terrain, TerrainConfig, TerrainKind};

const HUSKY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/husky/husky.xml");

fn rough() -> TerrainConfig {
    TerrainConfig { kind: TerrainKind::Rough, levels: 3, columns: 5, ..Default::default() }
}

/// Height of the ground under (x, y) by casting a ray down through MuJoCo's collision geometry.
fn ray_height(robot: &Robot, x: f64, y: f64) -> f64 {
    let mut d = robot.model.make_data();
    d.forward();
    let start = [x, y, 5.0];
    let dir = [0.0, 0.0, -1.0];
    let mut geom = [-1i32];
    // Only group-0 geoms of the world body: the robot's bodies are excluded by bodyexclude = base.
    let dist = unsafe {
        ffi::mj_ray(
            robot.model.ffi(),
            d.ffi(),
            start.as_ptr() as *const _,
            dir.as_ptr() as *const _,
            std::ptr::null(),
            true,
            robot.base_body as i32,
            geom.as_mut_ptr(),
            std::ptr::null_mut(),
        )
    };
    assert!(dist >= 0.0, "the ray at ({x}, {y}) hit nothing");
    5.0 - dist
}

#[test]
fn same_seed_same_terrain_other_seed_other_terrain() {
    let a = Terrain::generate(&rough()).unwrap();
    let b = Terrain::generate(&rough()).unwrap();
    let c = Terrain::generate(&TerrainConfig { seed: 2, ..rough() }).unwrap();
    assert_eq!(a.heights, b.heights);
    assert_ne!(a.heights, c.heights);
}

#[test]
fn mujoco_height_field_matches_the_generator() {
    let t = Terrain::generate(&rough()).unwrap();
    let robot = Robot::load_on(HUSKY, &RobotOptions::default(), Ground::Terrain(&t)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let h = t.config.horizontal_scale;
    // Grid points anywhere, and the spawn platforms at every tile centre.
    for _ in 0..200 {
        let (r, c) = (rng.gen_range(1..t.nrow - 1), rng.gen_range(1..t.ncol - 1));
        let (x, y) = (t.x0 + c as f64 * h, t.y0 + r as f64 * h);
        let (ray, generated) = (ray_height(&robot, x, y), t.heights[r * t.ncol + c]);
        assert!((ray - generated).abs() < 1e-5, "grid point ({r}, {c}): MuJoCo {ray}, generator {generated}");
    }
    for level in 0..3 {
        for col in 0..5 {
            let [x, y, z] = t.tile_center(level, col);
            let ray = ray_height(&robot, x + 0.2, y - 0.3);
            assert!((ray - z).abs() < 1e-5, "tile ({level}, {col}): MuJoCo {ray}, generator {z}");
        }
    }
}

#[test]
fn difficulty_grows_with_level() {
    let t = Terrain::generate(&TerrainConfig { levels: 4, ..rough() }).unwrap();
    let tile = (t.config.tile_size / t.config.horizontal_scale).round() as usize;
    let border = (t.config.border / t.config.horizontal_scale).round() as usize;
    for (col, kind) in t.tile_types.iter().enumerate() {
        let spread = |level: usize| {
            let mut lo = f64::INFINITY;
            let mut hi = f64::NEG_INFINITY;
            for r in 0..=tile {
                for c in 0..=tile {
                    let v = t.heights[(border + col * tile + r) * t.ncol + border + level * tile + c];
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            hi - lo
        };
        let s: Vec<f64> = (0..4).map(spread).collect();
        assert!(s.windows(2).all(|w| w[1] > w[0]), "{kind:?}: height spread per level {s:?}");
    }
    let kinds: Vec<TileType> = t.tile_types.clone();
    for k in
        [TileType::Roughness, TileType::Slope, TileType::StairsUp, TileType::StairsDown, TileType::Obstacles]
    {
        assert!(kinds.contains(&k), "{k:?} missing from {kinds:?}");
    }
}

#[test]
fn extra_rows_keep_the_hardest_difficulty_and_tiles_are_found_by_position() {
    let base = TerrainConfig { levels: 3, ..rough() };
    let t = Terrain::generate(&TerrainConfig { extra_levels: 2, ..base.clone() }).unwrap();
    let tile = (t.config.tile_size / t.config.horizontal_scale).round() as usize;
    let border = (t.config.border / t.config.horizontal_scale).round() as usize;
    assert_eq!(t.ncol, 5 * tile + 2 * border + 1);
    let spread = |col: usize, row: usize| {
        let v: Vec<f64> = (0..=tile)
            .flat_map(|r| (0..=tile).map(move |c| (r, c)))
            .map(|(r, c)| t.heights[(border + col * tile + r) * t.ncol + border + row * tile + c])
            .collect();
        v.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - v.iter().cloned().fold(f64::INFINITY, f64::min)
    };
    for (col, kind) in t.tile_types.iter().enumerate() {
        // Slopes and stairs are fixed by their difficulty: the extra rows repeat the last level.
        if matches!(kind, TileType::Slope | TileType::StairsUp | TileType::StairsDown) {
            for row in [3, 4] {
                assert!((spread(col, row) - spread(col, 2)).abs() < 1e-12, "{kind:?} row {row}");
            }
            assert!(spread(col, 2) > spread(col, 1));
        }
    }
    // Every tile centre is found again; an extra row reports the last level; the border none.
    for row in 0..5 {
        for col in 0..5 {
            let [x, y, _] = t.tile_center(row, col);
            assert_eq!(t.tile_at(x, y), Some((row.min(2), col)));
        }
    }
    let [hx, hy] = t.half_extents();
    assert_eq!(t.tile_at(hx - 0.5 * t.config.border, 0.0), None);
    assert_eq!(t.tile_at(0.0, -hy + 0.5 * t.config.border), None);
    assert_eq!(t.tile_types[0].name(), "roughness");
}

#[test]
fn bad_terrain_settings_name_the_field() {
    let field = |cfg: TerrainConfig| match Terrain::generate(&cfg) {
        Err(sim::SimError::Config(msg)) => msg,
        other => panic!("expected a config error, got {:?}", other.err()),
    };
    assert!(field(TerrainConfig { horizontal_scale: 0.0, ..rough() }).contains("terrain.horizontal_scale"));
    assert!(field(TerrainConfig { proportions: [0.0; 5], ..rough() }).contains("terrain.proportions"));
}

#[test]
fn a_tile_that_is_not_a_whole_number_of_cells_is_refused() {
    let mut c = rough();
    assert!(c.validate().is_ok());
    c.tile_size = 4.02; // 80.4 cells of 5 cm: tile_center and the grid would part ways
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("terrain.tile_size") && e.contains("terrain.horizontal_scale"), "{e}");
    c.tile_size = 4.05; // 81 cells
    assert!(c.validate().is_ok());
}
