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

#[test]
fn the_evaluation_protocol_is_the_papers_unless_eval_says_otherwise() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let shipped = ExperimentConfig::from_file(&root.join("configs/hand_crafted_flat.toml")).unwrap();
    // The paper's protocol (Section V): 100 worlds at 1, 1.5 and 2 m/s; written out nowhere, so
    // the config's text (and a plan's hash of it) is what it was before `[eval]` existed.
    assert_eq!(shipped.eval.worlds, 100);
    assert_eq!(shipped.eval.speeds, [1.0, 1.5, 2.0]);
    assert!(!shipped.to_toml().contains("[eval]"));

    let text = std::fs::read_to_string(root.join("configs/hand_crafted_flat.toml")).unwrap()
        + "\n[eval]\nspeeds = [0.5, 0.75]\nmeasure_s = 4.0\n";
    let cfg = ExperimentConfig::from_toml(&text).unwrap();
    assert_eq!(cfg.eval.speeds, [0.5, 0.75]);
    assert_eq!((cfg.eval.measure_s, cfg.eval.worlds, cfg.eval.settle_s), (4.0, 100, 2.0));
    // Everything else as shipped, and the whole round-trips through its text.
    assert_eq!(ExperimentConfig { eval: shipped.eval.clone(), ..cfg.clone() }, shipped);
    assert!(cfg.to_toml().contains("[eval]"));
    assert_eq!(ExperimentConfig::from_toml(&cfg.to_toml()).unwrap(), cfg);

    for (bad, named) in [
        ("[eval]\nspeeds = []\n", "eval.speeds"),
        ("[eval]\nspeeds = [1e9]\n", "eval.speeds"),
        ("[eval]\nworlds = 0\n", "eval.worlds"),
        ("[eval]\nmeasure_s = 0.0\n", "eval.measure_s"),
        ("[eval]\nspeed = [1.0]\n", "unknown field `speed`"),
    ] {
        let err = ExperimentConfig::from_toml(bad).unwrap_err().to_string();
        assert!(err.contains(named), "{bad}: {err}");
    }
}
