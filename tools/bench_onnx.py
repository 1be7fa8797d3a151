#!/usr/bin/env python3
"""Side-by-side latency of the seed-sized actor at batch 1: tract (criterion median of
`cargo bench -p wqm-policy --bench policy_step`) against onnxruntime on the same file, one thread
each, on this machine.

    pip install onnxruntime numpy
    python3 tools/bench_onnx.py [--skip-cargo]
"""
import json
import pathlib
import subprocess
import sys
import time

import numpy as np
import onnxruntime as ort

ROOT = pathlib.Path(__file__).resolve().parents[1]
MODEL = ROOT / "policy/tests/fixtures/seed_actor.onnx"


def main():
    if "--skip-cargo" not in sys.argv:
        subprocess.run(["cargo", "bench", "-p", "wqm-policy", "--bench", "policy_step"], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL)
    est = json.loads((ROOT / "target/criterion/seed_actor_inference/new/estimates.json").read_text())
    ours = est["median"]["point_estimate"] / 1000.0
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(MODEL), opts, providers=["CPUExecutionProvider"])
    obs = np.sin(np.arange(125, dtype=np.float32) * 0.37)[None, :]
    feeds = {"obs": obs}
    for _ in range(2000):
        sess.run(None, feeds)
    # onnxruntime's batch-1 latency varies a lot between rounds on this machine (seen: 18 to
    # 67 us); take five rounds of 31 batches and compare against its best round.
    rounds = []
    for _ in range(5):
        batches = []
        for _ in range(31):
            n = 2000
            start = time.perf_counter_ns()
            for _ in range(n):
                sess.run(None, feeds)
            batches.append((time.perf_counter_ns() - start) / n / 1000.0)
        rounds.append(float(np.median(batches)))
    theirs = min(rounds)
    print(f"onnxruntime {ort.__version__} (one thread, Python call included); round medians {', '.join(f'{r:.2f}' for r in rounds)}")
    print("medians in microseconds; onnxruntime: its best round")
    print(f"{'benchmark':24} {'tract':>8} {'onnxruntime':>12} {'ratio':>6}")
    print(f"{'seed_actor_inference':24} {ours:8.2f} {theirs:12.2f} {ours / theirs:6.2f}")


if __name__ == "__main__":
    main()
