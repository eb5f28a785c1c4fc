//! What a deployer needs to run an exported policy without our code — the joint order of the
//! actions, the default pose the actions are offsets from, the action scale and clip, the
//! control period and the observation layout — as key/value pairs for ONNX `metadata_props`
//! (as mjlab's and IsaacLab-derived exporters attach them).

use crate::config::{PolicyObservation, TaskConfig};
use crate::env::EnvError;

pub use util::{Fnv1a64, fnv1a64_hex};

fn join<T: ToString>(v: impl IntoIterator<Item = T>) -> String {
    v.into_iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",")
}

/// The deployment metadata of a policy trained with `cfg`; reads the robot model.
pub fn deployment_metadata(cfg: &TaskConfig) -> Result<Vec<(String, String)>, EnvError> {
    let path = &cfg.robot.model;
    let robot =
        sim::Robot::load(path, &sim::RobotOptions::default()).map_err(|e| EnvError::Robot(e.to_string()))?;
    let bytes = std::fs::read(path).map_err(|e| EnvError::Robot(format!("{}: {e}", path.display())))?;
    let pose = robot.keyframe(&cfg.robot.default_pose).ok_or_else(|| {
        EnvError::Robot(format!(
            "robot.default_pose: {} has no keyframe \"{}\"",
            path.display(),
            cfg.robot.default_pose
        ))
    })?;
    let action_joints: Vec<&sim::robot::Joint> = robot.actuators.iter().map(|&j| &robot.joints[j]).collect();
    let o = &cfg.observations;
    let (nj, na) = (robot.joints.len(), action_joints.len());
    let base = if o.policy == PolicyObservation::Full {
        format!("base_lin_vel_b[3]*{}, base_ang_vel_b[3]*{}, ", o.lin_vel_scale, o.ang_vel_scale)
    } else {
        String::new()
    };
    let layout = format!(
        "{base}projected_gravity_b[3], command[vx*{0}, vy*{0}, wz*{1}], (joint_pos - default_joint_pos_all)[{nj}]*{2}, joint_vel[{nj}]*{3}, last_actions[{na}]",
        o.lin_vel_scale, o.ang_vel_scale, o.dof_pos_scale, o.dof_vel_scale
    );
    Ok(vec![
        ("imfloco_version".into(), env!("CARGO_PKG_VERSION").into()),
        ("action_joint_names".into(), join(action_joints.iter().map(|j| &j.name))),
        ("default_joint_pos".into(), join(action_joints.iter().map(|j| pose[j.qpos_adr]))),
        ("action_scale".into(), o.action_scale.to_string()),
        ("action_clip".into(), o.clip_actions.to_string()),
        (
            "action_to_target".into(),
            "joint_pos_target = default_joint_pos + action_scale * clip(action, -action_clip, action_clip)"
                .into(),
        ),
        ("control_dt_s".into(), cfg.sim.control_dt().to_string()),
        ("observation_layout".into(), layout),
        ("observed_joint_names".into(), join(robot.joints.iter().map(|j| &j.name))),
        ("default_joint_pos_all".into(), join(robot.joints.iter().map(|j| pose[j.qpos_adr]))),
        (
            "observation_normalisation".into(),
            "in the graph: (obs - mean) / (sqrt(var) + 0.01), clipped".into(),
        ),
        ("robot_model".into(), path.display().to_string()),
        ("robot_model_fnv1a64".into(), fnv1a64_hex(&bytes)),
    ])
}
