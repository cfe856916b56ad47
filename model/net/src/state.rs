//! The streaming state of [`SceneFilter`](crate::SceneFilter): the ConvLSTM's h, c and the
//! ego-motion LSTM's h, c, plus how many frames the stream has seen. It can be created (empty:
//! zeros on first use), reset, cloned, detached and saved to / loaded from a JSON file.

use std::path::Path;

use burn::nn::LstmState;
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::backend::{tensor_from_vec, tensor_to_vec};
use crate::error::{ModelError, Result};
use crate::geometric_filter::ConvLstmState;

/// Recurrent state of one camera stream.
#[derive(Clone, Debug, Default)]
pub struct State {
    pub(crate) geometric: Option<ConvLstmState>,
    pub(crate) ego: Option<LstmState<2>>,
    pub(crate) frames_seen: u64,
}

/// A tensor as plain data, for the state file.
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
struct PlainTensor {
    shape: Vec<usize>,
    values: Vec<f32>,
}

/// The state as plain data (what [`State::save`] writes).
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
struct PlainState {
    frames_seen: u64,
    geometric_hidden: Option<PlainTensor>,
    geometric_cell: Option<PlainTensor>,
    ego_hidden: Option<PlainTensor>,
    ego_cell: Option<PlainTensor>,
}

fn plain<const D: usize>(t: &Tensor<D>) -> PlainTensor {
    let (values, shape) = tensor_to_vec(t.clone());
    PlainTensor {
        shape: shape.to_vec(),
        values,
    }
}

fn from_plain<const D: usize>(
    name: &'static str,
    p: PlainTensor,
    device: &Device,
) -> Result<Tensor<D>> {
    let shape: [usize; D] = p.shape.clone().try_into().map_err(|_| ModelError::Shape {
        name,
        expected: format!("rank {D}"),
        actual: p.shape.clone(),
    })?;
    tensor_from_vec(name, p.values, shape, device)
}

impl State {
    /// An empty state: the next frame starts a new stream (h, c are zero).
    pub fn new() -> Self {
        Self::default()
    }

    /// Forget everything: the next frame starts a new stream (identity pose, zero h, c).
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Frames stepped through since creation or the last reset.
    pub fn frames_seen(&self) -> u64 {
        self.frames_seen
    }

    /// Whether no frame has been seen yet (the next one gets identity motion).
    pub fn is_empty(&self) -> bool {
        self.frames_seen == 0
    }

    /// The same state cut off from the autodiff graph (truncated backpropagation through time).
    pub fn detach(&self) -> Self {
        Self {
            geometric: self.geometric.as_ref().map(|s| ConvLstmState {
                hidden: s.hidden.clone().detach(),
                cell: s.cell.clone().detach(),
            }),
            ego: self
                .ego
                .as_ref()
                .map(|s| LstmState::new(s.cell.clone().detach(), s.hidden.clone().detach())),
            frames_seen: self.frames_seen,
        }
    }

    /// Writes the state to `path` as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let data = PlainState {
            frames_seen: self.frames_seen,
            geometric_hidden: self.geometric.as_ref().map(|s| plain(&s.hidden)),
            geometric_cell: self.geometric.as_ref().map(|s| plain(&s.cell)),
            ego_hidden: self.ego.as_ref().map(|s| plain(&s.hidden)),
            ego_cell: self.ego.as_ref().map(|s| plain(&s.cell)),
        };
        let json = serde_json::to_vec(&data).map_err(|source| ModelError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        std::fs::write(path, json).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads a state written by [`State::save`] onto `device`.
    pub fn load(path: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let data: PlainState =
            serde_json::from_slice(&bytes).map_err(|source| ModelError::Json {
                path: path.to_path_buf(),
                source,
            })?;
        let geometric = match (data.geometric_hidden, data.geometric_cell) {
            (Some(h), Some(c)) => Some(ConvLstmState {
                hidden: from_plain("state.geometric_hidden", h, device)?,
                cell: from_plain("state.geometric_cell", c, device)?,
            }),
            (None, None) => None,
            _ => {
                return Err(ModelError::State(format!(
                    "{}: geometric_hidden and geometric_cell must both be present or both absent",
                    path.display()
                )))
            }
        };
        let ego = match (data.ego_hidden, data.ego_cell) {
            (Some(h), Some(c)) => {
                if h.shape != c.shape {
                    return Err(ModelError::State(format!(
                        "{}: ego_hidden {:?} and ego_cell {:?} differ in shape",
                        path.display(),
                        h.shape,
                        c.shape
                    )));
                }
                Some(LstmState::new(
                    from_plain("state.ego_cell", c, device)?,
                    from_plain("state.ego_hidden", h, device)?,
                ))
            }
            (None, None) => None,
            _ => {
                return Err(ModelError::State(format!(
                    "{}: ego_hidden and ego_cell must both be present or both absent",
                    path.display()
                )))
            }
        };
        Ok(Self {
            geometric,
            ego,
            frames_seen: data.frames_seen,
        })
    }
}
