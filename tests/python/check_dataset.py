"""Independent checks of a motiondisco dataset and its exports, with pyarrow and numpy only.

    python3 check_dataset.py dataset DIR
    python3 check_dataset.py exports DIR BEYONDMIMIC_DIR MJLAB_DIR LAFAN_DIR

Exits non-zero with a message on the first failed check; prints a one-line summary otherwise.
"""

import json
import os
import pathlib
import sys

import numpy as np
import pyarrow.dataset as pads
import pyarrow.parquet as pq

ISAAC = [
    "left_hip_pitch_joint", "right_hip_pitch_joint", "waist_yaw_joint",
    "left_hip_roll_joint", "right_hip_roll_joint", "waist_roll_joint",
    "left_hip_yaw_joint", "right_hip_yaw_joint", "waist_pitch_joint",
    "left_knee_joint", "right_knee_joint", "left_shoulder_pitch_joint",
    "right_shoulder_pitch_joint", "left_ankle_pitch_joint", "right_ankle_pitch_joint",
    "left_shoulder_roll_joint", "right_shoulder_roll_joint", "left_ankle_roll_joint",
    "right_ankle_roll_joint", "left_shoulder_yaw_joint", "right_shoulder_yaw_joint",
    "left_elbow_joint", "right_elbow_joint", "left_wrist_roll_joint",
    "right_wrist_roll_joint", "left_wrist_pitch_joint", "right_wrist_pitch_joint",
    "left_wrist_yaw_joint", "right_wrist_yaw_joint",
]
SDK_FIRST = ["left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint"]
# The TO meets its rows to 2e-3; between knots joint limits are rows too.
LIMIT_TOL = 2e-3
SLIP_TOL = 0.01


def fail(msg):
    print(f"check_dataset: {msg}", file=sys.stderr)
    sys.exit(1)


def expect(cond, msg):
    if not cond:
        fail(msg)


def arr(table, name):
    return np.array(table.column(name).to_pylist(), dtype=float)


def load(root):
    info = json.loads((root / "meta/info.json").read_text())
    robot = json.loads((root / "meta/robot.json").read_text())
    data = pads.dataset(str(root / "data"), format="parquet").to_table()
    data = data.sort_by("index")
    episodes = pq.read_table(root / "meta/episodes").sort_by("episode_index")
    return info, robot, data, episodes


def check_dataset(root):
    info, robot, data, episodes = load(root)
    fps = info["fps"]
    expect(info["codebase_version"] == "v3.0", "codebase_version is not v3.0")
    expect(fps == 50, f"fps {fps}, not 50")
    expect(robot["fps"] == fps, "the sidecar's fps differs from info.json")
    expect(robot["quaternion_order"] == "wxyz", "quaternions are not wxyz")
    expect(robot["gravity"] == [0.0, 0.0, -9.81], f"gravity {robot['gravity']}")
    expect(len(robot["model_sha256"]) == 64, "no model hash")
    joints, bodies = robot["joint_names"], robot["body_names"]
    expect(len(joints) == 29 and joints[:3] == SDK_FIRST, "joints are not the 29 of the SDK order")
    expect(len(bodies) == 30 and bodies[0] == "pelvis", "bodies are not the pelvis and 29 links")
    feats = info["features"]
    expect(set(feats) == set(data.column_names),
           f"columns {sorted(data.column_names)} differ from features {sorted(feats)}")
    expect(feats["joint_pos"]["names"] == joints and feats["joint_pos"]["shape"] == [29],
           "joint_pos names or shape")
    expect(feats["body_pos_w"]["shape"] == [30, 3] and feats["body_pos_w"]["names"]["body"] == bodies,
           "body_pos_w names or shape")
    n = data.num_rows
    expect(n == info["total_frames"] and n > 0, f"{n} rows, info says {info['total_frames']}")
    expect(episodes.num_rows == info["total_episodes"], "episode count differs from info.json")
    idx = np.array(data.column("index").to_pylist())
    expect((idx == np.arange(n)).all(), "global index is not 0..N-1")
    fi = np.array(data.column("frame_index").to_pylist())
    ts = np.array(data.column("timestamp").to_pylist())
    expect(np.abs(ts - fi / fps).max() < 1e-5, "timestamp != frame_index / fps")
    ep = np.array(data.column("episode_index").to_pylist())
    for row in episodes.to_pylist():
        e = row["episode_index"]
        lo, hi = row["dataset_from_index"], row["dataset_to_index"]
        expect(hi - lo == row["length"] > 0, f"episode {e}: from/to/length disagree")
        expect((ep[lo:hi] == e).all() and (fi[lo:hi] == np.arange(hi - lo)).all(),
               f"episode {e}: its rows are not frames 0..{hi - lo - 1} at {lo}..{hi}")
        expect(len(row["tasks"]) == 1 and row["task_index"] >= 0, f"episode {e}: tasks")
        expect(row["cost"] == row["residual"] + row["jerk"] or
               abs(row["cost"] - row["residual"] - row["jerk"]) < 1e-12, f"episode {e}: cost parts")
        expect(len(row["durations"]) == row["modes"], f"episode {e}: durations per mode")
        expect(abs(sum(row["durations"]) - (row["length"] - 1) / fps) < 1.0 / fps + 1e-9,
               f"episode {e}: {row['length']} frames for {sum(row['durations'])} s")
        plan = json.loads(row["contact_plan"])
        expect(isinstance(plan, dict) and plan, f"episode {e}: contact plan")
        expect(row["program"].strip(), f"episode {e}: no program")
    tasks = pq.read_table(root / "meta/tasks.parquet")
    expect(set(data.column("task_index").to_pylist()) <= set(tasks.column("task_index").to_pylist()),
           "a task_index missing from meta/tasks.parquet")
    # Unit quaternions.
    rq = arr(data, "root_quat_w")
    bq = arr(data, "body_quat_w")
    expect(np.abs(np.linalg.norm(rq, axis=1) - 1).max() < 1e-6, "a root quaternion is not unit")
    expect(np.abs(np.linalg.norm(bq, axis=2) - 1).max() < 1e-6, "a body quaternion is not unit")
    expect(np.allclose(arr(data, "root_pos_w"), arr(data, "body_pos_w")[:, 0, :]),
           "the root is not body 0 (pelvis)")
    # Joint limits.
    q = arr(data, "joint_pos")
    lo, hi = np.array(robot["joint_lower"]), np.array(robot["joint_upper"])
    below, above = (lo - LIMIT_TOL - q).max(), (q - hi - LIMIT_TOL).max()
    expect(below <= 0 and above <= 0, f"a joint is past its limit by {max(below, above):.2e} rad")
    qd = arr(data, "joint_vel")
    vmax = np.array(robot["joint_velocity_limit"])
    expect((np.abs(qd) <= vmax + 1e-2).all(), "a joint is past its velocity limit")
    # No foot sliding while in contact: each contiguous contact run of a foot keeps its link put.
    contact = np.array(data.column("contact").to_pylist(), dtype=bool)
    body_pos = arr(data, "body_pos_w")
    child = dict(zip(joints, robot["joint_child_body"]))
    worst = 0.0
    for c, side in enumerate(["left", "right"]):
        b = bodies.index(child[f"{side}_ankle_roll_joint"])
        for row in episodes.to_pylist():
            lo_, hi_ = row["dataset_from_index"], row["dataset_to_index"]
            start = None
            for i in range(lo_, hi_):
                if contact[i, c]:
                    if start is None:
                        start = i
                    worst = max(worst, np.linalg.norm(body_pos[i, b] - body_pos[start, b]))
                else:
                    start = None
    expect(worst < SLIP_TOL, f"a foot slid {worst:.4f} m while in contact")
    stats = json.loads((root / "meta/stats.json").read_text())
    for name in ("joint_pos", "root_pos_w", "body_pos_w", "observation.state", "action"):
        s = stats[name]
        # LeRobot reduces every axis but the last: a [30, 3] feature has statistics of shape [3].
        last = feats[name]["shape"][-1]
        expect(np.array(s["mean"]).shape == (last,), f"stats {name} shape")
        expect(s["count"] == [n], f"stats {name} count")
        values = arr(data, name).reshape(-1, last)
        expect(np.allclose(np.array(s["min"]), values.min(axis=0)), f"stats {name} min")
        expect(np.allclose(np.array(s["max"]), values.max(axis=0)), f"stats {name} max")
        q = [np.array(s[k]) for k in ("q01", "q10", "q50", "q90", "q99")]
        expect(all((a <= b + 1e-12).all() for a, b in zip(q, q[1:])), f"stats {name}: quantiles out of order")
    # The fields a current lerobot (DatasetInfo) requires: integer fps, positive sizes.
    for key in ("chunks_size", "data_files_size_in_mb", "video_files_size_in_mb"):
        expect(isinstance(info[key], int) and info[key] > 0, f"info.json {key} {info[key]!r}")
    expect(isinstance(fps, int), f"info.json fps {fps!r} is not an integer")
    # observation.state and action as documented: root pose and joints; the next frame's joints.
    state = arr(data, "observation.state")
    expect(np.array_equal(state, np.float32(np.concatenate(
        [arr(data, "root_pos_w"), arr(data, "root_quat_w"), q_all := arr(data, "joint_pos")], axis=1))),
        "observation.state is not the float32 root pose and joint positions")
    action = arr(data, "action")
    for row in episodes.to_pylist():
        lo, hi = row["dataset_from_index"], row["dataset_to_index"]
        nxt = np.minimum(np.arange(lo, hi) + 1, hi - 1)
        expect(np.array_equal(action[lo:hi], np.float32(q_all[nxt])),
               f"episode {row['episode_index']}: action is not the next frame's joint positions")
    # Distinct episodes: no two of a task share a trajectory hash, and each names its nodes.
    rows = episodes.to_pylist()
    keys = [(r["task_id"], r["trajectory_hash"]) for r in rows]
    expect(len(set(keys)) == len(keys), "two episodes of a task share a trajectory hash")
    expect(all(r["source_count"] == len(r["source_nodes"]) >= 1 for r in rows), "episode provenance")
    # pandas (LeRobot's reader of tasks.parquet) sees the task text as the frame's index.
    meta = json.loads(tasks.schema.metadata[b"pandas"])
    expect(meta["index_columns"] == ["task"], f"tasks.parquet pandas index {meta['index_columns']}")
    print(f"dataset ok: {episodes.num_rows} episodes, {n} frames, worst foot slip {worst:.4f} m")


def check_exports(root, bm, mj, csv):
    info, robot, data, episodes = load(root)
    joints, bodies = robot["joint_names"], robot["body_names"]
    child = dict(zip(joints, robot["joint_child_body"]))
    isaac_bodies = ["pelvis"] + [child[j] for j in ISAAC]
    rows = episodes.to_pylist()
    for d, ext in ((bm, "npz"), (mj, "npz"), (csv, "csv")):
        files = sorted(pathlib.Path(d).glob(f"*.{ext}"))
        expect(len(files) == len(rows), f"{d}: {len(files)} files for {len(rows)} episodes")
    for row in rows:
        e, lo, hi = row["episode_index"], row["dataset_from_index"], row["dataset_to_index"]
        t = hi - lo
        q = arr(data, "joint_pos")[lo:hi]
        bp = arr(data, "body_pos_w")[lo:hi]
        stem = f"{e:06d}_{row['scene']}_{row['variation']}_{row['goal']}"
        z = np.load(pathlib.Path(bm) / f"{stem}.npz")
        for key, shape in (("joint_pos", (t, 29)), ("joint_vel", (t, 29)), ("body_pos_w", (t, 30, 3)),
                           ("body_quat_w", (t, 30, 4)), ("body_lin_vel_w", (t, 30, 3)),
                           ("body_ang_vel_w", (t, 30, 3))):
            expect(z[key].shape == shape, f"beyondmimic {stem}: {key} {z[key].shape}, not {shape}")
        expect(int(z["fps"][0]) == 50, "beyondmimic fps")
        expect(list(z["joint_names"]) == ISAAC, "beyondmimic joints are not in Isaac order")
        expect(list(z["body_names"]) == isaac_bodies, "beyondmimic bodies are not in Isaac order")
        perm = [joints.index(j) for j in ISAAC]
        expect(np.array_equal(z["joint_pos"], q[:, perm]), "beyondmimic joint_pos values")
        bperm = [bodies.index(b) for b in isaac_bodies]
        expect(np.array_equal(z["body_pos_w"], bp[:, bperm]), "beyondmimic body_pos_w values")
        m = np.load(pathlib.Path(mj) / f"{stem}.npz")
        no = len(row["objects"])
        expect(list(m["joint_names"]) == joints and list(m["body_names"]) == bodies, "mjlab names")
        expect(np.array_equal(m["joint_pos"], q), "mjlab joint_pos is not the SDK-order data")
        expect(m["object_pos_w"].shape == (t, no, 3) and m["object_quat_w"].shape == (t, no, 4),
               f"mjlab object shapes {m['object_pos_w'].shape}")
        expect(list(m["object_names"]) == row["objects"], "mjlab object names")
        c = np.loadtxt(pathlib.Path(csv) / f"{stem}.csv", delimiter=",", ndmin=2)
        frames30 = int(np.floor((t - 1) / 50 * 30 + 1e-9)) + 1
        expect(c.shape == (frames30, 36), f"lafan {stem}: shape {c.shape}, not ({frames30}, 36)")
        expect(np.abs(np.linalg.norm(c[:, 3:7], axis=1) - 1).max() < 1e-6, "lafan quaternions")
        rq = arr(data, "root_quat_w")[lo:hi]
        expect(np.allclose(c[0, 3:7], [rq[0, 1], rq[0, 2], rq[0, 3], rq[0, 0]], atol=1e-8),
               "lafan quaternion is not xyzw")
        expect(np.allclose(c[0, 7:], q[0], atol=1e-8), "lafan joints are not the SDK-order data")
        # Frame 3 at 30 fps is t = 0.1 s, frame 5 at 50 fps.
        if frames30 > 3:
            expect(np.allclose(c[3, 7:], q[5], atol=1e-8), "lafan resampling")
    com = check_com_velocities(data, rows, bm, isaac_bodies, joints)
    print(f"exports ok: {len(rows)} episodes in three formats; {com}")


def check_com_velocities(data, rows, bm, isaac_bodies, joints):
    """BeyondMimic's body_lin_vel_w against Pinocchio: from each frame's stored root pose and
    velocity and joint positions and velocities, the world velocity of every body's centre of
    mass (the joint's merged link inertia), Isaac Lab's body_lin_vel_w."""
    try:
        import pinocchio as pin
    except ImportError:
        expect(os.environ.get("MOTIONDISCO_REQUIRE_PIN") != "1",
               "MOTIONDISCO_REQUIRE_PIN=1 but pinocchio does not import: pip install pin")
        return "centre-of-mass velocities not checked (pip install pin)"
    urdf = pathlib.Path(__file__).resolve().parents[2] / "robots/g1/g1_29dof.urdf"
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    pd = model.createData()
    jid = {model.names[i]: i for i in range(2, model.njoints)}
    body_joint = [model.frames[model.getFrameId(b, pin.BODY)].parentJoint for b in isaac_bodies]
    cols = {c: arr(data, c) for c in ("root_pos_w", "root_quat_w", "joint_pos", "joint_vel",
                                      "root_lin_vel_w", "root_ang_vel_w")}
    worst, apart = 0.0, 0.0
    for row in rows:
        lo, hi = row["dataset_from_index"], row["dataset_to_index"]
        stem = f"{row['episode_index']:06d}_{row['scene']}_{row['variation']}_{row['goal']}"
        z = np.load(pathlib.Path(bm) / f"{stem}.npz")
        # Every fifth frame: the check is per frame, and neighbours add nothing new.
        for k in range(0, hi - lo, 5):
            i = lo + k
            w, x, y, zq = cols["root_quat_w"][i]
            q = np.zeros(model.nq)
            q[:3] = cols["root_pos_w"][i]
            q[3:7] = [x, y, zq, w]
            v = np.zeros(model.nv)
            rot = pin.Quaternion(w, x, y, zq).toRotationMatrix()
            # The free flyer's tangent is in the base frame; the dataset's root rates are world.
            v[:3] = rot.T @ cols["root_lin_vel_w"][i]
            v[3:6] = rot.T @ cols["root_ang_vel_w"][i]
            for n, j in jid.items():
                c = joints.index(n)
                q[model.joints[j].idx_q] = cols["joint_pos"][i][c]
                v[model.joints[j].idx_v] = cols["joint_vel"][i][c]
            pin.forwardKinematics(model, pd, q, v)
            for b, j in enumerate(body_joint):
                vel = pd.v[j]
                local = vel.linear + np.cross(vel.angular, model.inertias[j].lever)
                want = pd.oMi[j].rotation @ local
                worst = max(worst, np.abs(z["body_lin_vel_w"][k, b] - want).max())
                apart = max(apart, np.abs(pd.oMi[j].rotation @ vel.linear - want).max())
    # The stored rates are the solver's analytic ones; what is left is round-off.
    expect(worst < 1e-6, f"beyondmimic body_lin_vel_w is {worst:.2e} m/s off Pinocchio's centre-of-mass velocity")
    return (f"centre-of-mass velocities match Pinocchio to {worst:.1e} m/s "
            f"(link origins move up to {apart:.3f} m/s apart from them)")


def check_png(files):
    """Each file a PNG that zlib inflates to its rows, drawn in more than the background."""
    import struct
    import zlib
    for f in files:
        b = pathlib.Path(f).read_bytes()
        expect(b[:8] == b"\x89PNG\r\n\x1a\n", f"{f}: not a PNG")
        pos, chunks = 8, {}
        while pos < len(b):
            (n,) = struct.unpack(">I", b[pos:pos + 4])
            kind, body = b[pos + 4:pos + 8], b[pos + 8:pos + 8 + n]
            (crc,) = struct.unpack(">I", b[pos + 8 + n:pos + 12 + n])
            expect(zlib.crc32(kind + body) == crc, f"{f}: chunk {kind} CRC")
            chunks[kind] = chunks.get(kind, b"") + body
            pos += 12 + n
        w, h, depth, colour = struct.unpack(">IIBB", chunks[b"IHDR"][:10])
        raw = zlib.decompress(chunks[b"IDAT"])
        expect((depth, colour) == (8, 3) and len(raw) == h * (w + 1), f"{f}: {len(raw)} bytes for {w}x{h}")
        px = np.frombuffer(raw, dtype=np.uint8).reshape(h, w + 1)
        expect((px[:, 0] == 0).all() and len(np.unique(px[:, 1:])) > 3, f"{f}: rows or colours")
    print(f"png ok: {len(files)} files")


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "png":
        check_png(sys.argv[2:])
    elif len(sys.argv) == 3 and sys.argv[1] == "dataset":
        check_dataset(pathlib.Path(sys.argv[2]))
    elif len(sys.argv) == 6 and sys.argv[1] == "exports":
        check_exports(pathlib.Path(sys.argv[2]), *sys.argv[3:])
    else:
        fail(__doc__)
