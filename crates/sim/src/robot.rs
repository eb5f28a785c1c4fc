//! A robot as the rest of imfloco sees it: a compiled MuJoCo model plus its description
//! (floating base, feet, actuated and passive joints).

use crate::scene::{self, Ground};
use crate::{SimError, runtime, urdf};
use mujoco_rs::prelude::*;
use std::path::{Path, PathBuf};

/// Where a foot's contact point is: an MJCF site, or a body's origin (a URDF link frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FramePoint {
    Site(usize),
    Body(usize),
}

/// One foot: a named frame at the contact point.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Foot {
    pub name: String,
    pub point: FramePoint,
    /// The body the point moves with.
    pub body: usize,
}

/// Kind of a one-coordinate joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    Hinge,
    Slide,
}

/// A joint of the robot below the floating base.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub qpos_adr: usize,
    pub dof_adr: usize,
    /// Driven by an actuator (MJCF), or not listed as passive (URDF).
    pub actuated: bool,
}

/// What a caller may say about a robot beyond its model file.
#[derive(Debug, Clone, Default)]
pub struct RobotOptions {
    /// Foot frames (site, body or URDF link names); `Some(vec![])` for none. Default: sites
    /// whose name ends in `foot`, else bodies (URDF links) ending in `foot` or `toe`.
    pub feet: Option<Vec<String>>,
    /// Joints to mark passive in a URDF (MJCF: a joint without an actuator is passive).
    pub passive: Vec<String>,
}

/// A compiled model and its description.
pub struct Robot {
    pub model: MjModel,
    pub path: PathBuf,
    pub base_body: usize,
    pub feet: Vec<Foot>,
    pub joints: Vec<Joint>,
    /// For each actuator, in model order, the index into `joints` of the joint it drives.
    pub actuators: Vec<usize>,
    /// What the loader left out or changed (skipped collision meshes, ignored mimics).
    pub warnings: Vec<String>,
}

impl std::fmt::Debug for Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Robot")
            .field("path", &self.path)
            .field("feet", &self.feet)
            .field("joints", &self.joints)
            .finish()
    }
}

impl Robot {
    /// Loads an MJCF (`.xml`) or URDF (`.urdf`) robot; the model must have a floating base
    /// (URDF: one is added at the root).
    pub fn load(path: impl AsRef<Path>, opts: &RobotOptions) -> Result<Self, SimError> {
        Self::load_on(path, opts, Ground::AsInFile)
    }

    /// Loads a robot and puts it on `ground` (a plane or a generated height field).
    pub fn load_on(path: impl AsRef<Path>, opts: &RobotOptions, ground: Ground) -> Result<Self, SimError> {
        runtime::init();
        let path = path.as_ref();
        let err = |msg: String| SimError::Model { path: path.to_path_buf(), msg };
        let is_urdf = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("urdf"));
        if !path.is_file() {
            return Err(err("no such file".into()));
        }
        let mut warnings = Vec::new();
        let model = match (is_urdf, ground) {
            (false, Ground::AsInFile) => MjModel::from_xml(path).map_err(|e| err(e.to_string()))?,
            _ => {
                let mut spec = if is_urdf {
                    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
                    let conv = urdf::urdf_to_mjcf(path, &text)
                        .map_err(|cause| SimError::Urdf { path: path.to_path_buf(), cause })?;
                    warnings = conv.warnings;
                    MjSpec::from_xml_string(&conv.mjcf)
                        .map_err(|e| err(format!("MuJoCo rejected the converted model: {e}")))?
                } else {
                    MjSpec::from_xml(path).map_err(|e| err(e.to_string()))?
                };
                scene::add_ground(&mut spec, ground);
                let mut model = spec.compile().map_err(|e| err(format!("MuJoCo rejected the model: {e}")))?;
                scene::fill_height_field(&mut model, ground);
                model
            }
        };
        let mut robot = Self {
            model,
            path: path.to_path_buf(),
            base_body: 0,
            feet: Vec::new(),
            joints: Vec::new(),
            actuators: Vec::new(),
            warnings,
        };
        robot.describe(opts, is_urdf)?;
        Ok(robot)
    }

    fn describe(&mut self, opts: &RobotOptions, is_urdf: bool) -> Result<(), SimError> {
        let path = self.path.clone();
        let bad = |msg: String| SimError::Model { path: path.clone(), msg };
        let m = &self.model;
        let free: Vec<usize> =
            (0..m.ffi().njnt as usize).filter(|&j| m.jnt_type()[j] == MjtJoint::mjJNT_FREE).collect();
        let [base_joint] = free.as_slice() else {
            return Err(bad(format!(
                "the IMF needs exactly one floating base (free joint); the model has {}",
                free.len()
            )));
        };
        if m.jnt_dofadr()[*base_joint] != 0 {
            return Err(
                bad("the free joint must be the model's first joint (base coordinates first)".into()),
            );
        }
        self.base_body = m.jnt_bodyid()[*base_joint] as usize;
        let actuated_joints: Vec<usize> = (0..m.nu() as usize)
            .filter(|&a| m.actuator_trntype()[a] == MjtTrn::mjTRN_JOINT)
            .map(|a| m.actuator_trnid()[a][0] as usize)
            .collect();
        for p in &opts.passive {
            if m.name_to_id(MjtObjBase::mjOBJ_JOINT, p).is_none() {
                return Err(bad(format!("passive joint '{p}' is not in the model")));
            }
        }
        let mut joints = Vec::new();
        for j in 0..m.ffi().njnt as usize {
            let kind = match m.jnt_type()[j] {
                MjtJoint::mjJNT_FREE => continue,
                MjtJoint::mjJNT_HINGE => JointKind::Hinge,
                MjtJoint::mjJNT_SLIDE => JointKind::Slide,
                _ => {
                    return Err(bad(format!(
                        "joint {j} is a ball joint; only hinge and slide joints are supported below the base"
                    )));
                }
            };
            let name = m.id_to_name(MjtObjBase::mjOBJ_JOINT, j).unwrap_or("").to_string();
            let actuated = if is_urdf {
                !opts.passive.contains(&name)
            } else {
                actuated_joints.contains(&j) && !opts.passive.contains(&name)
            };
            joints.push(Joint {
                name,
                kind,
                qpos_adr: m.jnt_qposadr()[j] as usize,
                dof_adr: m.jnt_dofadr()[j] as usize,
                actuated,
            });
        }
        self.actuators = actuated_joints
            .iter()
            .map(|&j| {
                let name = m.id_to_name(MjtObjBase::mjOBJ_JOINT, j).unwrap_or("");
                joints
                    .iter()
                    .position(|x| x.name == name)
                    .ok_or_else(|| bad(format!("an actuator drives the base joint '{name}'")))
            })
            .collect::<Result<_, _>>()?;
        if actuated_joints.len() != m.nu() as usize {
            return Err(bad(
                "every actuator must drive a joint (tendon and site transmissions are not supported)".into(),
            ));
        }
        self.joints = joints;
        self.feet = match &opts.feet {
            Some(names) => names
                .iter()
                .map(|n| {
                    self.frame(n)
                        .ok_or_else(|| bad(format!("foot '{n}' is neither a site nor a body of the model")))
                })
                .collect::<Result<_, _>>()?,
            None => self.default_feet(),
        };
        if self.feet.is_empty() && opts.feet.is_none() {
            return Err(bad(
                "no feet found (no site or body named *foot, no link named *foot or *toe): name them".into(),
            ));
        }
        Ok(())
    }

    fn default_feet(&self) -> Vec<Foot> {
        let m = &self.model;
        let names = |obj, n: usize| -> Vec<String> {
            (0..n).filter_map(|i| m.id_to_name(obj, i).map(str::to_string)).collect()
        };
        let pick = |names: Vec<String>, suffixes: &[&str]| -> Vec<Foot> {
            names
                .into_iter()
                .filter(|n| suffixes.iter().any(|s| n.to_ascii_lowercase().ends_with(s)))
                .filter_map(|n| self.frame(&n))
                .collect()
        };
        let sites = pick(names(MjtObjBase::mjOBJ_SITE, m.ffi().nsite as usize), &["foot"]);
        if !sites.is_empty() {
            return sites;
        }
        pick(names(MjtObjBase::mjOBJ_BODY, m.ffi().nbody as usize), &["foot", "toe"])
    }

    /// A frame by name: a site first, else a body (a URDF link).
    pub fn frame(&self, name: &str) -> Option<Foot> {
        let m = &self.model;
        if let Some(s) = m.name_to_id(MjtObjBase::mjOBJ_SITE, name) {
            return Some(Foot {
                name: name.into(),
                point: FramePoint::Site(s),
                body: m.site_bodyid()[s] as usize,
            });
        }
        m.name_to_id(MjtObjBase::mjOBJ_BODY, name).filter(|&b| b > 0).map(|b| Foot {
            name: name.into(),
            point: FramePoint::Body(b),
            body: b,
        })
    }

    /// A joint by name.
    pub fn joint(&self, name: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.name == name)
    }

    pub fn nq(&self) -> usize {
        self.model.nq() as usize
    }

    pub fn nv(&self) -> usize {
        self.model.nv() as usize
    }

    /// Total mass, kg.
    pub fn mass(&self) -> f64 {
        self.model.totalmass()
    }

    /// The configuration of the keyframe `name` (MJCF `<key name=...>`).
    pub fn keyframe(&self, name: &str) -> Option<Vec<f64>> {
        let k = self.model.name_to_id(MjtObjBase::mjOBJ_KEY, name)?;
        let nq = self.nq();
        Some(self.model.key_qpos()[k * nq..(k + 1) * nq].to_vec())
    }

    /// The model's reference configuration `qpos0` (the base at its file pose).
    pub fn qpos0(&self) -> Vec<f64> {
        self.model.qpos0().to_vec()
    }

    /// Armature of each velocity coordinate (kg m² or kg), as compiled into `H`.
    pub fn armature(&self) -> &[f64] {
        self.model.dof_armature()
    }

    /// A configuration from a base pose and named joint values; joints not named are 0.
    pub fn configuration(
        &self,
        base_pos: [f64; 3],
        base_quat_wxyz: [f64; 4],
        joints: &[(String, f64)],
    ) -> Result<Vec<f64>, SimError> {
        let mut q = vec![0.0; self.nq()];
        q[..3].copy_from_slice(&base_pos);
        q[3..7].copy_from_slice(&base_quat_wxyz);
        for (name, value) in joints {
            let j = self.joint(name).ok_or_else(|| {
                SimError::State(format!(
                    "unknown joint '{name}' (the model's joints: {})",
                    self.joint_names().join(", ")
                ))
            })?;
            if !value.is_finite() {
                return Err(SimError::State(format!("joint '{name}' = {value} is not finite")));
            }
            q[j.qpos_adr] = *value;
        }
        Ok(q)
    }

    /// Names of the joints below the base, in model order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }
}
