//! sparklebake: physically based sparkle maps of metallic and pearlescent paints.
//!
//! The data flow, one module per stage: paint parameters ([`paint`]) feed the per-cell sparkle
//! model ([`sparkle`]), which knows nothing of meshes.

#![deny(unsafe_code)]

pub mod bake;
pub mod config;
pub mod diff;
pub mod job;
pub mod mesh;
pub mod output;
pub mod paint;
pub mod progress;
pub mod raster;
pub mod report;
pub mod samples;
pub mod scene;
pub mod shapes;
pub mod sparkle;
pub mod unwrap;
pub mod viewer;
