//! legged_gym's terrain curriculum as a Markov chain over levels, against its closed form.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use task::config::EnvConfig;
use task::env::{CurriculumWalk, next_curriculum_level};

const TILE: f64 = 4.0;

fn walk(walked: f64, commanded: f64) -> CurriculumWalk {
    CurriculumWalk { walked, commanded, tile_size: TILE }
}

/// A world that solves every level climbs one level an episode from a uniformly drawn start and
/// is sent back at the top: level j is visited in a cycle iff the cycle started at or below it,
/// so the stationary share of level j is 2 (j + 1) / (L (L + 1)); the top level's 2 / (L + 1),
/// the mean level 2 (L − 1) / 3.
#[test]
fn a_world_that_solves_every_level_spends_two_over_levels_plus_one_on_the_top() {
    let env = EnvConfig::default();
    for levels in [2usize, 5, 8] {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut visits = vec![0usize; levels];
        let mut level = 0;
        let episodes = 400_000;
        for _ in 0..episodes {
            visits[level] += 1;
            level = next_curriculum_level(level, walk(3.0 * TILE, 20.0), levels, &env, &mut rng);
        }
        let l = levels as f64;
        for (j, &v) in visits.iter().enumerate() {
            let share = v as f64 / episodes as f64;
            let expected = 2.0 * (j as f64 + 1.0) / (l * (l + 1.0));
            assert!(
                (share - expected).abs() < 0.01,
                "{levels} levels, level {j}: {share} against {expected}"
            );
        }
        let mean = visits.iter().enumerate().map(|(j, &v)| j * v).sum::<usize>() as f64 / episodes as f64;
        assert!((mean - 2.0 * (l - 1.0) / 3.0).abs() < 0.02, "{levels} levels: mean level {mean}");
    }
}

#[test]
fn a_world_that_walks_less_than_half_its_command_descends_to_level_zero_and_stays() {
    let env = EnvConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut level = 4;
    for expected in [3, 2, 1, 0, 0, 0] {
        level = next_curriculum_level(level, walk(1.0, 20.0), 5, &env, &mut rng);
        assert_eq!(level, expected);
    }
}

#[test]
fn between_the_two_thresholds_a_world_keeps_its_level() {
    let env = EnvConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Walked 1.9 m: not beyond half a 4 m tile, not under half of a 3.6 m command.
    assert_eq!(next_curriculum_level(2, walk(1.9, 3.6), 5, &env, &mut rng), 2);
    // Just beyond half a tile: up, even with a command far longer than that.
    assert_eq!(next_curriculum_level(2, walk(2.01, 40.0), 5, &env, &mut rng), 3);
}
