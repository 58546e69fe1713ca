"""Independent reference for the robots crate's kinematics: Pinocchio (pip `pin`).

Reads a JSON request on stdin: {"urdf": path, "joint_names": [our joint order], "frames": [link
names], "configs": [[q in our layout]], "tangents": [[v in our layout]]}. Our layout is
q = [base xyz, base quaternion w x y z, joints in joint_names order] and v = [base linear,
base angular (base frame), joint rates]. Pinocchio's free-flyer uses the same tangent and stores
the quaternion as x y z w; joint columns are permuted back into our order before writing.
Prints one JSON object on stdout.
"""
import json
import sys

import numpy as np
import pinocchio as pin


def main():
    req = json.load(sys.stdin)
    model = pin.buildModelFromUrdf(req["urdf"], pin.JointModelFreeFlyer())
    data = model.createData()
    names = req["joint_names"]
    jid = {model.names[i]: i for i in range(2, model.njoints)}
    missing = [n for n in names if n not in jid]
    if missing or len(names) != model.njoints - 2:
        raise SystemExit(f"joint sets differ: ours {len(names)}, pinocchio {model.njoints - 2}, missing {missing}")
    idx_q = [model.joints[jid[n]].idx_q for n in names]
    perm = list(range(6)) + [model.joints[jid[n]].idx_v for n in names]

    def to_pin(qo):
        q = np.zeros(model.nq)
        q[:3] = qo[:3]
        q[3:7] = [qo[4], qo[5], qo[6], qo[3]]
        for k, i in enumerate(idx_q):
            q[i] = qo[7 + k]
        return q

    def from_pin_q(q):
        out = list(q[:3]) + [q[6], q[3], q[4], q[5]]
        return out + [q[i] for i in idx_q]

    def cols(m):
        return np.asarray(m)[:, perm].tolist()

    out = {"mass": pin.computeTotalMass(model), "nq": model.nq, "nv": model.nv, "configs": []}
    for qo, vo in zip(req["configs"], req["tangents"]):
        q = to_pin(qo)
        v = np.zeros(model.nv)
        v[:6] = vo[:6]
        for k, n in enumerate(names):
            v[model.joints[jid[n]].idx_v] = vo[6 + k]
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, q)
        frames = {}
        for name in req["frames"]:
            fid = model.getFrameId(name, pin.BODY)
            if fid >= model.nframes:
                raise SystemExit(f"pinocchio has no body frame {name}")
            m = data.oMf[fid]
            frames[name] = {
                "pos": m.translation.tolist(),
                "rot": m.rotation.tolist(),
                "jac_world": cols(pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.WORLD)),
                "jac_lwa": cols(pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)),
                "jac_local": cols(pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL)),
            }
        com = pin.centerOfMass(model, data, q)
        jcom = pin.jacobianCenterOfMass(model, data, q)
        ag = pin.computeCentroidalMap(model, data, q)
        # dh_dq at zero acceleration (the momentum's derivative does not depend on it).
        dh_dq = pin.computeCentroidalDynamicsDerivatives(model, data, q, v, np.zeros(model.nv))[0]
        q1 = pin.integrate(model, q, v)
        arg0, arg1 = pin.ArgumentPosition.ARG0, pin.ArgumentPosition.ARG1
        out["configs"].append({
            "frames": frames,
            "com": com.tolist(),
            "jcom": cols(jcom),
            "ag": cols(ag),
            "integrate": from_pin_q(q1),
            "dh_dq": cols(dh_dq),
            # The free-flyer blocks (joint blocks are identities, checked by the Rust side).
            "dintegrate_q": pin.dIntegrate(model, q, v, arg0)[:6, :6].tolist(),
            "dintegrate_v": pin.dIntegrate(model, q, v, arg1)[:6, :6].tolist(),
            "ddifference_0": pin.dDifference(model, q, q1, arg0)[:6, :6].tolist(),
            "ddifference_1": pin.dDifference(model, q, q1, arg1)[:6, :6].tolist(),
        })
    json.dump(out, sys.stdout)


main()
