//! The reward formula the report prints for a config: eq. 16 / Table I as applied per step.

use experiment::config::ExperimentConfig;
use std::path::Path;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn formula(text: &str) -> String {
    ExperimentConfig::from_toml(text).unwrap().reward_formula()
}

#[test]
fn the_reward_formula_names_what_each_structure_applies_per_step() {
    let shipped = |name: &str| {
        ExperimentConfig::from_file(&Path::new(ROOT).join("configs").join(name)).unwrap().reward_formula()
    };
    // Table I × dt (0.005 s × 4), the IMF term beside it at the paper's 0.15.
    assert_eq!(shipped("hand_crafted_flat.toml"), "0.02 × (Table I)");
    assert_eq!(
        shipped("hand_crafted_imf_arm0_flat.toml"),
        "0.02 × (Table I + 0.15 imf); ξ from H with armature 0 kg m², mean over all feet"
    );
    // AMP_for_hardware's composition: (1 − 0.3) × 2.0 style + 0.3 × the per-step task (+ IMF).
    assert_eq!(
        shipped("amp_imf_flat_dog.toml"),
        "1.4 r_style + 0.3 × (eq. 15 + 10 imf); ξ from the model's H, mean over all feet"
    );
    // eq. 16 on one scale: every term × dt, the style's too.
    assert_eq!(formula("[amp]\nenabled = true\n"), "0.04 r_style + 0.02 × (eq. 15)");
    // Changed and removed base terms are named; added terms follow.
    let changed = "[rewards.weights]\ntorques = 0.0\ncollision = 0.0\norientation = -1.0\ndof_acc = -2e-7\nimf = 1.5\n\
                   [rewards]\nimf_feet = \"swing\"\n";
    assert_eq!(
        formula(changed),
        "0.02 × (Table I (without collision, torques; dof_acc −2e-7; orientation −1) + 1.5 imf); ξ from the model's H, mean over the swing feet"
    );
}
