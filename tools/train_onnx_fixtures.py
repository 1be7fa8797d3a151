"""onnxruntime's outputs for the trainer's export fixtures (train/tests/fixtures).

Run after `cargo run -p wqm-train --example export_fixture`; writes
student_onnxruntime.json: z = estimator(history), actions = actor(obs, z), per sample.
"""
import json
import pathlib

import numpy as np
import onnxruntime as ort

d = pathlib.Path(__file__).resolve().parent.parent / "train" / "tests" / "fixtures"
inputs = json.loads((d / "student_inputs.json").read_text())
est = ort.InferenceSession(str(d / "student_estimator.onnx"), providers=["CPUExecutionProvider"])
actor = ort.InferenceSession(str(d / "student_actor.onnx"), providers=["CPUExecutionProvider"])
history = np.asarray(inputs["history"], dtype=np.float32)
obs = np.asarray(inputs["obs"], dtype=np.float32)
(z,) = est.run(["z"], {"history": history})
(actions,) = actor.run(["actions"], {"obs": obs, "z": z})
out = {
    "onnxruntime": ort.__version__,
    "z": z.astype(float).tolist(),
    "actions": actions.astype(float).tolist(),
}
(d / "student_onnxruntime.json").write_text(json.dumps(out))
print(f"{len(obs)} samples, actions {actions.shape}, onnxruntime {ort.__version__}")
