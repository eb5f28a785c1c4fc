//! A robot put on the ground: a plane, or a height field from [`Terrain`].

use crate::terrain::Terrain;
use mujoco_rs::prelude::*;

/// What the robot stands on.
#[derive(Debug, Clone, Copy)]
pub enum Ground<'a> {
    /// Whatever the model file has (nothing, for a bare robot).
    AsInFile,
    /// An infinite plane at z = 0.
    Flat,
    /// A generated height field.
    Terrain(&'a Terrain),
}

/// Colour of the ground in renderings.
const GROUND_RGBA: [f32; 4] = [0.62, 0.66, 0.7, 1.0];

/// Name of the ground geom and of the height field.
pub const GROUND: &str = "ground";

/// Adds the ground geom (and the height-field asset) to the robot's spec. The ground touches
/// the robot only: `contype = 0`, `conaffinity = 1`.
pub(crate) fn add_ground(spec: &mut MjSpec, ground: Ground) {
    if !matches!(ground, Ground::AsInFile) {
        // A sun for rendering; it does not touch the physics.
        spec.world_body_mut()
            .add_light()
            .with_name("sun")
            .with_type(MjtLightType::mjLIGHT_DIRECTIONAL)
            .with_pos([0.0, 0.0, 5.0])
            .with_dir([0.3, 0.2, -1.0])
            .with_diffuse([0.8, 0.8, 0.8])
            .with_ambient([0.3, 0.3, 0.3]);
    }
    match ground {
        Ground::AsInFile => {}
        Ground::Flat => {
            spec.world_body_mut()
                .add_geom()
                .with_name(GROUND)
                .with_type(MjtGeomBase::mjGEOM_PLANE)
                .with_size([0.0, 0.0, 0.05])
                .with_rgba(GROUND_RGBA)
                .with_contype(0)
                .with_conaffinity(1);
        }
        Ground::Terrain(t) => {
            let (lo, hi) = t.range();
            let [hx, hy] = t.half_extents();
            let hfield = spec
                .add_hfield()
                .with_name(GROUND)
                .with_size([hx, hy, (hi - lo).max(1e-6), 0.1])
                .with_nrow(t.nrow as i32)
                .with_ncol(t.ncol as i32);
            hfield.set_userdata(normalised(t));
            spec.world_body_mut()
                .add_geom()
                .with_name(GROUND)
                .with_type(MjtGeomBase::mjGEOM_HFIELD)
                .with_hfieldname(GROUND)
                .with_pos([0.0, 0.0, lo])
                .with_rgba(GROUND_RGBA)
                .with_contype(0)
                .with_conaffinity(1);
        }
    }
}

/// Writes the terrain's heights into the compiled model, exactly as generated (the compiler
/// may rescale user data), normalised to [0, 1] as MuJoCo stores them:
/// height = geom z + value · size[2].
pub(crate) fn fill_height_field(model: &mut MjModel, ground: Ground) {
    let Ground::Terrain(t) = ground else { return };
    let id =
        model.name_to_id(MjtObjBase::mjOBJ_HFIELD, GROUND).expect("the ground height field was just added");
    let adr = model.hfield_adr()[id] as usize;
    let values = normalised(t);
    model.hfield_data_mut()[adr..adr + values.len()].copy_from_slice(&values);
}

fn normalised(t: &Terrain) -> Vec<f32> {
    let (lo, hi) = t.range();
    let range = (hi - lo).max(1e-6);
    t.heights.iter().map(|h| ((h - lo) / range) as f32).collect()
}
