//! ONNX export of a trained actor: `obs -> (obs - mean) / (std + eps) -> Gemm -> Elu -> ... ->
//! Gemm -> actions` (with a residual head `+ MatMul(obs, hold)`), the normaliser baked into the
//! graph (rsl_rl's exporter does the same), the
//! deploy TOML in the model's metadata (`deploy_toml`), a dynamic batch dimension, opset 13.
//! Encoded with tract-onnx's own protobuf types, so what we write is what tract reads.

use prost::Message;
use tract_onnx::pb::{
    attribute_proto::AttributeType, tensor_proto::DataType, tensor_shape_proto::dimension, tensor_shape_proto::Dimension, type_proto,
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto, TensorProto, TensorShapeProto,
    TypeProto, ValueInfoProto,
};

/// One dense layer: `(inputs, outputs, weight [inputs x outputs] row-major, bias)`.
pub type Layer = (usize, usize, Vec<f32>, Vec<f32>);

/// What an MLP export needs.
#[derive(Clone, Debug)]
pub struct MlpExport<'a> {
    /// Input tensor name (`obs` for an actor).
    pub input: &'a str,
    /// Output tensor name (`actions` for an actor).
    pub output: &'a str,
    /// The layers, input first; ELU between them.
    pub layers: &'a [Layer],
    /// Normaliser mean and `std + eps` per input (`None`: no normalisation in the graph).
    pub normalizer: Option<(&'a [f32], &'a [f32])>,
    /// A second input (name, features) concatenated after the normalised first one (the
    /// latent z of a student's actor).
    pub extra_input: Option<(&'a str, usize)>,
    /// A fixed linear map of the raw first input added to the output (`[inputs x outputs]`
    /// row-major: the residual head's hold action, `MatMul` and `Add` in the graph).
    pub skip: Option<&'a [f32]>,
    /// Metadata entries (for example `deploy_toml`).
    pub metadata: &'a [(String, String)],
}

fn value_info(name: &str, features: usize) -> ValueInfoProto {
    let dims = vec![
        Dimension { denotation: String::new(), value: Some(dimension::Value::DimParam("batch".to_string())) },
        Dimension { denotation: String::new(), value: Some(dimension::Value::DimValue(features as i64)) },
    ];
    ValueInfoProto {
        name: name.to_string(),
        r#type: Some(TypeProto {
            denotation: String::new(),
            value: Some(type_proto::Value::TensorType(type_proto::Tensor { elem_type: DataType::Float as i32, shape: Some(TensorShapeProto { dim: dims }) })),
        }),
        doc_string: String::new(),
    }
}

fn initializer(name: &str, dims: &[usize], data: &[f32]) -> TensorProto {
    TensorProto {
        name: name.to_string(),
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Float as i32,
        float_data: data.to_vec(),
        ..Default::default()
    }
}

fn node(op: &str, inputs: &[&str], output: &str, attribute: Vec<AttributeProto>) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.to_string()],
        name: output.to_string(),
        op_type: op.to_string(),
        attribute,
        ..Default::default()
    }
}

/// Checks the layer chain and encodes the ONNX model.
pub fn export_mlp(e: &MlpExport<'_>) -> Result<Vec<u8>, String> {
    let first = e.layers.first().ok_or("an MLP needs at least one layer")?;
    for (k, (i, o, w, b)) in e.layers.iter().enumerate() {
        if w.len() != i * o || b.len() != *o {
            return Err(format!("layer {k}: weight has {} values and bias {}, expected {} and {o}", w.len(), b.len(), i * o));
        }
        if k > 0 && e.layers[k - 1].1 != *i {
            return Err(format!("layer {k} takes {i} inputs, layer {} gives {}", k - 1, e.layers[k - 1].1));
        }
        if let Some(x) = w.iter().chain(b).find(|x| !x.is_finite()) {
            return Err(format!("layer {k} has a non-finite parameter ({x})"));
        }
    }
    let extra = e.extra_input.map_or(0, |(_, d)| d);
    let inputs = first.0.checked_sub(extra).ok_or_else(|| format!("the first layer takes {} inputs, fewer than the extra input's {extra}", first.0))?;
    let mut nodes = Vec::new();
    let mut inits = Vec::new();
    let mut h = e.input.to_string();
    if let Some((mean, scale)) = e.normalizer {
        if mean.len() != inputs || scale.len() != inputs {
            return Err(format!("normaliser has {} means and {} scales, expected {inputs}", mean.len(), scale.len()));
        }
        inits.push(initializer("obs_mean", &[inputs], mean));
        inits.push(initializer("obs_std", &[inputs], scale));
        nodes.push(node("Sub", &[&h, "obs_mean"], "obs_centred", vec![]));
        nodes.push(node("Div", &["obs_centred", "obs_std"], "obs_normalised", vec![]));
        h = "obs_normalised".to_string();
    }
    if let Some((name, _)) = e.extra_input {
        let axis = AttributeProto { name: "axis".to_string(), r#type: AttributeType::Int as i32, i: 1, ..Default::default() };
        nodes.push(node("Concat", &[&h, name], "actor_input", vec![axis]));
        h = "actor_input".to_string();
    }
    let last = e.layers.len() - 1;
    let outputs = e.layers[last].1;
    if let Some(w) = e.skip {
        if w.len() != inputs * outputs {
            return Err(format!("the skip map has {} values, expected {inputs} x {outputs}", w.len()));
        }
        if let Some(x) = w.iter().find(|x| !x.is_finite()) {
            return Err(format!("the skip map has a non-finite entry ({x})"));
        }
    }
    let mlp_out = if e.skip.is_some() { "mlp_actions".to_string() } else { e.output.to_string() };
    for (k, (i, o, w, b)) in e.layers.iter().enumerate() {
        let (wn, bn) = (format!("layer{k}.weight"), format!("layer{k}.bias"));
        inits.push(initializer(&wn, &[*i, *o], w));
        inits.push(initializer(&bn, &[*o], b));
        let out = if k == last { mlp_out.clone() } else { format!("layer{k}.linear") };
        nodes.push(node("Gemm", &[&h, &wn, &bn], &out, vec![]));
        h = out;
        if k < last {
            let act = format!("layer{k}.elu");
            let alpha = AttributeProto { name: "alpha".to_string(), r#type: AttributeType::Float as i32, f: 1.0, ..Default::default() };
            nodes.push(node("Elu", &[&h], &act, vec![alpha]));
            h = act;
        }
    }
    if let Some(w) = e.skip {
        inits.push(initializer("hold.weight", &[inputs, outputs], w));
        nodes.push(node("MatMul", &[e.input, "hold.weight"], "hold_actions", vec![]));
        nodes.push(node("Add", &[&mlp_out, "hold_actions"], e.output, vec![]));
    }
    let graph = GraphProto {
        name: "wqm_actor".to_string(),
        node: nodes,
        initializer: inits,
        input: std::iter::once(value_info(e.input, inputs)).chain(e.extra_input.map(|(n, d)| value_info(n, d))).collect(),
        output: vec![value_info(e.output, e.layers[last].1)],
        ..Default::default()
    };
    let model = ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: 13 }],
        producer_name: "wqm-train".to_string(),
        producer_version: env!("CARGO_PKG_VERSION").to_string(),
        graph: Some(graph),
        metadata_props: e.metadata.iter().map(|(k, v)| StringStringEntryProto { key: k.clone(), value: v.clone() }).collect(),
        ..Default::default()
    };
    Ok(model.encode_to_vec())
}
