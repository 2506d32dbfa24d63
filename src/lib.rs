//! sparklebake: physically based sparkle maps of metallic and pearlescent paints.
//!
//! A bake runs down the data flow, each stage handing a plain type to the next and never
//! reaching back:
//!
//! | stage | module | takes | gives |
//! | --- | --- | --- | --- |
//! | what a bake is | [`scene`] | flags and scene files ([`scene::Options`]) | [`scene::BakeJob`] |
//! | paint | [`paint`] | a paint file or preset | [`paint::Paint`], SI units |
//! | mesh | [`mesh`] | glTF | [`mesh::Mesh`], world space, metres |
//! | atlas | [`unwrap`] | a `Mesh` | [`unwrap::UvMesh`]: its own UVs or an unwrap |
//! | cells | [`raster`] | a `UvMesh` and a band of rows | [`raster::TexelSet`]: position, normal, area per texel |
//! | physics | [`sparkle`] | one cell's geometry | [`sparkle::Cell`] (`<N>`, the mean) and [`sparkle::Sample`] (the sparkles drawn); knows nothing of meshes |
//! | one layer's cells | [`sparkle::layer`] | a light, a view, the seed; a batch of the raster's texels | [`sparkle::layer::Value`] of each cell: dark by the layer's table, or drawn exactly ([`sparkle::layer::LayerSetup::decide`]) |
//! | one layer | [`bake`] | a `TexelSet`, a [`sparkle::layer::LayerSetup`] | [`bake::LayerMaps`]: planes of [`samples::Samples`] |
//! | files | [`output`] | planes | EXR written band by band, glb, png; every file atomic |
//! | the run | [`job`] | a `BakeJob` | the files, and a [`job::Summary`] of what was done |
//!
//! Beside the flow: [`diff`] compares EXRs (golden tests), [`report`] measures error against run
//! time, [`viewer`] writes the three.js page and renders previews, [`progress`] draws the bar,
//! [`config`] reads TOML with one-line errors, [`shapes`] makes procedural meshes for tests and
//! benchmarks. The model every value follows is `docs/MODEL.md`.

#![deny(unsafe_code)]
// `!(x > 0.0)` is how this crate says "not positive, or NaN": the negation is the point.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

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
