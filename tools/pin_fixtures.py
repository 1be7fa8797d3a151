#!/usr/bin/env python3
"""Reference values from Pinocchio for the wqm-models tests.

Writes models/tests/fixtures/pinocchio_<robot>.json for the embedded wqm URDF and the branchy
test URDF: at random states, M (full), h, g, RNEA(q, v, a), every link frame's placement,
world-aligned (LOCAL_WORLD_ALIGNED) Jacobian and classical acceleration Jdot v, the centre of
mass and its Jacobian, and the kinetic energy. Everything is keyed by joint name in Pinocchio's
order; continuous joints are stored as angles (Pinocchio's cos/sin pair is built here).

    pip install pin numpy
    python3 tools/pin_fixtures.py
"""
import json
import pathlib

import numpy as np
import pinocchio as pin

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROBOTS = {
    "wqm": ROOT / "models/robots/wqm/wqm.urdf",
    "branchy": ROOT / "models/tests/urdf/branchy.urdf",
}
STATES = 4


def joint_info(model):
    """(name, idx_q, nq, idx_v, lower, upper) of every actuated joint, in Pinocchio's order."""
    out = []
    for jid in range(2, model.njoints):
        j = model.joints[jid]
        lo = model.lowerPositionLimit[j.idx_q] if j.nq == 1 else -np.pi
        hi = model.upperPositionLimit[j.idx_q] if j.nq == 1 else np.pi
        out.append((model.names[jid], j.idx_q, j.nq, j.idx_v, lo, hi))
    return out


def state(model, rng, joints):
    angles = np.array([rng.uniform(lo, hi) for (_, _, _, _, lo, hi) in joints])
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    base = np.concatenate([rng.uniform(-1, 1, 3), quat])  # x y z qx qy qz qw
    q = pin.neutral(model)
    q[:7] = base
    for (name, iq, nq, _, _, _), a in zip(joints, angles):
        if nq == 1:
            q[iq] = a
        else:
            q[iq], q[iq + 1] = np.cos(a), np.sin(a)
    v = rng.normal(size=model.nv)
    a = rng.normal(size=model.nv)
    return base, angles, q, v, a


def main():
    rng = np.random.default_rng(20261214)
    for robot, path in ROBOTS.items():
        model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        data = model.createData()
        joints = joint_info(model)
        frames = [f for f in model.frames if f.type == pin.FrameType.BODY]
        states = []
        for _ in range(STATES):
            base, angles, q, v, a = state(model, rng, joints)
            M = pin.crba(model, data, q)
            M = np.triu(M) + np.triu(M, 1).T
            h = pin.nonLinearEffects(model, data, q, v).copy()
            g = pin.computeGeneralizedGravity(model, data, q).copy()
            tau = pin.rnea(model, data, q, v, a).copy()
            com = pin.centerOfMass(model, data, q).copy()
            jcom = pin.jacobianCenterOfMass(model, data, q).copy()
            pin.computeJointJacobians(model, data, q)
            pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
            pin.updateFramePlacements(model, data)
            ke = pin.computeKineticEnergy(model, data, q, v)
            fr = {}
            for f in frames:
                fid = model.getFrameId(f.name, pin.FrameType.BODY)
                oMf = data.oMf[fid]
                J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                fr[f.name] = {
                    "position": oMf.translation.tolist(),
                    "rotation": oMf.rotation.tolist(),
                    "jacobian_world_aligned": J.tolist(),
                    "jdot_v_world_aligned": np.concatenate([acc.linear, acc.angular]).tolist(),
                }
            states.append({
                "base": base.tolist(),
                "joint_positions": angles.tolist(),
                "v": v.tolist(),
                "a": a.tolist(),
                "mass_matrix": M.tolist(),
                "nonlinear_effects": h.tolist(),
                "gravity": g.tolist(),
                "rnea": tau.tolist(),
                "com": com.tolist(),
                "com_jacobian": jcom.tolist(),
                "kinetic_energy": float(ke),
                "frames": fr,
            })
        out = {
            "generator": f"tools/pin_fixtures.py, pinocchio {pin.__version__}",
            "robot": robot,
            "urdf": str(path.relative_to(ROOT)),
            "nv": model.nv,
            "joint_names": [j[0] for j in joints],
            "total_mass": float(sum(i.mass for i in model.inertias)),
            "states": states,
        }
        dest = ROOT / f"models/tests/fixtures/pinocchio_{robot}.json"
        dest.write_text(json.dumps(out, separators=(",", ":")))
        print(f"{dest.relative_to(ROOT)}: {len(states)} states, {len(frames)} frames, nv {model.nv}")


if __name__ == "__main__":
    main()
