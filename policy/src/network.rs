//! One ONNX network run by tract: loaded, checked and optimised once, then run per policy step.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use tract_onnx::pb;
use tract_onnx::prelude::*;

use crate::PolicyError;

/// Name and shape of one network input or output, as the ONNX file declares it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TensorInfo {
    /// Tensor name (`obs`, `actions`, ...).
    pub name: String,
    /// Dimensions; `None` for symbolic ones such as a dynamic batch.
    pub shape: Vec<Option<usize>>,
    /// Dimensions as written (`batch`, `1`, `48`).
    pub dims: Vec<String>,
    /// Features per sample: the last dimension.
    pub features: usize,
}

/// The ONNX operators this runner is tested on, for the error when tract cannot run a file.
pub const TESTED_OPERATORS: &[&str] = &["Gemm", "MatMul", "Add", "Sub", "Div", "Mul", "Elu", "Tanh", "Relu", "Concat", "Identity"];

/// A network ready to run at batch 1.
pub struct Network {
    /// Inputs in graph order (initializers excluded).
    pub inputs: Vec<TensorInfo>,
    /// Outputs in graph order.
    pub outputs: Vec<TensorInfo>,
    /// Default-domain opset.
    pub opset: i64,
    /// `producer_name` of the file.
    pub producer: String,
    /// The file's metadata properties.
    pub metadata: BTreeMap<String, String>,
    /// Operator types used by the graph, sorted.
    pub operators: Vec<String>,
    /// Execution state kept between runs, so that a policy step reuses tract's buffers.
    state: TypedSimpleState,
}

impl std::fmt::Debug for Network {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Network")
            .field("inputs", &self.inputs)
            .field("outputs", &self.outputs)
            .field("opset", &self.opset)
            .finish()
    }
}

fn tensor_info(v: &pb::ValueInfoProto, what: &str) -> Result<TensorInfo, PolicyError> {
    use pb::tensor_shape_proto::dimension::Value;
    let shape = match v.r#type.as_ref().and_then(|t| t.value.as_ref()) {
        Some(pb::type_proto::Value::TensorType(t)) => t.shape.as_ref().map(|s| s.dim.clone()).unwrap_or_default(),
        _ => Vec::new(),
    };
    let dims: Vec<String> = shape
        .iter()
        .map(|d| match &d.value {
            Some(Value::DimValue(n)) => n.to_string(),
            Some(Value::DimParam(p)) => p.clone(),
            None => "?".to_string(),
        })
        .collect();
    let sizes: Vec<Option<usize>> = shape
        .iter()
        .map(|d| match &d.value {
            Some(Value::DimValue(n)) if *n > 0 => Some(*n as usize),
            _ => None,
        })
        .collect();
    let bad = || PolicyError::Shape {
        tensor: v.name.clone(),
        message: format!("{what} has shape [{}]; expected [batch, features] with a fixed feature count and batch 1 or dynamic", dims.join(", ")),
    };
    let features = match sizes.as_slice() {
        [Some(n)] => *n,
        [batch, Some(n)] if batch.is_none() || *batch == Some(1) => *n,
        _ => return Err(bad()),
    };
    Ok(TensorInfo { name: v.name.clone(), shape: sizes, dims, features })
}

impl Network {
    /// Loads an ONNX file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, PolicyError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| PolicyError::Io { path: path.to_path_buf(), source })?;
        Self::from_bytes(&bytes).map_err(|e| e.in_file(path))
    }

    /// Loads ONNX from memory.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, PolicyError> {
        let mut onnx = tract_onnx::onnx();
        onnx.op_register.insert("Elu", crate::fast_elu::elu);
        let proto = onnx
            .proto_model_for_read(&mut std::io::Cursor::new(bytes))
            .map_err(|e| PolicyError::NotOnnx(format!("{e:#}")))?;
        let graph = proto.graph.as_ref().ok_or_else(|| PolicyError::NotOnnx("the file has no graph".to_string()))?;
        let initializers: std::collections::HashSet<&str> = graph.initializer.iter().map(|i| i.name.as_str()).collect();
        let inputs: Vec<TensorInfo> = graph
            .input
            .iter()
            .filter(|i| !initializers.contains(i.name.as_str()))
            .map(|i| tensor_info(i, "input"))
            .collect::<Result<_, _>>()?;
        let outputs: Vec<TensorInfo> = graph.output.iter().map(|o| tensor_info(o, "output")).collect::<Result<_, _>>()?;
        if inputs.is_empty() || outputs.is_empty() {
            return Err(PolicyError::NotOnnx("the graph has no inputs or no outputs".to_string()));
        }
        let opset = proto.opset_import.iter().find(|o| o.domain.is_empty() || o.domain == "ai.onnx").map_or(0, |o| o.version);
        let mut operators: Vec<String> = graph.node.iter().map(|n| n.op_type.clone()).collect();
        operators.sort();
        operators.dedup();
        let metadata = proto.metadata_props.iter().map(|e| (e.key.clone(), e.value.clone())).collect();
        let unsupported = |e: TractError| PolicyError::Unsupported {
            message: format!("{e:#}"),
            operators: operators.clone(),
        };
        let mut model = onnx.model_for_proto_model(&proto).map_err(unsupported)?;
        for (k, input) in inputs.iter().enumerate() {
            model = model.with_input_fact(k, f32::fact([1, input.features]).into()).map_err(unsupported)?;
        }
        let plan: Arc<TypedRunnableModel> = model.into_optimized().map_err(unsupported)?.into_runnable().map_err(unsupported)?;
        let state = TypedSimpleState::new(&plan).map_err(unsupported)?;
        Ok(Self { inputs, outputs, opset, producer: proto.producer_name.clone(), metadata, operators, state })
    }

    /// Index of an input by name; the error lists the valid ones.
    pub fn input_index(&self, name: &str) -> Result<usize, PolicyError> {
        self.inputs.iter().position(|i| i.name == name).ok_or_else(|| PolicyError::UnknownTensor {
            name: name.to_string(),
            valid: self.inputs.iter().map(|i| i.name.clone()).collect(),
        })
    }

    /// Runs one sample: one slice per input (graph order, `features` floats each); returns every
    /// output, flattened.
    pub fn run(&mut self, inputs: &[&[f32]]) -> Result<Vec<Vec<f32>>, PolicyError> {
        if inputs.len() != self.inputs.len() {
            return Err(PolicyError::Shape {
                tensor: "inputs".to_string(),
                message: format!(
                    "{} given, the network takes {} ({})",
                    inputs.len(),
                    self.inputs.len(),
                    self.inputs.iter().map(|i| i.name.as_str()).collect::<Vec<_>>().join(", ")
                ),
            });
        }
        let mut values = TVec::new();
        for (info, data) in self.inputs.iter().zip(inputs) {
            if data.len() != info.features {
                return Err(PolicyError::Shape {
                    tensor: info.name.clone(),
                    message: format!("{} values given, expected {}", data.len(), info.features),
                });
            }
            let t = Tensor::from_shape(&[1, info.features], data).map_err(|e| PolicyError::Runtime(format!("{e:#}")))?;
            values.push(t.into_tvalue());
        }
        let out = self.state.run(values).map_err(|e| PolicyError::Runtime(format!("{e:#}")))?;
        out.iter()
            .map(|v| {
                v.to_plain_array_view::<f32>().map(|a| a.iter().copied().collect()).map_err(|e| PolicyError::Runtime(format!("{e:#}")))
            })
            .collect()
    }
}
