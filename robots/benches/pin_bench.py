"""Pinocchio timings for the same calls as benches/kinematics.rs; prints JSON ns per call."""
import json
import sys
import time

import numpy as np
import pinocchio as pin

model = pin.buildModelFromUrdf(sys.argv[1], pin.JointModelFreeFlyer())
data = model.createData()
rng = np.random.default_rng(0xBE7C40)
qs = []
for _ in range(64):
    q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
    qs.append(q)
body_frames = [i for i, f in enumerate(model.frames) if f.type == pin.BODY]
contacts = [model.getFrameId(n, pin.BODY) for n in ["left_ankle_roll_link", "right_ankle_roll_link", "left_wrist_yaw_link", "right_wrist_yaw_link"]]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def best(n, f):
    out = float("inf")
    for _ in range(5):
        t0 = time.perf_counter_ns()
        for i in range(n):
            f(qs[i % 64])
        out = min(out, (time.perf_counter_ns() - t0) / n)
    return out


def fk(q):
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)


def fk_jac(q):
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)


def fk_frames(q, frames):
    fk_jac(q)
    for f in frames:
        pin.getFrameJacobian(model, data, f, LWA)


fk(qs[0])
figures = {
    "fk": best(20000, fk),
    "fk_jac": best(20000, fk_jac),
    "fk_contacts": best(20000, lambda q: fk_frames(q, contacts)),
    "fk_frames": best(2000, lambda q: fk_frames(q, body_frames)),
    "jcom": best(20000, lambda q: pin.jacobianCenterOfMass(model, data, q)),
    "cmap": best(20000, lambda q: pin.computeCentroidalMap(model, data, q)),
}
json.dump(figures, sys.stdout)
