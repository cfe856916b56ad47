//! scenefilter-model: the multi-task recurrent perception network in burn, its losses and
//! metrics, the CARLA dataset reader, Corrupted CARLA and the CARLA-like scene generator.

pub mod data;
pub mod backend;
pub mod error;
pub mod loss;
pub mod metrics;
pub mod net;
pub mod pose;
pub mod weights;
pub mod eval;
pub mod train;
