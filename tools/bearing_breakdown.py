#!/usr/bin/env python3
"""Trials of one `wqm compare` run grouped by the target's bearing off the trunk's first heading.

Usage: python3 tools/bearing_breakdown.py RUN_DIR [RUN_DIR ...]

Each RUN_DIR is the `--out` of `wqm compare` without `--no-steps` (it reads `trials.csv` and
`steps.csv`). Per controller and bearing bin (0-45, 45-90, 90-135, 135-180 degrees, measured
from the trunk's heading at the first logged step to the target's ground position, as seen from
the trunk), it prints the trials, how many survived (no failure), how many reached the target
(`reached`), the survivors' mean final EE position and orientation errors, and the median of
each trial's largest turn toward the target (the trunk's yaw change from its first heading, in
degrees, signed positive toward the side the target lies on), and the survivors' median
horizontal distance from the trunk to the target at the first and at the last logged step (a
trunk that turns and then drives away from the target ends farther than it started). A last
line gives that turn's median and largest value over all trials beyond 90 degrees. Needs
pandas and numpy.
"""
import math
import sys

import numpy as np
import pandas as pd

BINS = [(0, 45), (45, 90), (90, 135), (135, 180.001)]


def yaw_of(qx, qy, qz, qw):
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def breakdown(run_dir):
    trials = pd.read_csv(f"{run_dir}/trials.csv")
    steps = pd.read_csv(f"{run_dir}/steps.csv")
    steps = steps.sort_values("t_s")
    first = steps.groupby(["controller", "trial"]).head(1).set_index(["controller", "trial"])
    last = steps.groupby(["controller", "trial"]).tail(1).set_index(["controller", "trial"])
    yaws = {
        k: np.unwrap(np.arctan2(2.0 * (g.base_qw * g.base_qz + g.base_qx * g.base_qy), 1.0 - 2.0 * (g.base_qy**2 + g.base_qz**2)).to_numpy())
        for k, g in steps.groupby(["controller", "trial"])
    }
    rows = []
    for _, t in trials.iterrows():
        s = first.loc[(t["controller"], t["trial"])]
        yaw = yaw_of(s["base_qx"], s["base_qy"], s["base_qz"], s["base_qw"])
        dx, dy = s["target_x_m"] - s["base_x_m"], s["target_y_m"] - s["base_y_m"]
        signed = math.degrees(math.atan2(dy, dx) - yaw) % 360.0
        signed = signed - 360.0 if signed > 180.0 else signed
        bearing = abs(signed)
        turned = np.degrees(yaws[(t["controller"], t["trial"])] - yaw)
        turn = float(np.max(turned if signed >= 0.0 else -turned))
        e = last.loc[(t["controller"], t["trial"])]
        rows.append({
            "controller": t["controller"],
            "bearing_deg": bearing,
            "distance_m": math.hypot(dx, dy),
            "survived": pd.isna(t["failure_reason"]) or t["failure_reason"] == "",
            "reached": bool(t["reached"]),
            "d_p": t["ee_pos_err_m"],
            "d_theta": t["ee_rot_err_rad"],
            "turn_deg": turn,
            "end_distance_m": math.hypot(e["target_x_m"] - e["base_x_m"], e["target_y_m"] - e["base_y_m"]),
        })
    df = pd.DataFrame(rows)
    print(f"## {run_dir}")
    print("| controller | bearing deg | trials | survived | reached | survivors' d_p m | d_theta rad | largest turn toward it deg (median) | trunk to target m, first -> last step (survivors' median) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    for c, g in df.groupby("controller", sort=False):
        for lo, hi in BINS:
            b = g[(g.bearing_deg >= lo) & (g.bearing_deg < hi)]
            alive = b[b.survived]
            d_p = f"{alive.d_p.mean():.3f}" if len(alive) else "-"
            d_t = f"{alive.d_theta.mean():.3f}" if len(alive) else "-"
            turn = f"{b.turn_deg.median():.0f}" if len(b) else "-"
            travel = f"{alive.distance_m.median():.2f} -> {alive.end_distance_m.median():.2f}" if len(alive) else "-"
            print(f"| {c} | {lo}-{min(hi, 180):.0f} | {len(b)} | {len(alive)} | {int(b.reached.sum())} | {d_p} | {d_t} | {turn} | {travel} |")
        behind = g[g.bearing_deg > 90.0]
        if len(behind):
            print(f"\n{c}: beyond 90 degrees ({len(behind)} trials), largest turn toward the target: median {behind.turn_deg.median():.0f}, at most {behind.turn_deg.max():.0f} degrees\n")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for d in sys.argv[1:]:
        breakdown(d)
