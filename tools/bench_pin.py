#!/usr/bin/env python3
"""Side-by-side timing of one WBC tick's worth of model work: wqm-models against Pinocchio.

Runs, in one go on the same machine:
  1. `cargo bench -p wqm-models --bench model_tick` (criterion; medians read from target/criterion),
  2. tools/pin_tick_bench.cpp compiled against the `pin` wheel (Pinocchio's own C++ build with its
     explicit template instantiations), on the same robot, the same state recipe and the same frames,
and prints both medians and their ratio.

    pip install pin cmeel-eigen cmeel-urdfdom-headers
    python3 tools/bench_pin.py [--skip-cargo]
"""
import json
import math
import pathlib
import site
import subprocess
import sys
import tomllib

import numpy as np
import pinocchio as pin

ROOT = pathlib.Path(__file__).resolve().parents[1]
URDF = ROOT / "models/robots/wqm/wqm.urdf"
TOML = ROOT / "models/robots/wqm/wqm.toml"
BENCHES = ["tick", "tick_all_terms", "forward_kinematics_frames", "crba", "rnea", "nonlinear_effects"]


def prefix():
    for p in site.getsitepackages():
        cand = pathlib.Path(p) / "cmeel.prefix"
        if cand.exists():
            return cand
    sys.exit("cmeel.prefix not found: pip install pin cmeel-eigen cmeel-urdfdom-headers")


def build(binary):
    p = prefix()
    defs = [
        "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
        "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
        "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", "-DPINOCCHIO_WITH_URDFDOM",
        "-DPINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3", "-DPINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0",
        "-DPINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0",
    ]
    inc = [f"-I{p}/include", f"-I{p}/include/eigen3", f"-I{p}/include/urdfdom_headers", f"-I{p}/include/urdfdom"]
    cmd = ["g++", "-O3", "-DNDEBUG", "-std=c++17", *defs, *inc, str(ROOT / "tools/pin_tick_bench.cpp"),
           "-o", str(binary), f"-L{p}/lib", "-lpinocchio_default", "-lpinocchio_parsers", f"-Wl,-rpath,{p}/lib"]
    subprocess.run(cmd, check=True)


def state(model):
    """The state recipe of models/benches/model_tick.rs, in Pinocchio's layout."""
    spec = tomllib.loads(TOML.read_text())
    stand = spec["poses"]["stand"]["joints"]
    q = pin.neutral(model)
    q[2] = 0.51
    q[3], q[4] = 0.05, -0.03
    q[6] = math.sqrt(1 - 0.05**2 - 0.03**2)
    for k, name in enumerate(model.names[2:]):
        j = model.joints[model.getJointId(name)]
        angle = stand.get(name, 0.0) + 0.1 * math.sin((7 + k) * 0.7)  # our idx_q = 7 + k
        if j.nq == 1:
            q[j.idx_q] = angle
        else:
            q[j.idx_q], q[j.idx_q + 1] = math.cos(angle), math.sin(angle)
    v = np.array([0.3 * math.cos(1.3 * i) for i in range(model.nv)])
    frames = [spec["ee_frame"], *spec["wheels"]["center_frames"]]
    return q, v, frames


def criterion_median_us(name):
    est = json.loads((ROOT / f"target/criterion/{name}/new/estimates.json").read_text())
    return est["median"]["point_estimate"] / 1000.0


def main():
    if "--skip-cargo" not in sys.argv:
        subprocess.run(["cargo", "bench", "-p", "wqm-models", "--bench", "model_tick"], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL)
    binary = ROOT / "target/pin_tick_bench"
    if not binary.exists():
        build(binary)
    model = pin.buildModelFromUrdf(str(URDF), pin.JointModelFreeFlyer())
    q, v, frames = state(model)
    out = subprocess.run([str(binary), str(URDF), ",".join(repr(float(x)) for x in q), ",".join(repr(float(x)) for x in v), *frames],
                         check=True, capture_output=True, text=True).stdout
    theirs = dict((line.split()[0], float(line.split()[1])) for line in out.splitlines())
    print(f"pinocchio {pin.__version__}; medians in microseconds")
    print(f"{'benchmark':28} {'wqm-models':>11} {'pinocchio':>10} {'ratio':>6}")
    for name in BENCHES:
        ours = criterion_median_us(name)
        print(f"{name:28} {ours:11.3f} {theirs[name]:10.3f} {ours / theirs[name]:6.2f}")


if __name__ == "__main__":
    main()
