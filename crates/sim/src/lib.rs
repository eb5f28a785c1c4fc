pub use mujoco_rs;
