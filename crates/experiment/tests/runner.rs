//! The training loop on the real environment, at a tiny budget: checkpoints resume exactly,
//! AMP runs end to end, and the ONNX export computes the same actions.

use experiment::config::ExperimentConfig;
use experiment::trainer::{self, load_policy};
use std::path::PathBuf;
use tract_onnx::prelude::*;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// A config file of the repo with the paths made absolute and a tiny budget.
fn tiny(name: &str) -> ExperimentConfig {
    let text = std::fs::read_to_string(format!("{ROOT}/configs/{name}.toml")).unwrap();
    let mut cfg = ExperimentConfig::from_toml(&text).unwrap();
    cfg.task.robot.model = format!("{ROOT}/models/husky/husky.xml").into();
    cfg.amp.motions = cfg.amp.motions.iter().map(|m| PathBuf::from(ROOT).join(m)).collect();
    cfg.task.env.num_worlds = 8;
    cfg.task.sim.threads = 2;
    cfg.ppo.steps_per_env = 4;
    cfg.ppo.mini_batches = 2;
    cfg.ppo.learning_epochs = 2;
    cfg.ppo.actor_hidden = vec![32, 32];
    cfg.ppo.critic_hidden = vec![32, 32];
    cfg.amp.disc_hidden = vec![32, 16];
    cfg
}

fn temp(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("imfloco-runner-{name}-{}.safetensors", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

#[test]
fn all_eight_paper_configs_parse() {
    for structure in ["hand_crafted", "hand_crafted_imf", "amp", "amp_imf"] {
        for terrain in ["flat", "rough"] {
            let path = PathBuf::from(ROOT).join(format!("configs/{structure}_{terrain}.toml"));
            let cfg = ExperimentConfig::from_file(&path).unwrap();
            assert_eq!(cfg.amp.enabled, structure.starts_with("amp"), "{}", path.display());
            // The effective config round-trips through its TOML.
            assert_eq!(ExperimentConfig::from_toml(&cfg.to_toml()).unwrap(), cfg);
        }
    }
    let err = ExperimentConfig::from_toml("[ppo]\nlearning_rat = 1.0\n").unwrap_err();
    assert!(matches!(err, experiment::Error::LearnConfig(learn::ConfigError::Parse(_))), "{err:?}");
    let err = err.to_string();
    assert!(err.contains("[ppo]") && err.contains("learning_rat"), "{err}");
}

#[test]
fn checkpoint_and_resume_give_the_same_next_actions() {
    let cfg = tiny("hand_crafted_imf_flat");
    let mut a = trainer::new(cfg.clone()).unwrap();
    a.iteration();
    a.iteration();
    let path = temp("resume");
    a.save_checkpoint(&path).unwrap();
    let mut b = trainer::resume(cfg, &path).unwrap();
    assert_eq!(b.iteration, 2);
    assert_eq!(b.ppo.learning_rate, a.ppo.learning_rate);
    let obs = learn::env::VecEnv::observations(&a.env).to_vec();
    let n = learn::env::VecEnv::num_envs(&a.env);
    assert_eq!(a.ppo.policy.act_inference(&obs, n), b.ppo.policy.act_inference(&obs, n));
    // The learner's random stream continues where it was: the same sampled actions.
    let (sa, sb) = (a.ppo.act(&obs, None, n, &mut a.rng), b.ppo.act(&obs, None, n, &mut b.rng));
    assert_eq!(sa, sb);
    assert_eq!(a.ppo.adam.named_tensors(""), b.ppo.adam.named_tensors(""));
    assert_eq!(a.ppo.adam.t, b.ppo.adam.t);
    let _ = std::fs::remove_file(path);
}

/// On rough ground a checkpoint keeps each world's curriculum level and a resume puts the
/// worlds back there (legged_gym restarts the curriculum: a run cut by a session end would lose
/// its levels at every resume); a checkpoint whose levels do not fit the worlds is refused.
#[test]
fn a_resume_continues_the_terrain_curriculum() {
    let cfg = tiny("hand_crafted_rough");
    let mut a = trainer::new(cfg.clone()).unwrap();
    a.iteration();
    let levels = [4, 3, 2, 1, 0, 4, 3, 2];
    assert!(learn::env::TrainEnv::restore_curriculum_levels(&mut a.env, &levels));
    let path = temp("curriculum");
    a.save_checkpoint(&path).unwrap();
    let b = trainer::resume(cfg.clone(), &path).unwrap();
    assert_eq!(learn::env::TrainEnv::curriculum_levels(&b.env), levels);
    // Each world starts its fresh episode on its own tile: the base within the reset offset
    // of the tile's centre.
    let terrain = b.env.0.terrain.as_ref().unwrap();
    for (w, task) in b.env.0.worlds.worlds.iter().zip(&b.env.0.tasks) {
        let [x, y, _] = terrain.tile_center(task.level, task.column);
        let q = w.dynamics.data().qpos();
        let off = cfg.task.env.reset_xy_offset + 1e-9;
        assert!((q[0] - x).abs() <= off && (q[1] - y).abs() <= off, "({}, {}) vs ({x}, {y})", q[0], q[1]);
    }
    let mut fewer = cfg;
    fewer.task.env.num_worlds = 4;
    let err = trainer::resume(fewer, &path).err().expect("8 levels for 4 worlds").to_string();
    assert!(err.contains("curriculum_levels") && err.contains("4 worlds"), "{err}");
    let _ = std::fs::remove_file(path);
}

/// An AMP policy beside a critic that sees the base velocities (`observations.critic`,
/// AMP_for_hardware's privileged observation): the critic and its own normaliser are in the
/// checkpoint, resume gives the same values, and the policy loads for evaluation.
#[test]
fn a_critic_with_its_own_observation_resumes_exactly() {
    let mut cfg = tiny("amp_flat");
    cfg.task.observations.critic = Some(task::config::PolicyObservation::Full);
    let mut a = trainer::new(cfg.clone()).unwrap();
    a.iteration();
    a.iteration();
    let path = temp("critic");
    a.save_checkpoint(&path).unwrap();
    let mut b = trainer::resume(cfg, &path).unwrap();
    let (na, nb) = (&a.ppo.policy.critic_obs_normalizer, &b.ppo.policy.critic_obs_normalizer);
    assert_eq!(na.as_ref().map(|n| n.dim()), Some(56));
    assert_eq!(na, nb);
    assert!(na.as_ref().unwrap().count > 0.0, "the critic's normaliser saw no observation");
    let n = learn::env::VecEnv::num_envs(&a.env);
    let x = na.as_ref().unwrap().normalize(learn::env::TrainEnv::critic_observations(&a.env).unwrap());
    assert_eq!(a.ppo.policy.critic.forward(&x, n).to_vec(), b.ppo.policy.critic.forward(&x, n).to_vec());
    let (mut policy, _) = load_policy(&path).unwrap();
    let obs = learn::env::VecEnv::observations(&a.env).to_vec();
    assert_eq!(obs.len(), n * 50);
    assert_eq!(policy.act_inference(&obs, n), a.ppo.policy.act_inference(&obs, n));
    let _ = std::fs::remove_file(path);
}

#[test]
fn amp_training_runs_end_to_end_with_the_reference_motions() {
    let mut t = trainer::new(tiny("amp_imf_flat")).unwrap();
    let log = t.iteration();
    let d = log.disc.expect("the discriminator was trained");
    assert!(d.d_expert.is_finite() && d.d_policy.is_finite() && d.grad_penalty >= 0.0);
    assert!(log.mean_style_reward > 0.0 && log.mean_style_reward.is_finite());
    assert!(log.mean_xi > 0.0 && log.mean_xi < 1.0, "the IMF term ran: mean ξ {}", log.mean_xi);
    let path = temp("amp");
    t.save_checkpoint(&path).unwrap();
    let r = trainer::resume(tiny("amp_imf_flat"), &path).unwrap();
    let (a, b) = (&t.disc.as_ref().unwrap().0, &r.disc.as_ref().unwrap().0);
    assert_eq!(a.net.weights, b.net.weights);
    assert_eq!(a.normalizer, b.normalizer);
    let _ = std::fs::remove_file(path);
}

#[test]
fn the_style_scale_and_the_reward_mix_act_as_configured() {
    use learn::amp::StyleScale;
    let run = |scale: StyleScale, lerp: Option<f64>| {
        let mut cfg = tiny("amp_imf_flat");
        cfg.amp.style_scale = scale;
        cfg.amp.task_reward_lerp = lerp;
        trainer::new(cfg).unwrap().iteration()
    };
    let dt = tiny("amp_imf_flat").task.sim.control_dt();
    // The first rollout's states do not depend on the reward: the style reward differs by dt only.
    let (scaled, per_step) = (run(StyleScale::Dt, None), run(StyleScale::PerStep, None));
    let ratio = per_step.mean_style_reward / scaled.mean_style_reward;
    assert!((ratio * dt - 1.0).abs() < 1e-9, "per-step / dt-scaled style reward {ratio}, 1/dt {}", 1.0 / dt);
    // Eq. 16: reward = environment terms + style; AMP_for_hardware's lerp: λ env + (1 − λ) style.
    let env = |log: &learn::runner::IterationLog| log.step_terms.values().sum::<f64>();
    let sum = per_step.mean_reward - env(&per_step) - per_step.mean_style_reward;
    assert!(sum.abs() < 1e-5 * per_step.mean_reward.abs(), "eq. 16 residual {sum}");
    let lerp = run(StyleScale::PerStep, Some(0.3));
    assert!((lerp.mean_style_reward / per_step.mean_style_reward - 0.7).abs() < 1e-9);
    let mixed = lerp.mean_reward - 0.3 * env(&lerp) - lerp.mean_style_reward;
    assert!(mixed.abs() < 1e-5 * lerp.mean_reward.abs(), "lerp residual {mixed}");
}

#[test]
fn the_discriminators_share_is_the_configured_one() {
    let disc_after = |batch: Option<usize>, epochs: Option<usize>| {
        let mut cfg = tiny("amp_flat");
        cfg.amp.disc_batch_size = batch;
        cfg.amp.disc_epochs = epochs;
        let mut t = trainer::new(cfg).unwrap();
        t.iteration();
        t.disc.unwrap().0.net.weights
    };
    // tiny(): 8 worlds × 4 steps in 2 minibatches of 16, 2 epochs.
    let whole = disc_after(None, None);
    assert_eq!(disc_after(Some(16), Some(2)), whole, "the whole minibatch, every epoch, spelled out");
    assert_ne!(disc_after(None, Some(1)), whole, "one epoch of discriminator steps is fewer steps");
    assert_ne!(disc_after(Some(4), None), whole, "4 pairs a step are other pairs");
}

#[test]
fn onnx_export_matches_the_policy() {
    let mut t = trainer::new(tiny("hand_crafted_flat")).unwrap();
    t.iteration();
    let path = temp("onnx");
    t.save_checkpoint(&path).unwrap();
    let (mut policy, cfg) = load_policy(&path).unwrap();
    let metadata = task::deployment::deployment_metadata(&cfg.task).unwrap();
    let bytes = learn::onnx::export_actor(&policy, &metadata);
    let inference = tract_onnx::onnx().model_for_read(&mut std::io::Cursor::new(bytes)).unwrap();
    // tract reads metadata_props into the model's properties: a deployer's view of the file.
    let prop = |k: &str| -> String {
        let t =
            inference.properties.get(&format!("onnx.metadata_props.{k}")).unwrap_or_else(|| panic!("no {k}"));
        t.to_plain_array_view::<String>().unwrap().iter().next().unwrap().clone()
    };
    let names = prop("action_joint_names");
    assert_eq!(names.split(',').count(), 12, "{names}");
    assert!(names.starts_with("FL_"), "{names}");
    let defaults: Vec<f64> = prop("default_joint_pos").split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(defaults.len(), 12);
    assert!(defaults.iter().any(|d| d.abs() > 0.1), "the stand pose bends the knees: {defaults:?}");
    assert_eq!(prop("action_scale"), "0.25");
    assert_eq!(prop("control_dt_s").parse::<f64>().unwrap(), 0.02);
    assert!(prop("observation_layout").contains("projected_gravity_b[3]"));
    assert_eq!(prop("robot_model_fnv1a64").len(), 16);
    let model = inference
        .with_input_fact(0, f32::fact([3, 56]).into())
        .unwrap()
        .into_optimized()
        .unwrap()
        .into_runnable()
        .unwrap();
    let obs: Vec<f32> = (0..3 * 56).map(|k| ((k as f32) * 0.173).sin() * 3.0).collect();
    let input: Tensor = tract_ndarray::Array2::from_shape_vec((3, 56), obs.clone()).unwrap().into();
    let out = model.run(tvec!(input.into())).unwrap();
    let onnx: Vec<f32> = out[0].to_plain_array_view::<f32>().unwrap().iter().copied().collect();
    let ours = policy.act_inference(&obs, 3);
    assert_eq!(onnx.len(), ours.len());
    for (a, b) in onnx.iter().zip(&ours) {
        assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "onnx {a} vs engine {b}");
    }
    let _ = std::fs::remove_file(path);
}

#[test]
fn a_weights_only_policy_acts_as_its_checkpoint_and_cannot_be_resumed() {
    let cfg = tiny("hand_crafted_flat");
    let mut t = trainer::new(cfg.clone()).unwrap();
    t.iteration();
    let (ckpt, policy) = (temp("full"), temp("policy"));
    t.save_checkpoint(&ckpt).unwrap();
    learn::runner::save_policy(&ckpt, &policy).unwrap();
    let (mut from_ckpt, _) = load_policy(&ckpt).unwrap();
    let (mut from_policy, policy_cfg) = load_policy(&policy).unwrap();
    assert_eq!(policy_cfg, cfg);
    let obs = learn::env::VecEnv::observations(&t.env).to_vec();
    let n = learn::env::VecEnv::num_envs(&t.env);
    assert_eq!(from_ckpt.act_inference(&obs, n), from_policy.act_inference(&obs, n));
    // Weights only: no critic, no optimiser state, smaller than the checkpoint.
    let bytes = std::fs::read(&policy).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert!(st.names().iter().all(|n| !n.contains("critic") && !n.contains("adam")), "{:?}", st.names());
    assert!(bytes.len() * 3 < std::fs::metadata(&ckpt).unwrap().len() as usize);
    assert!(trainer::resume(cfg, &policy).is_err());
    let _ = (std::fs::remove_file(ckpt), std::fs::remove_file(policy));
}

#[test]
fn the_discriminator_can_leave_the_passive_joints_out() {
    let mut cfg = tiny("amp_flat");
    cfg.amp.exclude_passive_joints = true;
    let mut t = trainer::new(cfg).unwrap();
    // The husky's state: 16 θ, 16 θ̇, 12 feet, 6 velocities, height = 51; 4 passive joints.
    let d = &mut t.disc.as_mut().unwrap().0;
    assert_eq!(d.state_dim(), 51);
    assert_eq!(d.net.sizes[0], 2 * (51 - 8));
    // D's output does not move with a passive joint's angle or velocity (FL_passive is joint 3),
    // and does with an actuated one's.
    let pairs: Vec<f32> = (0..102).map(|i| 0.01 * i as f32).collect();
    let base = d.evaluate(&pairs);
    let moved = |entries: &[usize], d: &mut learn::amp::Discriminator| {
        let mut p = pairs.clone();
        entries.iter().for_each(|&i| p[i] += 1.0);
        d.evaluate(&p)
    };
    assert_eq!(moved(&[3, 16 + 3, 51 + 3, 51 + 19], d), base);
    assert_ne!(moved(&[2], d), base);
    t.iteration();
}

#[test]
fn the_log_gives_the_curriculum_level_on_rough_ground_only() {
    let mut cfg = tiny("hand_crafted_rough");
    cfg.task.terrain.columns = 2;
    cfg.task.env.max_initial_level = 1;
    let mut t = trainer::new(cfg).unwrap();
    let log = t.iteration();
    // 8 worlds spread over levels 0 and 1 at the start (level = ⌊i / columns⌋ mod 2): mean 0.5.
    assert_eq!(log.terrain_level, Some(0.5));
    assert_eq!(log.top_level_share, Some(0.0));
    let flat = trainer::new(tiny("hand_crafted_flat")).unwrap().iteration();
    assert_eq!((flat.terrain_level, flat.top_level_share), (None, None));
}

#[test]
fn an_edited_header_is_refused_and_an_old_file_loads_with_a_warning() {
    let mut t = trainer::new(tiny("hand_crafted_flat")).unwrap();
    t.iteration();
    let (ckpt, policy) = (temp("header"), temp("header-policy"));
    t.save_checkpoint(&ckpt).unwrap();
    learn::runner::save_policy(&ckpt, &policy).unwrap();
    for path in [&ckpt, &policy] {
        let bytes = std::fs::read(path).unwrap();
        let integrity = {
            let (_, h) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
            let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            learn::nn::verify_checksum(&st, &h.metadata().clone().unwrap()).unwrap()
        };
        assert_eq!(integrity, learn::nn::Integrity::Whole);
        // The servo gain in the header's config, edited in place (same length): the tensors'
        // checksum still matches, the file's does not.
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let at = text.find("kp = 20.0").expect("the config in the header");
        let mut edited = bytes.clone();
        edited[at..at + 9].copy_from_slice(b"kp = 90.0");
        std::fs::write(path, &edited).unwrap();
        let err = load_policy(path).expect_err("an edited header is refused");
        assert!(
            matches!(err, experiment::Error::Checkpoint(learn::runner::CheckpointError::Checksum { .. })),
            "{err:?}"
        );
        let err = err.to_string();
        assert!(err.contains("header checksum") && err.contains(&path.display().to_string()), "{err}");
    }
    let _ = (std::fs::remove_file(ckpt), std::fs::remove_file(policy));
    // A committed policy from before the header checksum loads, with a warning (stderr).
    let old = PathBuf::from(ROOT).join("results/flat/hand_crafted/seed_1/policy.safetensors");
    let bytes = std::fs::read(&old).unwrap();
    let (_, h) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let integrity = learn::nn::verify_checksum(&st, &h.metadata().clone().unwrap()).unwrap();
    assert_eq!(integrity, learn::nn::Integrity::TensorsOnly);
    assert!(integrity.warning(&old).unwrap().contains("not the header"));
    assert!(load_policy(&old).is_ok());
}

#[test]
fn a_run_being_trained_by_another_process_is_refused_untouched() {
    use experiment::run::{Resume, lock_run, train};
    let dir = std::env::temp_dir().join(format!("imfloco-runner-lock-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut cfg = tiny("hand_crafted_flat");
    cfg.train.iterations = 1;
    cfg.train.save_interval = 1;
    // What another process holds: flock(2) locks belong to an open file, so a second open in
    // this process conflicts as another process's would.
    let held = lock_run(&dir).unwrap();
    let err = train(cfg.clone(), &dir, Resume::No, false).unwrap_err().to_string();
    assert!(err.contains("another process is training this run"), "{err}");
    assert!(!dir.join("log.jsonl").exists() && !dir.join("checkpoints").exists(), "nothing written");
    drop(held);
    train(cfg, &dir, Resume::No, false).unwrap();
    assert!(dir.join("checkpoints").read_dir().unwrap().next().is_some());
    let _ = std::fs::remove_dir_all(&dir);
}
