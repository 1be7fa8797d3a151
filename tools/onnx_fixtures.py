#!/usr/bin/env python3
"""ONNX policies in the export styles our users bring, with onnxruntime reference outputs.

Writes policy/tests/fixtures/<name>.onnx and <name>.json (inputs and onnxruntime outputs for
random samples) for:
  rsl_rl        opset 18, input `obs` [batch, n] with a dynamic batch, observation normaliser
                baked in as (x - mean) / (std + 0.01), Gemm + Elu layers, output `actions`;
  isaaclab      opset 11, fixed batch 1, MatMul + Add layers with Tanh;
  student       one graph, two inputs (`obs` [1, 93] and `history` [1, 10 * 70]): an MLP history
                encoder to a latent z of 32, Concat with obs, Relu actor to 22 actions;
  encoder / actor  the same student as two files (history -> latent, [obs, latent] -> actions);
  seed_actor    the 125-512-256-128-22 Elu actor of the benchmark (batch 1);
  seed_student  the seed's contract for the wqm (obs 93, history 810 -> 22 actions), small layers;
  nan_actor     the same interface with a NaN weight, for the fault tests;
  seed_encoder / seed_actor_latent  seed_student as two files;
  unsupported   an operator from an unknown domain, for the load-error test.
Weights come from a seeded generator, so the files are reproducible.

    pip install onnx onnxruntime numpy
    python3 tools/onnx_fixtures.py
"""
import json
import pathlib

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = ROOT / "policy/tests/fixtures"
RNG = np.random.default_rng(20261214)


def init(name, array):
    return numpy_helper.from_array(np.asarray(array, dtype=np.float32), name)


def mlp(prefix, x, sizes, act, style, nodes, inits):
    """Dense layers x -> sizes[1] -> ... -> sizes[-1]; activation after all but the last."""
    for k in range(len(sizes) - 1):
        w = RNG.normal(0, 1 / np.sqrt(sizes[k]), (sizes[k], sizes[k + 1]))
        b = RNG.normal(0, 0.1, sizes[k + 1])
        wn, bn, y = f"{prefix}_w{k}", f"{prefix}_b{k}", f"{prefix}_h{k}"
        if style == "gemm":
            # torch.onnx exports nn.Linear as Gemm(x, W^T) with transB = 1.
            inits += [init(wn, w.T), init(bn, b)]
            nodes.append(helper.make_node("Gemm", [x, wn, bn], [y], transB=1))
        else:
            inits += [init(wn, w), init(bn, b)]
            nodes.append(helper.make_node("MatMul", [x, wn], [y + "_mm"]))
            nodes.append(helper.make_node("Add", [y + "_mm", bn], [y]))
        x = y
        if k < len(sizes) - 2:
            a = f"{prefix}_a{k}"
            nodes.append(helper.make_node(act, [x], [a]))
            x = a
    return x


def save(name, nodes, inits, inputs, outputs, opset, metadata=None):
    graph = helper.make_graph(nodes, name, inputs, outputs, inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="wqm-fixtures")
    model.ir_version = 8
    for k, v in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    path = OUT / f"{name}.onnx"
    onnx.save(model, path)
    return path


def reference(name, path, feeds):
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    outs = sess.run(None, feeds)
    data = {
        "generator": f"tools/onnx_fixtures.py, onnxruntime {ort.__version__}",
        "inputs": {k: v.tolist() for k, v in feeds.items()},
        "outputs": {o.name: r.tolist() for o, r in zip(sess.get_outputs(), outs)},
    }
    (OUT / f"{name}.json").write_text(json.dumps(data))
    print(f"{name}: inputs {[(k, v.shape) for k, v in feeds.items()]}, outputs {[r.shape for r in outs]}")


def rsl_rl():
    n, nodes, inits = 48, [], []
    mean, std = RNG.normal(0, 1, n), RNG.uniform(0.5, 2.0, n)
    inits += [init("norm_mean", mean), init("norm_std_eps", std + 0.01)]
    nodes.append(helper.make_node("Sub", ["obs", "norm_mean"], ["centred"]))
    nodes.append(helper.make_node("Div", ["centred", "norm_std_eps"], ["normalised"]))
    y = mlp("actor", "normalised", [n, 64, 64, 12], "Elu", "gemm", nodes, inits)
    nodes.append(helper.make_node("Identity", [y], ["actions"]))
    inp = [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", n])]
    out = [helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["batch", 12])]
    path = save("rsl_rl", nodes, inits, inp, out, 18, {"exporter": "rsl_rl-style", "policy_dt": "0.02"})
    reference("rsl_rl", path, {"obs": RNG.normal(0, 2, (5, n)).astype(np.float32)})


def isaaclab():
    n, nodes, inits = 40, [], []
    y = mlp("actor", "obs", [n, 32, 32, 10], "Tanh", "matmul", nodes, inits)
    nodes.append(helper.make_node("Identity", [y], ["actions"]))
    inp = [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, n])]
    out = [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 10])]
    path = save("isaaclab", nodes, inits, inp, out, 11)
    reference("isaaclab", path, {"obs": RNG.normal(0, 1, (1, n)).astype(np.float32)})


def student():
    n_obs, n_hist, n_z = 93, 10 * 70, 32
    # One graph, two inputs.
    nodes, inits = [], []
    z = mlp("enc", "history", [n_hist, 128, n_z], "Elu", "gemm", nodes, inits)
    nodes.append(helper.make_node("Concat", ["obs", z], ["actor_in"], axis=1))
    y = mlp("actor", "actor_in", [n_obs + n_z, 128, 64, 22], "Relu", "gemm", nodes, inits)
    nodes.append(helper.make_node("Identity", [y], ["actions"]))
    inp = [
        helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, n_obs]),
        helper.make_tensor_value_info("history", TensorProto.FLOAT, [1, n_hist]),
    ]
    out = [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 22])]
    path = save("student", nodes, inits, inp, out, 17)
    feeds = {"obs": RNG.normal(0, 1, (1, n_obs)).astype(np.float32), "history": RNG.normal(0, 1, (1, n_hist)).astype(np.float32)}
    reference("student", path, feeds)
    # The same network as two files: encoder, then actor on [obs, latent].
    enc_nodes = [n for n in nodes if n.output[0].startswith("enc_")]
    enc_inits = [i for i in inits if i.name.startswith("enc_")]
    enc_nodes.append(helper.make_node("Identity", [z], ["latent"]))
    p = save("encoder", enc_nodes, enc_inits, [inp[1]], [helper.make_tensor_value_info("latent", TensorProto.FLOAT, [1, n_z])], 17)
    reference("encoder", p, {"history": feeds["history"]})
    latent = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"]).run(None, {"history": feeds["history"]})[0]
    act_nodes = [n for n in nodes if not n.output[0].startswith("enc_")]
    act_nodes[0] = helper.make_node("Concat", ["obs", "latent"], ["actor_in"], axis=1)
    act_inits = [i for i in inits if i.name.startswith("actor_")]
    act_inp = [inp[0], helper.make_tensor_value_info("latent", TensorProto.FLOAT, [1, n_z])]
    p = save("actor", act_nodes, act_inits, act_inp, out, 17)
    reference("actor", p, {"obs": feeds["obs"], "latent": latent})


def seed_actor():
    nodes, inits = [], []
    y = mlp("actor", "obs", [125, 512, 256, 128, 22], "Elu", "gemm", nodes, inits)
    nodes.append(helper.make_node("Identity", [y], ["actions"]))
    inp = [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 125])]
    out = [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 22])]
    path = save("seed_actor", nodes, inits, inp, out, 18)
    reference("seed_actor", path, {"obs": RNG.normal(0, 1, (1, 125)).astype(np.float32)})


def seed_student():
    """The seed's contract shape for the wqm robot: obs 93 (o_t 81 + command 12), history of
    10 frames of o_t (810) -> latent 32, actor on [obs, latent] (125) -> 22 actions (Tanh head,
    small hidden layers to keep the file small)."""
    nodes, inits = [], []
    z = mlp("enc", "history", [810, 64, 32], "Elu", "gemm", nodes, inits)
    nodes.append(helper.make_node("Concat", ["obs", z], ["actor_in"], axis=1))
    y = mlp("actor", "actor_in", [125, 64, 22], "Elu", "gemm", nodes, inits)
    nodes.append(helper.make_node("Tanh", [y], ["actions"]))
    inp = [
        helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 93]),
        helper.make_tensor_value_info("history", TensorProto.FLOAT, [1, 810]),
    ]
    out = [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 22])]
    path = save("seed_student", nodes, inits, inp, out, 17)
    reference("seed_student", path, {"obs": RNG.normal(0, 1, (1, 93)).astype(np.float32),
                                     "history": RNG.normal(0, 1, (1, 810)).astype(np.float32)})


def unsupported():
    """A graph with an operator no runtime knows (custom domain), for the load-error test."""
    node = helper.make_node("WqmMadeUpOp", ["obs"], ["actions"], domain="com.wqm.test")
    graph = helper.make_graph([node], "unsupported",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 4])],
                              [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 4])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17), helper.make_opsetid("com.wqm.test", 1)])
    model.ir_version = 8
    onnx.save(model, OUT / "unsupported.onnx")


def seed_two_files():
    """seed_student's shape as two files: seed_encoder (history 810 -> latent 32) and
    seed_actor_latent ([obs 93, latent 32] -> 22)."""
    nodes, inits = [], []
    z = mlp("enc", "history", [810, 64, 32], "Elu", "gemm", nodes, inits)
    nodes.append(helper.make_node("Identity", [z], ["latent"]))
    hist = helper.make_tensor_value_info("history", TensorProto.FLOAT, [1, 810])
    lat = helper.make_tensor_value_info("latent", TensorProto.FLOAT, [1, 32])
    p = save("seed_encoder", nodes, inits, [hist], [lat], 17)
    h = RNG.normal(0, 1, (1, 810)).astype(np.float32)
    reference("seed_encoder", p, {"history": h})
    latent = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"]).run(None, {"history": h})[0]
    nodes, inits = [helper.make_node("Concat", ["obs", "latent"], ["actor_in"], axis=1)], []
    y = mlp("actor", "actor_in", [125, 64, 22], "Elu", "gemm", nodes, inits)
    nodes.append(helper.make_node("Tanh", [y], ["actions"]))
    obs = helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 93])
    out = [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 22])]
    p = save("seed_actor_latent", nodes, inits, [obs, lat], out, 17)
    reference("seed_actor_latent", p, {"obs": RNG.normal(0, 1, (1, 93)).astype(np.float32), "latent": latent})


def nan_actor():
    """Same interface as seed_student, but a weight is NaN: every action is NaN (fault tests)."""
    w1 = RNG.normal(0, 0.1, (93, 22))
    w1[5, :] = np.nan
    w2 = RNG.normal(0, 0.01, (810, 22))
    inits = [init("w1", w1), init("w2", w2)]
    nodes = [
        helper.make_node("MatMul", ["obs", "w1"], ["a1"]),
        helper.make_node("MatMul", ["history", "w2"], ["a2"]),
        helper.make_node("Add", ["a1", "a2"], ["actions"]),
    ]
    inp = [
        helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 93]),
        helper.make_tensor_value_info("history", TensorProto.FLOAT, [1, 810]),
    ]
    out = [helper.make_tensor_value_info("actions", TensorProto.FLOAT, [1, 22])]
    save("nan_actor", nodes, inits, inp, out, 17)


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    rsl_rl()
    isaaclab()
    student()
    seed_actor()
    seed_student()
    nan_actor()
    seed_two_files()
    unsupported()
