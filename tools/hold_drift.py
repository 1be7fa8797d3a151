#!/usr/bin/env python3
"""How far the trunk moves after the EE's closest approach to its target, per `wqm compare` run.

Usage: python3 tools/hold_drift.py RUN_DIR [RUN_DIR ...]

Each RUN_DIR is the `--out` of `wqm compare` without `--no-steps` (it reads `trials.csv` and
`steps.csv`). Per controller, over the trials that survived and whose EE came within 5 cm of the
target at some logged step, it prints how many there are, the median and mean horizontal
distance the trunk's origin moved from the step of the closest approach to the last logged step,
and the median growth of the EE position error over the same span. A controller that holds a
target it has reached moves its trunk by millimetres; one whose wheels drift after reaching moves
it by tenths of a metre, and its error grows with it. Needs pandas and numpy.
"""
import sys

import numpy as np
import pandas as pd

NEAR_M = 0.05


def drift(run_dir):
    trials = pd.read_csv(f"{run_dir}/trials.csv")
    steps = pd.read_csv(f"{run_dir}/steps.csv").sort_values("t_s")
    survived = set(zip(trials.controller[trials.success == 1], trials.trial[trials.success == 1]))
    for controller, by_trial in steps.groupby("controller"):
        travel, growth = [], []
        for trial, g in by_trial.groupby("trial"):
            if (controller, trial) not in survived:
                continue
            e = g.ee_pos_err_m.to_numpy()
            i = int(e.argmin())
            if e[i] >= NEAR_M:
                continue
            x, y = g.base_x_m.to_numpy(), g.base_y_m.to_numpy()
            travel.append(float(np.hypot(x[-1] - x[i], y[-1] - y[i])))
            growth.append(float(e[-1] - e[i]))
        n = len(travel)
        if n == 0:
            print(f"{run_dir} {controller}: no surviving trial came within {NEAR_M} m")
            continue
        print(
            f"{run_dir} {controller}: {n} trials within {NEAR_M} m at some step; trunk moved after the closest "
            f"approach: median {np.median(travel):.3f} m, mean {np.mean(travel):.3f} m; "
            f"EE error growth: median {np.median(growth):.3f} m"
        )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for d in sys.argv[1:]:
        drift(d)
