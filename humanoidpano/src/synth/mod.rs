//! The synthetic humanoid world: procedural indoor scenes, a walking humanoid, panorama / Mid-360 / BEV
//! ground-truth renderers. Deterministic from a seed; no file formats (`hpano synth` records it).

pub mod raycast;
pub mod scene;
pub mod texture;
