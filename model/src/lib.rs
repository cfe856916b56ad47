//! scenefilter-model: the multi-task recurrent perception network in burn, its losses and
//! metrics, the CARLA dataset reader, Corrupted CARLA and the CARLA-like scene generator.

pub mod agreement;
pub mod backend;
pub mod data;
pub mod device;
pub mod error;
pub mod eval;
pub mod loss;
pub mod metrics;
pub mod net;
pub mod pose;
pub mod train;
pub mod viz;
pub mod weights;
