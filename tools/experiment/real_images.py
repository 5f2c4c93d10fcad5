"""The metric study on the project's real images: ../shared/reference/images (four real CC0 scenes, each as
captured, darkened in linear light ×0.1 and ×0.01 with sensor-like noise, and overexposed ×8).

The project has no real consecutive frames, so each image's second frame is synthetic: the same image shifted by
(3, 2) px, and both frames get fresh Gaussian noise of the image's own estimated σ, so their noise is not
identical (frozen noise would match as if it were texture). Every metric and objective is computed by
`nighthawk score` on the first frame at the graph's 160x120, and matches come from the same detectors as the
simulator study. With four exposures per scene, ρ per scene takes few values: read it as a ranking check.

    python tools/experiment/real_images.py OUT [--nighthawk target/release/nighthawk] [--scenes brick,camera]

writes OUT/real/ (pairs and frames.csv), OUT/results.json, OUT/report.md and OUT/metric_study_real.png.
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import evaluate  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
REFERENCE = os.path.join(ROOT, "..", "shared", "reference", "images")
SCENES = ["brick", "camera", "grass", "gravel"]
# File suffix and the linear-light gain it stands for (the study's stand-in for exposure).
VARIANTS = [("_dark0.01", 0.01), ("_dark0.1", 0.1), ("", 1.0), ("_over8", 8.0)]
SHIFT_YX = (2, 3)
SIZE = "320x240"
# nighthawk score's JSON keys → the study's columns (the same names as the simulator sweep's).
R2D2_KEYS = ["m_feat", "keypoints", "guarded"]
CLASSIC_KEYS = ["mean_intensity", "m_shim", "m_softperc", "ewg"]


def default_binary():
    for build in ("release", "debug"):
        path = os.path.join(ROOT, "target", build, "nighthawk")
        if os.path.exists(path):
            return path
    return os.path.join(ROOT, "target", "release", "nighthawk")


def make_pairs(out, scenes, seed):
    """Writes the frame pairs; returns (scene index, scene, gain, file 0, file 1) per setting."""
    rng = np.random.default_rng(seed)
    folder = os.path.join(out, "real", "frames")
    os.makedirs(folder, exist_ok=True)
    settings = []
    for index, scene in enumerate(scenes):
        for suffix, gain in VARIANTS:
            source = os.path.join(REFERENCE, f"{scene}_{SIZE}{suffix}.png")
            try:
                image = np.asarray(Image.open(source).convert("L"), dtype=np.float64)
            except OSError as e:
                raise evaluate.ExperimentError(f"{source}: {e} (the reference images live in ../shared)") from e
            sigma = max(evaluate.noise_sigma(image), 0.5)
            dy, dx = SHIFT_YX
            crops = (image[:-dy, :-dx], image[dy:, dx:])
            names = []
            for pair, crop in enumerate(crops):
                noisy = np.clip(np.rint(crop + rng.normal(0.0, sigma, crop.shape)), 0, 255).astype(np.uint8)
                name = f"{scene}{suffix or '_x1'}_{pair}.png"
                Image.fromarray(noisy).save(os.path.join(folder, name))
                names.append(name)
            settings.append((index, scene, gain, *names))
    return settings


def score(binary, files, model):
    """nighthawk score --json on `files`: one dict per file, in order."""
    command = [binary, "score", "--json", "--size", "160x120", "--model", model, *files]
    try:
        done = subprocess.run(command, capture_output=True, text=True, check=False)
    except OSError as e:
        raise evaluate.ExperimentError(f"cannot run {binary}: {e} (build it: cargo build --release)") from e
    if done.returncode != 0:
        raise evaluate.ExperimentError(f"{' '.join(command[:6])} … failed: {done.stderr.strip()}")
    return [json.loads(line) for line in done.stdout.splitlines() if line.strip()]


def write_frames_csv(out, settings, binary):
    folder = os.path.join(out, "real")
    firsts = [os.path.join(folder, "frames", s[3]) for s in settings]
    by_model = {model: score(binary, firsts, model) for model in ("r2d2", "faster2d2")}
    columns = [f"{k}_{m}" for m in by_model for k in R2D2_KEYS] + CLASSIC_KEYS
    lines = ["position_m,led_power,exposure_us,pair,file," + ",".join(columns)]
    for i, (index, _scene, gain, first, second) in enumerate(settings):
        values = [by_model[m][i][k] for m in by_model for k in R2D2_KEYS]
        values += [by_model["r2d2"][i][k] for k in CLASSIC_KEYS]
        lines.append(f"{index},0,{gain * 1000:g},0,frames/{first}," + ",".join(f"{v!r}" for v in values))
        lines.append(f"{index},0,{gain * 1000:g},1,frames/{second}," + ",".join("" for _ in values))
    with open(os.path.join(folder, "frames.csv"), "w") as f:
        f.write("\n".join(lines) + "\n")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out")
    p.add_argument("--nighthawk", default=default_binary(), help="the nighthawk binary (scores the frames)")
    p.add_argument("--scenes", default=",".join(SCENES), help="comma-separated subset of " + ",".join(SCENES))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=1)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    scenes = [s for s in args.scenes.split(",") if s]
    unknown = [s for s in scenes if s not in SCENES]
    if unknown or not scenes:
        p.error(f"--scenes: unknown {unknown}; choose from {','.join(SCENES)}")
    options = evaluate.parse_args([args.out, "--jobs", str(args.jobs)])
    try:
        settings = make_pairs(args.out, scenes, args.seed)
        write_frames_csv(args.out, settings, args.nighthawk)
        study = evaluate.evaluate_study(args.out, "real", options)
    except evaluate.ExperimentError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    image = "metric_study_real.png"
    evaluate.plot_study(os.path.join(args.out, image), "real", study)
    scene_names = ", ".join(f"{i} = {s}" for i, s in enumerate(scenes))
    report = [
        "# Metric study on the project's real images",
        __doc__.split("\n\n")[1].replace("\n", " "),
        f"Scenes: {scene_names}. Settings per scene: linear-light gain ×0.01, ×0.1, ×1, ×8 (in the table's "
        "exposure column as gain × 1000).",
        evaluate.study_section("real", study, image),
        "## Findings\n\n" + "\n".join(f"- {f}" for f in evaluate.study_findings("real", study)),
    ]
    with open(os.path.join(args.out, "report.md"), "w") as f:
        f.write("\n\n".join(report) + "\n")
    with open(os.path.join(args.out, "results.json"), "w") as f:
        json.dump({"scenes": scenes, "seed": args.seed, "study": study}, f, indent=1, sort_keys=True)
    print(f"wrote {os.path.join(args.out, 'report.md')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
