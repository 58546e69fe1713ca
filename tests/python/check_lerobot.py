"""A motiondisco dataset loaded as LeRobot's users load it: `lerobot.datasets.LeRobotDataset`.

    python3 check_lerobot.py DIR

Checked against the Parquet files read with pyarrow: the task text of every frame, the frame
and episode counts, the episode boundaries (and the padding of an action chunk at an episode's
end), one frame's values in every feature, `observation.state` and `action` as documented, the
per-episode statistics against LeRobot's own `compute_episode_stats` and `meta/stats.json`
against its `aggregate_stats` of them. Run offline (no hub access). Exits non-zero with a
message on the first failed check; prints a one-line summary otherwise.
"""

import json
import os
import pathlib
import sys
import tempfile

# Offline, and the Hugging Face caches in a scratch directory: nothing is fetched or left behind.
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_DATASETS_OFFLINE"] = "1"
os.environ.setdefault("HF_HOME", tempfile.mkdtemp(prefix="md-lerobot-hf-"))

import numpy as np  # noqa: E402
import pyarrow.dataset as pads  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
import torch  # noqa: E402
import lerobot  # noqa: E402
from lerobot.datasets.compute_stats import aggregate_stats, compute_episode_stats  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from check_dataset import expect, fail  # noqa: E402  (beside this script)

# LeRobot's quantiles come from 5000-bin histograms over each channel's range: a value lies
# within a bin (plus the interpolation inside it) of the exact inverse-CDF value we store.
HIST_BINS = 5000
QUANTILES = ("q01", "q10", "q50", "q90", "q99")


def main(root):
    data = pads.dataset(str(root / "data"), format="parquet").to_table().sort_by("index")
    episodes = pq.read_table(root / "meta/episodes").sort_by("episode_index").to_pylist()
    info = json.loads((root / "meta/info.json").read_text())
    fps = info["fps"]
    ds = LeRobotDataset("motiondisco/local", root=root)
    n = data.num_rows
    expect(len(ds) == n == ds.meta.total_frames, f"{len(ds)} frames, the Parquet {n}")
    expect(ds.num_episodes == len(episodes), f"{ds.num_episodes} episodes, {len(episodes)} stored")
    expect(ds.fps == fps and isinstance(ds.fps, int), f"fps {ds.fps!r}")
    for key in ("observation.state", "action"):
        expect(key in ds.meta.features, f"no {key} feature")
    joints = ds.meta.features["joint_pos"]["names"]
    state_names = ds.meta.features["observation.state"]["names"]
    expect(state_names[7:] == joints and ds.meta.features["action"]["names"] == joints,
           "observation.state / action names are not the root and the joints")
    cols = {c: data.column(c).to_pylist() for c in ("root_pos_w", "root_quat_w", "joint_pos")}
    # Per episode: boundaries, task text, first and last frame's values.
    for row in episodes:
        e, lo, hi = row["episode_index"], row["dataset_from_index"], row["dataset_to_index"]
        meta = ds.meta.episodes[e]
        expect((meta["dataset_from_index"], meta["dataset_to_index"]) == (lo, hi),
               f"episode {e}: LeRobot's bounds differ from the episodes table")
        for i in (lo, hi - 1):
            item = ds[i]
            expect(item["task"] == row["tasks"][0],
                   f"frame {i}: task {item['task']!r}, the episode's is {row['tasks'][0]!r}")
            expect(int(item["episode_index"]) == e and int(item["index"]) == i,
                   f"frame {i}: episode {int(item['episode_index'])}, index {int(item['index'])}")
            state = np.concatenate([cols["root_pos_w"][i], cols["root_quat_w"][i], cols["joint_pos"][i]])
            got = item["observation.state"].numpy()
            expect(got.dtype == np.float32 and np.array_equal(got, state.astype(np.float32)),
                   f"frame {i}: observation.state is not the float32 root pose and joints")
            nxt = min(i + 1, hi - 1)
            expect(np.array_equal(item["action"].numpy(), np.float32(cols["joint_pos"][nxt])),
                   f"frame {i}: action is not frame {nxt}'s joint positions")
    # One frame, every feature, against the Parquet row.
    i = n // 2
    item = ds[i]
    for key in info["features"]:
        want = data.column(key)[i].as_py()
        got = item[key]
        got = got.tolist() if isinstance(got, torch.Tensor) else got
        if key in ("object_pos_w", "object_quat_w"):
            got = [list(r) for r in got]
        # LeRobot hands float64 features out as float32 tensors (torch's default dtype).
        expect(np.allclose(np.array(got, dtype=float), np.array(want, dtype=float), rtol=2e-7, atol=1e-12),
               f"frame {i}: {key} differs from the Parquet")
    # An action chunk reaching past an episode's end is padded, as policies expect.
    last = episodes[0]["dataset_to_index"] - 1
    chunked = LeRobotDataset("motiondisco/local", root=root,
                             delta_timestamps={"action": [0.0, 1.0 / fps, 2.0 / fps]})
    pad = chunked[last]["action_is_pad"].tolist()
    expect(pad == [False, True, True], f"the action chunk at episode 0's last frame pads {pad}")
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    expect(tuple(batch["observation.state"].shape) == (4, len(state_names)), "a DataLoader batch")
    # Statistics: per episode as LeRobot's compute_episode_stats, and their aggregate.
    stats_keys = [k for k in ds.meta.stats]
    expect(all(q in ds.meta.stats["observation.state"] for q in QUANTILES), "stats.json has no quantiles")
    expect(ds.meta.stats["body_pos_w"]["mean"].shape == (3,), "body_pos_w stats are not per axis")
    ours, theirs = [], []
    for row in episodes:
        lo, hi = row["dataset_from_index"], row["dataset_to_index"]
        ep_data, feats = {}, {}
        for key in stats_keys:
            col = data.column(key).slice(lo, hi - lo).to_pylist()
            ep_data[key] = np.array(col, dtype=np.float32 if key in ("observation.state", "action",
                                                                      "timestamp") else float)
            feats[key] = {"dtype": "float64"}
        theirs.append(compute_episode_stats(ep_data, feats))
        ours.append({key: {s: np.array(row[f"stats/{key}/{s}"]) for s in
                           ("min", "max", "mean", "std", "count") + QUANTILES} for key in stats_keys})
        for key in stats_keys:
            t, o = theirs[-1][key], ours[-1][key]
            span = np.maximum(t["max"] - t["min"], 1e-12)
            for s in ("min", "max", "mean"):
                expect(o[s].shape == t[s].shape and np.allclose(o[s], t[s], rtol=1e-5, atol=1e-6),
                       f"episode {row['episode_index']}: stats/{key}/{s} is not LeRobot's")
            # LeRobot's variance is E[x²] - E[x]² in the feature's dtype: for float32 it is off
            # by some epsilons of E[x²] of that dtype (its running update adds a few); ours is exact.
            eps = np.finfo(ep_data[key].dtype).eps
            slack = 64 * eps * (t["mean"] ** 2 + t["std"] ** 2) + 1e-12
            expect(o["std"].shape == t["std"].shape and (np.abs(o["std"] ** 2 - t["std"] ** 2) <= slack).all(),
                   f"episode {row['episode_index']}: stats/{key}/std {o['std']} is not LeRobot's {t['std']}")
            expect(o["count"].tolist() == t["count"].tolist(), f"stats/{key}/count")
            for q in QUANTILES:
                tol = 2 * span / HIST_BINS + 1e-6
                expect((np.abs(o[q] - t[q]) <= tol).all(),
                       f"episode {row['episode_index']}: stats/{key}/{q} {o[q]} is not LeRobot's {t[q]}")
    agg_ours, agg_theirs = aggregate_stats(ours), ds.meta.stats
    for key in stats_keys:
        for s, v in agg_ours[key].items():
            expect(np.allclose(np.array(agg_theirs[key][s]), v, rtol=1e-6, atol=1e-9),
                   f"stats.json {key}/{s} is not LeRobot's aggregate of the episodes' stats")
    print(f"lerobot {lerobot.__version__} ok: {ds.num_episodes} episodes, {len(ds)} frames, "
          f"{len(ds.meta.tasks)} tasks, {len(stats_keys)} features with statistics")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        fail(__doc__)
    main(pathlib.Path(sys.argv[1]))
