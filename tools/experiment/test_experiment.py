"""Tests of the experiment evaluation: matchers, track statistics, and evaluate.py end to end.

Inputs are synthesised with numpy (a blurred-noise texture seen through a sliding window), so the tests
need neither the nighthawk binary nor a simulator run, and stay small enough for a 2-core machine.
"""

import csv
import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import evaluate  # noqa: E402
import features  # noqa: E402
import tracking  # noqa: E402

W, H = 160, 120
STEP_PX = 3
PIPE_M = 12.0
CONFIGS = ("ae-p0", "ae-p1", "nighthawk")
# Per configuration: brightness gain, noise sigma, exposure (us), LED power, auto-exposure.
LOOKS = {
    "ae-p0": (0.08, 6.0, 30000.0, 0.0, True),
    "ae-p1": (1.0, 2.0, 15000.0, 1.0, True),
    "nighthawk": (0.5, 3.0, 8000.0, 0.5, False),
}


def world(seed=3, size=(400, 700)):
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.random(size).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX)


WORLD = world()


def view(x, y=40, gain=1.0, sigma=0.0, seed=0, size=(W, H)):
    """The texture through a window of ``size`` at (x, y), scaled by ``gain``, plus Gaussian noise."""
    img = WORLD[y:y + size[1], x:x + size[0]] * gain
    if sigma:
        img = img + np.random.default_rng(seed).normal(0, sigma, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def noise(seed):
    return np.random.default_rng(seed).integers(0, 256, (H, W), dtype=np.uint8)


# --- matchers ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("detector", features.DETECTORS)
def test_shifted_texture_matches_and_noise_does_not(detector):
    shifted = features.matches(view(50), view(50 + STEP_PX, 42), detector)
    assert shifted >= 40, f"{detector}: {shifted} matches on a translated texture"
    assert features.matches(noise(1), noise(2), detector) <= max(25, shifted // 4)
    assert features.matches(np.full((H, W), 128, np.uint8), noise(3), detector) == 0


@pytest.mark.parametrize("detector", features.DETECTORS)
def test_too_few_points_give_zero_not_an_exception(detector):
    blank = np.zeros((H, W), np.uint8)
    assert features.matches(blank, blank, detector) == 0
    tiny = np.zeros((H, W), np.uint8)
    tiny[50:54, 60:64] = 255
    assert features.matches(tiny, tiny, detector) == 0


def test_r2d2_keypoints_are_thresholded_local_maxima_best_first():
    rep = np.zeros((6, 6), np.float32)
    rel = np.ones((6, 6), np.float32)
    rep[1, 1], rep[1, 2] = 0.9, 0.8  # 0.8 is not a maximum beside 0.9
    rep[4, 4] = 0.95
    rep[4, 1], rel[4, 1] = 0.99, 0.5  # unreliable
    rep[2, 5] = 0.6  # below the threshold
    ys, xs = features.r2d2_keypoints(rep, rel)
    assert list(zip(ys.tolist(), xs.tolist())) == [(4, 4), (1, 1)]


# --- tracks --------------------------------------------------------------------------------------------------

def test_chains_match_a_hand_computed_track_set():
    # Frames 0..3. Feature 0 of frame 0 is followed to frame 3 (length 4); feature 1 of frame 0 lives one link
    # (length 2); a new track starts at frame 1 (feature 2 -> 0 of frame 2, length 2); one starts at frame 2
    # and is alive at the end (length 2). l̄ = (4 + 2 + 2 + 2) / 4 = 2.5.
    # Surface masks: feature 5 of frame 1 (on the long track) and feature 4 of frame 2 are off the surface
    # (sky, exit disc), so only the two length-2 tracks without them are surface tracks.
    chains = tracking.Chains()
    on = np.ones(8, bool)
    off_5, off_4 = on.copy(), on.copy()
    off_5[5], off_4[4] = False, False
    chains.add([[0, 5], [1, 3]], on, off_5)
    chains.add([[5, 1], [2, 0]], off_5, on)
    chains.add([[1, 7], [4, 2]], off_4, on)
    tracks = chains.tracks()
    assert tracks == [(0, 2, True), (0, 4, False), (1, 2, True), (2, 2, False)]
    summary = tracking.summarise(tracks, [2, 2, 2], [-1.0, 0.5, 6.0, 11.0], PIPE_M)
    assert summary["mean_track_length"] == 2.5
    assert summary["mean_surface_track_length"] == 2.0 and summary["surface_tracks"] == 2
    assert summary["segments"]["outside"]["surface_tracks"] == 1
    assert summary["segments"]["outside"]["mean_track_length"] == 3.0
    assert summary["segments"]["entrance"]["mean_track_length"] == 2.0
    assert summary["segments"]["inside"]["tracks"] == 1
    assert summary["segments"]["exit"]["mean_track_length"] is None
    assert summary["segments"]["exit"]["frames"] == 1


def test_spearman_averages_tied_ranks_and_is_undefined_for_constants():
    assert evaluate.spearman([1, 2, 3, 4], [10, 20, 20, 40]) == pytest.approx(4.5 / np.sqrt(22.5))
    assert evaluate.spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    assert evaluate.spearman([None, 2, 3, 4], [9, 1, 2, 3]) == pytest.approx(1.0)  # unknown metric values
    assert evaluate.spearman([1, 1, 1], [1, 2, 3]) is None
    assert evaluate.spearman([1, 2], [1, 2]) is None


def test_segments():
    names = [tracking.segment(p, 20.0) for p in (-0.1, 0.0, 4.99, 5.0, 14.99, 15.0, 25.0)]
    assert names == ["outside", "entrance", "entrance", "inside", "inside", "exit", "exit"]


@pytest.mark.parametrize("detector", ["klt", "orb", "akaze"])
def test_a_sliding_view_gives_long_tracks_and_noise_short_ones(detector):
    def run(frames):
        t = tracking.tracker(detector)
        for f in frames:
            t.step(f)
        return tracking.summarise(t.chains.tracks(), t.counts, [1.0] * len(frames), PIPE_M)

    steady = run([view(40 + STEP_PX * i) for i in range(8)])
    noisy = run([noise(10 + i) for i in range(8)])
    assert steady["mean_track_length"] > 3.5
    assert steady["matches_per_frame"] > 40
    assert noisy["mean_track_length"] is None or noisy["mean_track_length"] < 2.5


# --- evaluate.py end to end ----------------------------------------------------------------------------------

def write_png(path, img):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    assert cv2.imwrite(path, img)


def make_experiment(root, frames=14):
    """Three configurations walking from −2 m through a 12 m pipe, plus a 2-position (P, Δt) sweep.

    The sweep's frames are smaller than the missions' (evaluate.py only holds mission frames to run.json's
    size), which keeps the R2D2 passes of the study cheap.
    """
    run = {"commit": "abc1234", "seed": 7, "configs": list(CONFIGS), "fps": 10.0, "led_watts": 20.0,
           "pipe_length_m": PIPE_M, "start_m": -2.0, "width": W, "height": H,
           "command": "nighthawk experiment culvert --seed 7", "sim": {"pipe_length_m": PIPE_M, "seed": 7},
           "objective": "guarded"}
    with open(os.path.join(root, "run.json"), "w") as f:
        json.dump(run, f)
    for config in CONFIGS:
        gain, sigma, exposure, led, ae = LOOKS[config]
        folder = os.path.join(root, config)
        frame_rows, score_rows = [], []
        for seq in range(frames):
            position = -2.0 + seq * 1.1
            paused = config == "nighthawk" and seq in (2, 3)
            name = f"frame_{seq:06d}.png" if seq != 5 else ""
            img = view(20 + STEP_PX * seq, gain=gain, sigma=sigma, seed=seq)
            if name:
                write_png(os.path.join(folder, name), img)
            frame_rows.append(f"{seq},{seq / run['fps']:.4f},{position:.4f},{led:.4f},{exposure:.1f},0.0,"
                              f"{img.mean():.2f},0.5,{str(paused).lower()},{str(ae).lower()},{name}")
            # NightHawk's episodes: the start-up one paused (2, 3), then two on walking frames, inside
            # the pipe (7, 8) and at its exit (11).
            episode = {2: 1, 3: 1, 7: 2, 8: 2, 11: 3}.get(seq) if config == "nighthawk" else None
            if seq != 9:
                state = "OPTIMIZING" if episode else "NORMAL"
                score_rows.append(f"{seq},{0.1 * gain + 0.01 * seq:.4f},0.3,0.9,{state},{episode or ''}")
        with open(os.path.join(folder, "frames.csv"), "w") as f:
            f.write(",".join(evaluate.FRAME_COLUMNS) + "\n" + "\n".join(frame_rows) + "\n")
        with open(os.path.join(folder, "scores.csv"), "w") as f:
            f.write(",".join(evaluate.SCORE_COLUMNS) + "\n" + "\n".join(score_rows) + "\n")
    sweep = os.path.join(root, "sweep")
    rows = []
    for position, x in ((1.0, 30), (8.0, 300)):
        for led in (0.0, 1.0):
            for exposure in (1000.0, 4000.0, 16000.0):
                gain = (0.1 + led) * exposure / 4000.0  # 16 ms at P = 1 saturates
                for pair in (0, 1):
                    img = view(x + STEP_PX * pair, gain=gain, sigma=4.0, seed=pair + int(exposure), size=(96, 72))
                    name = f"p{position:g}_P{led:g}_e{exposure:g}_{pair}.png"
                    write_png(os.path.join(sweep, name), img)
                    rows.append(f"{position},{led},{exposure},{pair},{name},{img.mean():.3f},"
                                f"{1.0 / (1.0 + abs(np.log(gain))):.4f},{'' if pair else 0.5}")
    with open(os.path.join(sweep, "frames.csv"), "w") as f:
        f.write("position_m,led_power,exposure_us,pair,file,mean_intensity,m_exposedness,m_constant\n")
        f.write("\n".join(rows) + "\n")
    return run


def run_cli(directory, *extra):
    return subprocess.run([sys.executable, os.path.join(HERE, "evaluate.py"), str(directory),
                           "--study-detectors", "orb,klt,akaze,r2d2,faster2d2", *extra],
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    root = tmp_path_factory.mktemp("experiment")
    make_experiment(str(root))
    done = run_cli(root)
    assert done.returncode == 0, done.stderr
    return root, done


def test_end_to_end_report_and_results(experiment):
    root, done = experiment
    assert "[evaluate]" in done.stderr
    results = json.loads((root / "results.json").read_text())
    assert list(results["configs"]) == list(CONFIGS)
    for config in CONFIGS:
        r = results["configs"][config]
        assert r["frames"] == 14 and r["evaluated_frames"] == (11 if config == "nighthawk" else 13)
        assert set(r["detectors"]) == {"orb", "klt", "akaze"}
        for d in r["detectors"].values():
            assert set(d["segments"]) == set(tracking.SEGMENTS)
    ae_p1, nh = results["configs"]["ae-p1"], results["configs"]["nighthawk"]
    assert ae_p1["led_energy_wh"] == pytest.approx(14 * 1.0 * 20.0 / 10.0 / 3600)
    assert nh["episodes"] == 3 and nh["paused_s"] == pytest.approx(0.2)
    assert nh["episode_start_m"] == pytest.approx([0.2, 5.7, 10.1])
    assert [nh[f"episodes_{s}"] for s in tracking.SEGMENTS] == [0, 0, 1, 1]
    assert ae_p1["episodes_inside"] == 0
    assert ae_p1["mean_exposure_ms"] == pytest.approx(15.0)
    # The grey spread per segment, from frames.csv read here on its own.
    with open(root / "nighthawk" / "frames.csv") as f:
        frames = list(csv.DictReader(f))
    length = results["run"]["pipe_length_m"]
    for seg in tracking.SEGMENTS:
        grey = [float(r["mean_intensity"]) for r in frames
                if tracking.segment(float(r["position_m"]), length) == seg]
        if grey:
            assert nh[f"grey_p10_{seg}"] == pytest.approx(np.percentile(grey, 10))
            assert nh[f"grey_p90_{seg}"] == pytest.approx(np.percentile(grey, 90))
            assert nh[f"mean_score_{seg}"] is not None
        else:
            assert nh[f"grey_p10_{seg}"] is None
    assert ae_p1["detectors"]["klt"]["mean_track_length"] > results["configs"]["ae-p0"]["detectors"]["klt"][
        "mean_track_length"]

    study = results["metric_study"]["sim"]
    assert study["positions"] == [1.0, 8.0] and len(study["samples"]) == 12
    assert study["detectors"] == list(features.DETECTORS)
    assert study["metrics"] == ["mean_intensity", "m_exposedness", "m_constant"]
    assert study["rho"]["m_constant"]["orb"]["median"] is None  # constant metric: ρ undefined
    assert study["rho"]["m_exposedness"]["klt"]["median"] > 0.5
    assert "real" not in results["metric_study"]

    report = (root / "report.md").read_text()
    for heading in ("## Run", "## Definitions", "## Results per configuration, beside the paper",
                    "## Per segment", "## Metric study: simulator sweep", "## Findings"):
        assert heading in report
    assert "abc1234" in report and "nighthawk experiment culvert --seed 7" in report
    assert '| objective | `"guarded"` |' in report
    assert "| quantity | AE & P=0 (ae-p0) | AE & P=1 (ae-p1) | NightHawk (nighthawk) |" in report
    assert "| configuration | detector | outside | entrance | inside | exit |" in report
    assert "6.94" in report and "14.98" in report and "54" in report
    assert "relative to AE & P=1 (ae-p1): " in report and "(the paper: +47.7 %" in report
    assert "darker than the auto-exposed frames" in report
    for image in ("mission.png", "tracks.png", "metric_study.png"):
        assert (root / image).stat().st_size > 10_000
        assert f"]({image})" in report


def test_same_input_same_results_with_any_number_of_jobs(experiment):
    root, _ = experiment
    first = (root / "results.json").read_bytes()
    again = run_cli(root, "--jobs", "2")
    assert again.returncode == 0, again.stderr
    assert (root / "results.json").read_bytes() == first


def test_max_frames_and_a_real_image_study(tmp_path):
    make_experiment(str(tmp_path), frames=6)
    os.rename(tmp_path / "sweep", tmp_path / "real")
    done = run_cli(tmp_path, "--max-frames", "4", "--detectors", "orb", "--study-detectors", "orb,klt")
    assert done.returncode == 0, done.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    assert list(results["metric_study"]) == ["real"]
    assert results["metric_study"]["real"]["detectors"] == ["orb", "klt"]
    assert all(r["frames"] == 4 and set(r["detectors"]) == {"orb"} for r in results["configs"].values())
    report = (tmp_path / "report.md").read_text()
    assert "## Metric study: real images" in report and "at 2 scenes" in report
    assert "## Metric study: simulator sweep" not in report
    assert (tmp_path / "metric_study_real.png").exists()


def drop_line(relative, index):
    def drop(root):
        path = os.path.join(root, relative)
        with open(path) as f:
            lines = f.readlines()
        with open(path, "w") as f:
            f.writelines(lines[:index] + lines[index + 1:])
    return drop


@pytest.mark.parametrize("breakage, message", [
    (lambda root: open(os.path.join(root, "run.json"), "w").write("{"), "run.json: not valid JSON"),
    (lambda root: open(os.path.join(root, "run.json"), "w").write('{"commit": "x"}'), "key 'seed' missing"),
    (lambda root: os.remove(os.path.join(root, "ae-p1", "scores.csv")), "ae-p1/scores.csv: missing"),
    (lambda root: open(os.path.join(root, "nighthawk", "frames.csv"), "w").write("seq,file\n1,a.png\n"),
     "nighthawk/frames.csv: header lacks time_s"),
    (lambda root: os.remove(os.path.join(root, "ae-p0", "frame_000001.png")), "frame_000001.png: image not found"),
    (lambda root: os.remove(os.path.join(root, "sweep", "p1_P0_e1000_1.png")), "p1_P0_e1000_1.png: image not found"),
    (drop_line(os.path.join("sweep", "frames.csv"), 2), r"sweep/frames.csv line 3: pair = '0', expected 1"),
    (drop_line(os.path.join("ae-p0", "frames.csv"), 1), r"ae-p0/scores.csv line 2: frame_seq 0 is not a seq"),
])
def test_malformed_directory_names_the_file(tmp_path, breakage, message):
    make_experiment(str(tmp_path), frames=3)
    breakage(str(tmp_path))
    with pytest.raises(evaluate.ExperimentError, match=message):
        evaluate.evaluate(str(tmp_path), evaluate.parse_args([str(tmp_path), "--study-detectors", "orb"]))


def test_cli_reports_a_missing_directory_without_a_traceback(tmp_path):
    done = run_cli(tmp_path / "absent")
    assert done.returncode == 2
    assert "absent: not a directory" in done.stderr and "Traceback" not in done.stderr


def test_real_image_study_scores_and_matches_reference_pairs(tmp_path):
    """The real-image metric study end to end on one scene: pairs, nighthawk's scores, ρ per detector."""
    import real_images

    binary = real_images.default_binary()
    if not os.path.exists(binary):
        pytest.skip(f"{binary} is not built (cargo build)")
    out = tmp_path / "real"
    assert real_images.main([str(out), "--scenes", "brick", "--nighthawk", binary]) == 0
    results = json.loads((out / "results.json").read_text())
    study = results["study"]
    assert len(study["samples"]) == len(real_images.VARIANTS)
    assert {"guarded_faster2d2", "m_feat_r2d2", "m_shim"} <= set(study["metrics"])
    darkest = min(study["samples"], key=lambda s: s["exposure_us"])
    original = next(s for s in study["samples"] if s["exposure_us"] == 1000)
    assert darkest["matches"]["orb"] < original["matches"]["orb"], "a ×0.01 frame should match worse"
    assert "Metric study: real images" in (out / "report.md").read_text()


def test_the_interval_across_seeds_is_students_t():
    import aggregate

    stat = aggregate.interval([1.0, 2.0, 3.0, None])
    assert stat["mean"] == 2.0 and stat["n"] == 3
    assert stat["ci95"] == pytest.approx(4.303 * 1.0 / np.sqrt(3))
    assert aggregate.interval([5.0])["ci95"] is None
    assert aggregate.interval([None])["mean"] is None
    assert aggregate.show(stat, 100, 1) == "200.0 ± 248.4"


def test_vo_verdicts_come_from_the_per_seed_differences():
    import aggregate

    def seed(nighthawk, baseline):
        vo = lambda rate: {"orb": {"vo": {"walked": {"all": {"failure_rate": rate},  # noqa: E731
                                                     "segments": {"inside": {"failure_rate": rate}}}}}}
        return {"configs": {"nh": {"detectors": vo(nighthawk)}, "ae": {"detectors": vo(baseline)}}}

    # Seeds differ a lot from each other, but NightHawk is below the baseline on every one by 1–2 points:
    # the means' intervals overlap, the paired difference does not reach 0.
    seeds = [seed(0.10, 0.11), seed(0.30, 0.32), seed(0.50, 0.515)]
    difference = aggregate.paired_difference(seeds, "nh", "ae", "orb", "walked", "inside")
    assert difference["mean"] == pytest.approx(-0.015) and difference["n"] == 3
    assert aggregate.verdict(difference) == "lower"
    assert aggregate.verdict(aggregate.paired_difference([seed(0.1, 0.2), seed(0.3, 0.1)], "nh", "ae", "orb",
                                                         "walked", "inside")) == "no difference resolved"
    assert aggregate.verdict(aggregate.paired_difference(seeds[:1], "nh", "ae", "orb", "walked", None)) \
        == "not resolved: one seed"
    assert aggregate.verdict(aggregate.interval([0.02, 0.03, 0.025])) == "higher"


def test_paired_targets_say_better_or_worse_by_which_way_each_measure_points():
    import aggregate
    import tracking

    def result(rate, length, auto_exposure):
        per_segment = {seg: {"failure_rate": rate} for seg in tracking.SEGMENTS}
        lengths = {seg: {"mean_surface_track_length": length} for seg in tracking.SEGMENTS}
        return {"auto_exposure": auto_exposure,
                "detectors": {"orb": {"mean_surface_track_length": length, "segments": lengths,
                                      "vo": {"walked": {"all": {"failure_rate": rate}, "segments": per_segment}}}}}

    # NightHawk fails VO less (better) and tracks shorter (worse) than AE on every seed.
    seeds = [{"configs": {"nh": result(0.10 + k, 3.0 + k, False), "ae": result(0.12 + k, 3.5 + k, True)}}
             for k in (0.0, 0.1, 0.25)]
    seeds[1]["configs"]["nh"]["detectors"]["orb"]["vo"]["walked"]["segments"]["exit"]["failure_rate"] = 0.5
    targets = aggregate.paired_targets(["ae", "nh"], ["orb"], seeds)
    cells = targets["nh vs ae"]
    assert cells["vo_failure_walked/orb/mission"]["verdict"] == "better"
    assert cells["vo_failure_walked/orb/inside"]["mean"] == pytest.approx(-0.02)
    assert cells["vo_failure_walked/orb/exit"]["verdict"] == "no difference resolved"
    assert cells["surface_track_length/orb/mission"]["verdict"] == "worse"
    section = aggregate.paired_section(targets, ["orb"])
    assert "-2.0 ± 0.0 **better**" in section and "**worse**" in section


def test_reuse_takes_unchanged_missions_from_results_json_and_redoes_changed_ones(experiment, monkeypatch):
    root, _ = experiment
    options = evaluate.parse_args([str(root), "--reuse", "--study-detectors", "orb"])
    evaluate.evaluate(str(root), options)
    evaluated = []
    real = evaluate.evaluate_mission
    monkeypatch.setattr(evaluate, "evaluate_mission",
                        lambda directory, config, mission, **kw: evaluated.append(config)
                        or real(directory, config, mission, **kw))
    evaluate.evaluate(str(root), options)
    assert evaluated == []
    frames = root / "nighthawk" / "frames.csv"
    frames.write_text(frames.read_text())  # same rows, a new mtime: the mission counts as changed
    evaluate.evaluate(str(root), options)
    assert evaluated == ["nighthawk"]


def test_compare_pairs_one_config_across_two_folders_on_the_seeds_both_have(tmp_path):
    import compare
    import tracking

    def result(rate, jumps):
        per_segment = {seg: {"failure_rate": rate} for seg in tracking.SEGMENTS}
        lengths = {seg: {"mean_surface_track_length": 3.0} for seg in tracking.SEGMENTS}
        return {"auto_exposure": False, "brightness_jumps": jumps,
                "detectors": {"orb": {"mean_surface_track_length": 3.0, "segments": lengths,
                                      "vo": {"walked": {"all": {"failure_rate": rate}, "segments": per_segment}}}}}

    def folder(name, values, config="nighthawk-single-shot"):
        for seed, (rate, jumps) in values.items():
            (tmp_path / name / f"seed-{seed}").mkdir(parents=True)
            (tmp_path / name / f"seed-{seed}" / "results.json").write_text(json.dumps(
                {"run": {"seed": seed}, "options": {"detectors": ["orb"]},
                 "configs": {config: result(rate, jumps)}}))
        return str(tmp_path / name)

    # The candidate fails VO 2–3 points less on seeds 1–3 and jumps more; seed 4 is only in the new folder.
    new = folder("v4", {1: (0.10, 0.03), 2: (0.30, 0.05), 3: (0.20, 0.04), 4: (0.9, 0.9)})
    old = folder("v3", {1: (0.12, 0.01), 2: (0.33, 0.02), 3: (0.225, 0.015)})
    assert compare.main([new, old, "--names", "v4,v3"]) == 0
    found = json.loads((tmp_path / "v4" / "against-v3.json").read_text())
    assert found["seeds"] == [1, 2, 3]
    cell = found["paired"]["vo_failure_walked/orb/mission"]
    assert cell["mean"] == pytest.approx(-0.025) and cell["verdict"] == "better"
    assert found["costs"]["brightness_jumps"]["verdict"] == "worse"
    assert found["costs"]["led_energy_wh"]["n"] == 0
    text = (tmp_path / "v4" / "against-v3.md").read_text()
    assert "v4 − v3, paired per seed" in text and "-2.5 ± " in text and "**worse**" in text
    # A candidate recorded alone, against a baseline configuration that only the other folder evaluated.
    baseline = folder("ae", {1: (0.15, 0.0), 2: (0.35, 0.0), 3: (0.25, 0.0)}, config="ae-p1")
    assert compare.main([new, baseline, "--names", "v4,ae", "--old-config", "ae-p1"]) == 0
    found = json.loads((tmp_path / "v4" / "against-ae.json").read_text())
    assert found["old_config"] == "ae-p1" and found["seeds"] == [1, 2, 3]
    assert found["paired"]["vo_failure_walked/orb/mission"]["mean"] == pytest.approx(-0.05)
    text = (tmp_path / "v4" / "against-ae.md").read_text()
    assert "nighthawk-single-shot against ae-p1" in text and "--old-config ae-p1" in text
    # Without --old-config the baseline folder has no nighthawk-single-shot to pair with.
    assert compare.main([new, baseline, "--names", "v4,ae"]) == 2
    # Nothing shared: a clear error, not an empty report.
    lone = folder("v5", {9: (0.1, 0.1)})
    assert compare.main([lone, old]) == 2
    with pytest.raises(SystemExit):
        compare.main([new, old, "--names", "same,same"])
