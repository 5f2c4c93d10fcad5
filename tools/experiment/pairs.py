"""Walked-pair VO of one segment, pair by pair, split by what changed between the two frames.

    python tools/experiment/pairs.py DIR [DIR ...] --configs ae-p1,nighthawk-single-shot
        [--segment outside] [--detector orb] [--out FILE]
    python tools/experiment/pairs.py --from-csv FILE.csv --configs … [--segment …] [--detector …] [--out FILE]

DIR is a seed folder of `nighthawk experiment culvert` (run.json and one folder per configuration) or an
experiment folder holding seed-* folders. Every walked pair whose first frame lies in the segment is made and
judged exactly as evaluate.py makes and judges it (the same frames, detections, pairing and RANSAC seed), so
the failure rate over all classes is evaluate.py's walked-pair rate of that segment. Each pair is then put in
one class:

- *LED step*: the LED power differs between the two frames (a probe, or a setting being applied);
- *steady*: the same LED power and mean grey within 2 % (what the controller holds between its moves);
- *grey change*: the same LED power, the mean grey changed by more.

--from-csv remakes the tables from the pairs of an earlier run's CSV, without its recordings (which are not
kept): a new split of old pairs, FILE.md alone. The CSV does not say its segment and detector, so --segment
and --detector must name the run's for the title to be right.

Writes FILE.md (failure rate, median matches and inliers per seed, configuration and part) and FILE.csv
(one row per pair). A configuration's frames failing more often even in steady pairs points at the frames
themselves, not at the controller's moves. With two or more configurations, each after the first is also set
beside the first pair by pair: the pairs both fail, and those only one fails (McNemar's test), which tells the
same pairs failing more often from verdicts that flip between near-equal frames. That comparison is made
twice: by the candidate's class, and by the LED power of the candidate's first frame (off below 0.2, full from
0.8), which tells whether the candidate's frames fail more where it dimmed the LED.
"""

import argparse
import collections
import csv
import glob
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import evaluate  # noqa: E402
import features  # noqa: E402
import tracking  # noqa: E402
import vo  # noqa: E402

CLASSES = ("steady", "grey change", "LED step")
# LED powers closer than this are the same power (frames.csv writes four decimals).
LED_STEP = 5e-4
# Mean greys within this ratio of each other are the same brightness.
STEADY_GREY = 0.02
# The LED bands of a pair's first frame: off below the first power, full from the second.
LED_OFF_BELOW, LED_FULL_FROM = 0.2, 0.8
LED_BANDS = (f"LED < {LED_OFF_BELOW}", f"LED {LED_OFF_BELOW}–{LED_FULL_FROM}", f"LED ≥ {LED_FULL_FROM}")


def led_band(pair):
    power = pair["led_a"]
    return LED_BANDS[0] if power < LED_OFF_BELOW else LED_BANDS[2] if power >= LED_FULL_FROM else LED_BANDS[1]


def pair_class_of(pair):
    return pair["class"]


# The ways a segment's pairs are split: what names a pair's part, and the parts in order.
SPLITS = ((pair_class_of, CLASSES), (led_band, LED_BANDS))


def pair_class(a, b):
    if abs(b["led_power"] - a["led_power"]) > LED_STEP:
        return "LED step"
    grey_a, grey_b = a["mean_intensity"], b["mean_intensity"]
    if grey_a > 0 and abs(grey_b / grey_a - 1) <= STEADY_GREY:
        return "steady"
    return "grey change"


def mission_pairs(directory, config, segment, detector, settings=features.DEFAULT):
    """The walked pairs of ``config``'s mission in ``directory`` whose first frame lies in ``segment``, as
    evaluate.evaluate_mission makes them, each with its VO verdict and the two frames' settings."""
    run = evaluate.load_run(directory)
    walking_frame_m = evaluate.walking_frame(run)
    if walking_frame_m is None:
        raise evaluate.ExperimentError(f"{directory}/run.json: no walking speed, so no walked pairs")
    mission = evaluate.load_mission(directory, config, None)
    sequence = [f for f in mission.frames if f["file"] and not f["paused"]]
    if any(f["pose"] is None for f in sequence):
        raise evaluate.ExperimentError(f"{directory}/{config}/frames.csv: no poses (x_m, y_m, qw, …), so no VO")
    k = vo.intrinsics(run["width"], run["height"], run.get("hfov_deg", evaluate.DEFAULT_HFOV_DEG))
    shape = (run["height"], run["width"])
    walked = vo.WalkedPairs(walking_frame_m)
    out = []
    for i, frame in enumerate(sequence):
        img = evaluate._load_image(os.path.join(directory, config, frame["file"]), shape)
        found = None if detector == "klt" else features.detect(img, detector, settings)
        where = tracking.segment(frame["position_m"], run["pipe_length_m"])
        for (img_a, found_a, where_a, frame_a), pose_a, lag in walked.add((img, found, where, frame),
                                                                           frame["pose"]):
            if where_a != segment:
                continue
            a, b = features.matched_points(img_a, img, detector, settings, found_a, found)
            verdict = vo.evaluate_pair(a, b, k, vo.relative_pose(pose_a, frame["pose"]), seed=i)
            out.append({"seed": run["seed"], "config": config, "seq_a": frame_a["seq"], "seq_b": frame["seq"],
                        "lag": lag, "class": pair_class(frame_a, frame),
                        "led_a": frame_a["led_power"], "led_b": frame["led_power"],
                        "grey_a": frame_a["mean_intensity"], "grey_b": frame["mean_intensity"],
                        "exposure_a_us": frame_a["exposure_us"], "exposure_b_us": frame["exposure_us"],
                        "matches": verdict["matches"], "inliers": verdict["inliers"],
                        "failed": verdict["failed"]})
    return out


def read_pairs(path):
    """The pairs of a CSV this tool wrote, with their types back."""
    numbers = {"seed": int, "seq_a": int, "seq_b": int, "lag": int, "matches": int, "inliers": int,
               "led_a": float, "led_b": float, "grey_a": float, "grey_b": float,
               "exposure_a_us": float, "exposure_b_us": float}
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        return [{**r, **{k: cast(r[k]) for k, cast in numbers.items()}, "failed": r["failed"] == "True"}
                for r in rows]
    except (OSError, KeyError, ValueError) as e:
        raise evaluate.ExperimentError(f"{path}: not a pairs CSV of this tool ({e})") from e


def seed_dirs(paths):
    out = []
    for path in paths:
        if os.path.exists(os.path.join(path, "run.json")):
            out.append(path)
            continue
        found = sorted(glob.glob(os.path.join(path, "seed-*")))
        if not found:
            raise evaluate.ExperimentError(f"{path}: neither a seed folder (run.json) nor one holding seed-*")
        out.extend(found)
    return out


def summary(pairs):
    if not pairs:
        return {"pairs": 0, "failures": 0, "failure_rate": None, "median_matches": None, "median_inliers": None}
    return {"pairs": len(pairs), "failures": sum(p["failed"] for p in pairs),
            "failure_rate": sum(p["failed"] for p in pairs) / len(pairs),
            "median_matches": float(np.median([p["matches"] for p in pairs])),
            "median_inliers": float(np.median([p["inliers"] for p in pairs]))}


def table(pairs, configs):
    """Rows (seed, config, part, summary) per seed and configuration: every class, every LED band of the
    pairs' first frames, and then all pairs."""
    by = collections.defaultdict(list)
    for p in pairs:
        by[(p["seed"], p["config"])].append(p)
    rows = []
    for seed in sorted({p["seed"] for p in pairs}):
        for config in configs:
            mine = by[(seed, config)]
            for part, names in SPLITS:
                for name in names:
                    rows.append((seed, config, name, summary([p for p in mine if part(p) == name])))
            rows.append((seed, config, "all", summary(mine)))
    return rows


def mcnemar_p(only_a, only_b):
    """McNemar's exact two-sided p: the chance, if each discordant pair were a fair coin between the two
    configurations, of a split at least this uneven."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(only_a, only_b) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def agreement(pairs, configs, split=pair_class_of, names=CLASSES):
    """Rows (seed, candidate, name, counts): each configuration after the first against the first on the
    same pairs (the same two frame numbers; a lockstep mission walks every configuration through the same
    poses), split by the candidate's pair: ``split`` names its part, one of ``names`` (default its class).
    Whether the two fail on the same pairs tells a difference of the frames (the same pairs fail more) from
    verdicts that flip at random between near-equal frames."""
    reference, *candidates = configs
    verdicts = collections.defaultdict(dict)
    for p in pairs:
        verdicts[(p["seed"], p["config"])][(p["seq_a"], p["seq_b"])] = p
    rows = []
    for seed in sorted({p["seed"] for p in pairs}):
        ref = verdicts[(seed, reference)]
        for candidate in candidates:
            mine = verdicts[(seed, candidate)]
            both = [(ref[k], mine[k]) for k in mine if k in ref]
            for name in tuple(names) + ("all",):
                chosen = [(r, c) for r, c in both if name == "all" or split(c) == name]
                counts = collections.Counter((r["failed"], c["failed"]) for r, c in chosen)
                row = {"paired": len(chosen), "both_ok": counts[(False, False)],
                       "only_reference": counts[(True, False)], "only_candidate": counts[(False, True)],
                       "both_failed": counts[(True, True)]}
                row["p"] = mcnemar_p(row["only_reference"], row["only_candidate"])
                rows.append((seed, candidate, name, row))
    return rows


def report(pairs, configs, segment, detector, command):
    lines = [f"# Walked-pair VO {segment}, {detector.upper()}, by what changed between the two frames", "",
             f"`{command}`. Pairs and their verdicts as evaluate.py makes them; *steady*: the same LED power "
             f"and mean grey within {100 * STEADY_GREY:.0f} %; *grey change*: the same LED power, the grey "
             f"changed by more; *LED step*: the LED power changed; *{LED_BANDS[0]}* …: the LED power of the "
             "pair's first frame. Every row: the CSV beside this file.", "",
             "| seed | configuration | pairs | failed | failure rate | median matches | median inliers |",
             "|---|---|---|---|---|---|---|"]
    for seed, config, name, s in table(pairs, configs):
        rate = "–" if s["failure_rate"] is None else f"{100 * s['failure_rate']:.1f} %"
        matches = "–" if s["median_matches"] is None else f"{s['median_matches']:.0f}"
        inliers = "–" if s["median_inliers"] is None else f"{s['median_inliers']:.0f}"
        lines.append(f"| {seed} | {config}: {name} | {s['pairs']} | {s['failures']} | {rate} | {matches} | "
                     f"{inliers} |")
    if len(configs) > 1:
        lines += ["", f"## The same pairs against {configs[0]}", "",
                  "Each pair of a configuration beside the same pair (the same two frame numbers) of "
                  f"{configs[0]}, by the configuration's class. *p*: McNemar's exact two-sided test of the "
                  "pairs only one of the two failed, each taken as a fair coin. Neighbouring pairs share a "
                  "frame, so they are not independent and the true p is larger.", "",
                  f"| seed | configuration: class | paired | both ok | only {configs[0]} failed | "
                  "only it failed | both failed | p |", "|---|---|---|---|---|---|---|---|"]
        lines += agreement_rows(agreement(pairs, configs))
        lines += ["", f"## The same pairs against {configs[0]}, by the LED power of the candidate's first frame",
                  "", f"As above, split by the LED power the candidate had on the pair's first frame (the "
                  f"reference's own power may differ): below {LED_OFF_BELOW}, between, from {LED_FULL_FROM}.", "",
                  f"| seed | configuration: LED | paired | both ok | only {configs[0]} failed | "
                  "only it failed | both failed | p |", "|---|---|---|---|---|---|---|---|"]
        lines += agreement_rows(agreement(pairs, configs, led_band, LED_BANDS))
    return "\n".join(lines) + "\n"


def agreement_rows(rows):
    return [f"| {seed} | {candidate}: {name} | {row['paired']} | {row['both_ok']} | {row['only_reference']} | "
            f"{row['only_candidate']} | {row['both_failed']} | {row['p']:.2g} |" for seed, candidate, name, row in rows]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dirs", nargs="*", help="seed folders, or experiment folders holding seed-* folders")
    p.add_argument("--from-csv", default=None, help="remake the tables from this CSV of an earlier run (give "
                                                    "its --segment and --detector: the CSV does not say them)")
    p.add_argument("--configs", required=True, help="configurations, comma-separated")
    p.add_argument("--segment", default="outside", choices=tracking.SEGMENTS)
    p.add_argument("--detector", default="orb", type=evaluate.detector_list)
    p.add_argument("--out", default=None, help="FILE: writes FILE.md and FILE.csv (default: the first DIR's "
                                               "pairs-SEGMENT-DETECTOR)")
    args = p.parse_args(argv)
    if len(args.detector) != 1:
        p.error("--detector takes one detector")
    detector = args.detector[0]
    if bool(args.dirs) == bool(args.from_csv):
        p.error("give seed folders, or --from-csv FILE, not both")
    configs = [c for c in args.configs.split(",") if c]
    try:
        if args.from_csv:
            pairs = [q for q in read_pairs(args.from_csv) if q["config"] in configs]
            if not pairs:
                raise evaluate.ExperimentError(f"{args.from_csv}: no pairs of {', '.join(configs)}")
        else:
            pairs = []
            for directory in seed_dirs(args.dirs):
                for config in configs:
                    evaluate.progress(f"{directory}: {config}")
                    pairs.extend(mission_pairs(directory, config, args.segment, detector))
    except evaluate.ExperimentError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    default = os.path.splitext(args.from_csv)[0] + "-split" if args.from_csv else \
        os.path.join(args.dirs[0], f"pairs-{args.segment}-{detector}")
    out = args.out or default
    command = "tools/experiment/pairs.py " + " ".join(argv if argv is not None else sys.argv[1:])
    with open(out + ".md", "w") as f:
        f.write(report(pairs, configs, args.segment, detector, command))
    if args.from_csv:
        # Its pairs are the CSV's: one copy of them.
        print(f"wrote {out}.md (the pairs: {args.from_csv})")
        return 0
    with open(out + ".csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(pairs[0]) if pairs else ["seed"])
        writer.writeheader()
        writer.writerows(pairs)
    print(f"wrote {out}.md and {out}.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
