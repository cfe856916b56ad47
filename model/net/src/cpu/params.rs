//! The parameters of a [`SceneFilter`] as plain row-major `f32` buffers, named by their module
//! path (`encoder.convs.0.weight`, `seg_decoder.stages.1.norm.running_var`, ...), read out of
//! the burn module with a visitor and written back into it with a mapper, so the CPU engine
//! works on buffers and the weights are still saved as the burn module. The plan
//! ([`super::plan`]) finds a tensor by its parameter id, the one weight mapping.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::prelude::*;

use crate::backend::tensor_to_vec;
use crate::error::{ModelError, Result};
use crate::scene_filter::SceneFilter;

/// Every float tensor of a [`SceneFilter`] in visiting order, parameters and BatchNorm running
/// statistics alike (`is_buffer` tells them apart).
#[derive(Clone, Debug, Default)]
pub struct ParamStore {
    /// Module path of each tensor.
    pub names: Vec<String>,
    /// Shape of each tensor.
    pub shapes: Vec<Vec<usize>>,
    /// Values of each tensor, row-major.
    pub values: Vec<Vec<f32>>,
    /// Parameter id of each tensor.
    pub ids: Vec<ParamId>,
}

impl ParamStore {
    /// Reads every float tensor of `model`.
    pub fn from_model(model: &SceneFilter) -> Self {
        let mut reader = Reader {
            path: Vec::new(),
            store: ParamStore::default(),
        };
        model.visit(&mut reader);
        let mut store = reader.store;
        // A visitor reads a running statistic without its pending update (burn applies the
        // last training forward's update lazily): take the synced values.
        for (s, stage) in model.seg_decoder.stages.iter().enumerate() {
            let norm = &stage.norm;
            for (field, value) in [
                ("running_mean", norm.running_mean.value_sync()),
                ("running_var", norm.running_var.value_sync()),
            ] {
                if let Ok(i) = store.index(&format!("seg_decoder.stages.{s}.norm.{field}")) {
                    store.values[i] = tensor_to_vec(value).0;
                }
            }
        }
        store
    }

    /// Index of the tensor at `name`.
    pub fn index(&self, name: &str) -> Result<usize> {
        self.names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| ModelError::Config {
                field: "cpu",
                reason: format!("the network has no tensor {name}"),
            })
    }

    /// Index of the tensor with parameter id `id`.
    pub fn at(&self, id: &ParamId) -> usize {
        self.ids
            .iter()
            .position(|i| i == id)
            .expect("every parameter of the module was read into the store")
    }

    /// Whether tensor `i` is a BatchNorm running statistic (a buffer, not trained).
    pub fn is_buffer(&self, i: usize) -> bool {
        let n = &self.names[i];
        n.ends_with("running_mean") || n.ends_with("running_var")
    }

    /// Zeroed buffers of the same shapes (for gradients).
    pub fn zeros_like(&self) -> Vec<Vec<f32>> {
        self.values.iter().map(|v| vec![0.0; v.len()]).collect()
    }

    /// `model` with every tensor replaced by this store's values (same ids, same
    /// require-grad state), so it can be saved or evaluated with burn.
    pub fn write_into(&self, model: SceneFilter) -> SceneFilter {
        let mut writer = Writer {
            path: Vec::new(),
            store: self,
        };
        model.map(&mut writer)
    }
}

struct Reader {
    path: Vec<String>,
    store: ParamStore,
}

impl ModuleVisitor for Reader {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let (values, shape) = tensor_to_vec(param.val());
        self.store.names.push(self.path.join("."));
        self.store.shapes.push(shape.to_vec());
        self.store.values.push(values);
        self.store.ids.push(param.id);
    }
}

struct Writer<'a> {
    path: Vec<String>,
    store: &'a ParamStore,
}

impl ModuleMapper for Writer<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let name = self.path.join(".");
        let Ok(i) = self.store.index(&name) else {
            return param;
        };
        let values = self.store.values[i].clone();
        param.map(|old| {
            let shape: [usize; D] = old.dims();
            let device = old.device();
            let fresh = Tensor::<D>::from_data(TensorData::new(values, shape), &device);
            if old.is_require_grad() {
                fresh.require_grad()
            } else {
                fresh
            }
        })
    }
}
