"""pairs.py against evaluate.py on a synthetic walk: the same pairs and verdicts, split by what changed."""

import collections
import csv
import json
import os
import shutil
import subprocess
import sys
import types

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import evaluate  # noqa: E402
import features  # noqa: E402
import pairs  # noqa: E402

W, H = 160, 120
FPS, SPEED_M_S = 10.0, 0.2
CONFIG = "ae-p1"


def texture(seed=3, size=(200, 600)):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random(size).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)


def make_walk(root):
    """16 frames from −2 m: frame 7 stands where frame 6 did (a lag-2 walked pair), frame 4 is brighter (a grey
    change), frame 10 at a lower LED power (an LED step), frame 12 is noise (a failure); from frame 14 the walk
    is inside the pipe."""
    world = texture()
    run = {"commit": "abc1234", "seed": 5, "configs": [CONFIG], "fps": FPS, "led_watts": 50.0,
           "pipe_length_m": 12.0, "start_m": -2.0, "width": W, "height": H, "command": "test",
           "sim": {"speed_m_s": str(SPEED_M_S)}, "hfov_deg": 63.7}
    with open(os.path.join(root, "run.json"), "w") as f:
        json.dump(run, f)
    folder = os.path.join(root, CONFIG)
    os.makedirs(folder)
    step_m = SPEED_M_S / FPS
    frames, scores = [], []
    for seq in range(16):
        walked = seq - 1 if seq >= 7 else seq
        position = -0.25 + walked * step_m if seq < 14 else 0.5 + seq * step_m
        img = world[40:40 + H, 20 + 2 * walked:20 + 2 * walked + W] * (1.2 if seq == 4 else 1.0)
        if seq == 12:
            img = np.random.default_rng(seq).integers(0, 256, (H, W))
        img = np.clip(np.round(img), 0, 255).astype(np.uint8)
        name = f"frame_{seq:06d}.png"
        assert cv2.imwrite(os.path.join(folder, name), img)
        led = 0.85 if seq == 10 else 1.0
        frames.append(f"{seq},{seq / FPS:.4f},{position:.4f},{led:.4f},1500.0,0.0,{img.mean():.2f},50,false,true,"
                      f"{name},0,0,1,0,0,0")
        scores.append(f"{seq},5000,0.3,0.9,NORMAL,")
    with open(os.path.join(folder, "frames.csv"), "w") as f:
        f.write(",".join(evaluate.FRAME_COLUMNS + evaluate.POSE_COLUMNS) + "\n" + "\n".join(frames) + "\n")
    with open(os.path.join(folder, "scores.csv"), "w") as f:
        f.write(",".join(evaluate.SCORE_COLUMNS) + "\n" + "\n".join(scores) + "\n")
    return run


def test_the_pairs_are_evaluate_pys_walked_pairs_split_by_what_changed(tmp_path):
    run = make_walk(str(tmp_path))
    found = pairs.mission_pairs(str(tmp_path), CONFIG, "outside", "orb")
    # Frames 0–13 lie outside; their walked pairs: each with the next frame, but 6 (and 7) with 8.
    assert [(p["seq_a"], p["seq_b"]) for p in found] == [(i, i + 1) for i in range(6)] + [(6, 8), (7, 8)] + [
        (i, i + 1) for i in range(8, 14)]
    assert [p["lag"] for p in found if p["seq_a"] == 6] == [2]
    classes = {(p["seq_a"], p["seq_b"]): p["class"] for p in found}
    assert {k for k, c in classes.items() if c == "LED step"} == {(9, 10), (10, 11)}
    assert {k for k, c in classes.items() if c == "grey change"} >= {(3, 4), (4, 5)}
    assert classes[(0, 1)] == "steady"
    assert all(found[i]["failed"] for i in range(len(found)) if 12 in (found[i]["seq_a"], found[i]["seq_b"]))
    assert not all(p["failed"] for p in found), "every pair failed: the fixture tests nothing"

    # The same verdicts as evaluate.py's walked pairs of the segment.
    options = types.SimpleNamespace(detectors=["orb"], settings=features.DEFAULT, include_paused=False)
    mission = evaluate.load_mission(str(tmp_path), CONFIG, None)
    summary = evaluate.evaluate_mission(str(tmp_path), CONFIG, mission, run, options)
    walked = summary["detectors"]["orb"]["vo"]["walked"]["segments"]["outside"]
    assert walked["pairs"] == len(found)
    assert walked["failure_rate"] == sum(p["failed"] for p in found) / len(found)


def test_the_cli_writes_the_table_and_every_pair(tmp_path):
    seed = tmp_path / "seed-5"
    seed.mkdir()
    make_walk(str(seed))
    out = tmp_path / "split"
    done = subprocess.run([sys.executable, os.path.join(HERE, "pairs.py"), str(tmp_path), "--configs", CONFIG,
                           "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    md = (tmp_path / "split.md").read_text()
    assert f"| 5 | {CONFIG}: LED step | 2 |" in md
    assert f"| 5 | {CONFIG}: all | 14 |" in md
    # Every first frame has the LED at 0.85 or 1: all 14 pairs in the full band, none off.
    assert f"| 5 | {CONFIG}: LED ≥ 0.8 | 14 |" in md and f"| 5 | {CONFIG}: LED < 0.2 | 0 |" in md
    rows = (tmp_path / "split.csv").read_text().splitlines()
    assert len(rows) == 1 + 14 and rows[0].startswith("seed,config,seq_a,seq_b")
    # The tables again from the CSV alone, the recordings gone: the same report but its command line.
    shutil.rmtree(seed)
    again = tmp_path / "again"
    done = subprocess.run([sys.executable, os.path.join(HERE, "pairs.py"), "--from-csv", str(tmp_path / "split.csv"),
                           "--configs", CONFIG, "--out", str(again)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "again.md").read_text().split("\n")[3:] == md.split("\n")[3:]
    assert not (tmp_path / "again.csv").exists()
    # A configuration the CSV lacks, or a file that is not such a CSV, is named.
    for args in (["--from-csv", str(tmp_path / "split.csv"), "--configs", "other"],
                 ["--from-csv", str(tmp_path / "split.md"), "--configs", CONFIG]):
        done = subprocess.run([sys.executable, os.path.join(HERE, "pairs.py"), *args], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 1 and "split." in done.stderr, done.stderr


def test_a_folder_without_missions_is_named():
    done = subprocess.run([sys.executable, os.path.join(HERE, "pairs.py"), HERE, "--configs", CONFIG],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert "neither a seed folder (run.json) nor one holding seed-*" in done.stderr


def test_mcnemar_counts_only_the_pairs_one_configuration_failed():
    # 9 against 1: 2 · (C(10,0) + C(10,1)) / 2^10.
    assert abs(pairs.mcnemar_p(9, 1) - 2 * 11 / 1024) < 1e-12
    assert pairs.mcnemar_p(1, 9) == pairs.mcnemar_p(9, 1)
    assert pairs.mcnemar_p(5, 5) == 1.0 and pairs.mcnemar_p(0, 0) == 1.0
    made = []
    for seq, (ref_failed, cand_failed) in enumerate([(True, True), (True, False), (False, True), (False, True),
                                                      (False, False)]):
        for config, failed in (("a", ref_failed), ("b", cand_failed)):
            made.append({"seed": 1, "config": config, "seq_a": seq, "seq_b": seq + 1, "failed": failed,
                         "class": "LED step" if seq == 0 else "steady"})
    # A pair the reference lacks is not paired.
    made.append({"seed": 1, "config": "b", "seq_a": 9, "seq_b": 10, "failed": True, "class": "steady"})
    rows = {name: row for _, candidate, name, row in pairs.agreement(made, ["a", "b"])}
    assert rows["all"] == {"paired": 5, "both_ok": 1, "only_reference": 1, "only_candidate": 2, "both_failed": 1,
                           "p": 1.0}
    assert rows["steady"]["paired"] == 4 and rows["steady"]["both_failed"] == 0
    assert rows["LED step"] == {"paired": 1, "both_ok": 0, "only_reference": 0, "only_candidate": 0,
                                "both_failed": 1, "p": 1.0}
    # The same pairs by the candidate's LED power on the first frame: pairs 1 and 2 with the LED off.
    for p in made:
        p["led_a"] = 0.0 if p["seq_a"] in (1, 2) else 1.0
    by_led = {name: row for _, _, name, row in pairs.agreement(made, ["a", "b"], pairs.led_band, pairs.LED_BANDS)}
    assert by_led["LED < 0.2"] == {"paired": 2, "both_ok": 0, "only_reference": 1, "only_candidate": 1,
                                   "both_failed": 0, "p": 1.0}
    assert by_led["LED ≥ 0.8"]["paired"] == 3 and by_led["LED 0.2–0.8"]["paired"] == 0
    assert by_led["all"] == rows["all"]


def test_two_configurations_are_set_side_by_side_pair_by_pair(tmp_path):
    """A second configuration whose frame 2 is noise fails the pair (1, 2) that the first passes."""
    seed = tmp_path / "seed-5"
    seed.mkdir()
    make_walk(str(seed))
    other = seed / "other"
    shutil.copytree(seed / CONFIG, other)
    noise = np.random.default_rng(3).integers(0, 256, (H, W)).astype(np.uint8)
    assert cv2.imwrite(str(other / "frame_000002.png"), noise)
    out = tmp_path / "split"
    done = subprocess.run([sys.executable, os.path.join(HERE, "pairs.py"), str(seed), "--configs",
                           f"{CONFIG},other", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp_path / "split.csv")))
    failed = {(r["config"], int(r["seq_a"])): r["failed"] == "True" for r in rows}
    assert not failed[(CONFIG, 1)] and failed[("other", 1)], "the fixture's pair (1, 2) does not flip"
    seqs = [s for c, s in failed if c == CONFIG]
    count = collections.Counter((failed[(CONFIG, s)], failed[("other", s)]) for s in seqs)
    assert count[(True, False)] == 0 and count[(False, True)] >= 1
    md = (tmp_path / "split.md").read_text()
    p = pairs.mcnemar_p(0, count[(False, True)])
    assert (f"| 5 | other: all | 14 | {count[(False, False)]} | 0 | {count[(False, True)]} | "
            f"{count[(True, True)]} | {p:.2g} |") in md
    assert "by the LED power of the candidate's first frame" in md and "| 5 | other: LED ≥ 0.8 |" in md
