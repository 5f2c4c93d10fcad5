"""Combine the seeds of a `nighthawk experiment culvert` run: means with 95 % intervals, a report.

    python tools/experiment/aggregate.py DIR

Reads DIR/seed-*/results.json (each written by evaluate.py) and, when present, DIR/sensitivity/*/results.json.
Writes DIR/results.json (every number per seed and the aggregates), DIR/report.md, DIR/tracks.png and
DIR/vo.png. The 95 % interval is the t interval of the mean across seeds (Student's t, n − 1 degrees of
freedom); one seed gives no interval.
"""

import glob
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import evaluate  # noqa: E402
import tracking  # noqa: E402

# Two-sided 97.5 % quantiles of Student's t for 1..10 degrees of freedom.
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}
COST_KEYS = (("led_energy_wh", "LED energy (Wh)", 1, 3), ("mean_exposure_ms", "mean Δt (ms)", 1, 2),
             ("mean_led_power", "mean LED power (%)", 100, 1), ("paused_s", "time paused (s)", 1, 1),
             ("duration_s", "mission time (s)", 1, 1), ("episodes", "episodes", 1, 1),
             ("mean_intensity", "mean grey", 1, 1), ("paused_fraction", "time paused (% of mission)", 100, 1),
             ("brightness_jumps", "brightness jumps > 5 % (% of frame pairs)", 100, 1),
             *((f"grey_p{p}_{seg}", f"mean grey {seg}, {p}th percentile", 1, 1)
               for seg in ("outside", "exit") for p in (10, 90)),
             *((f"mean_score_{seg}", f"mean score M {seg}", 1, 0) for seg in ("outside", "exit")),
             ("evaluations_per_episode", "evaluations per episode", 1, 1),
             ("episodes_outside", "episodes triggered outside (after the start-up one)", 1, 1),
             ("episodes_entrance", "episodes triggered at the entrance", 1, 1),
             ("episodes_inside", "episodes triggered inside", 1, 1),
             ("episodes_exit", "episodes triggered at the exit", 1, 1))


def interval(values):
    """(mean, half-width of the 95 % interval, n) over the known values; None mean when there are none."""
    known = [v for v in values if v is not None]
    if not known:
        return {"mean": None, "ci95": None, "n": 0}
    mean = float(np.mean(known))
    if len(known) < 2:
        return {"mean": mean, "ci95": None, "n": 1}
    t = T_975.get(len(known) - 1, 1.96)
    return {"mean": mean, "ci95": float(t * np.std(known, ddof=1) / math.sqrt(len(known))), "n": len(known)}


def show(stat, scale=1.0, digits=2):
    if stat["mean"] is None:
        return "–"
    text = f"{stat['mean'] * scale:.{digits}f}"
    if stat["ci95"] is not None:
        text += f" ± {stat['ci95'] * scale:.{digits}f}"
    return text


def detector_value(result, detector, key, segment=None):
    found = result["detectors"][detector]
    return found[key] if segment is None else found["segments"][segment][key]


def vo_value(result, detector, pairing, key, segment=None):
    part = (result["detectors"][detector].get("vo") or {}).get(pairing)
    if part is None:
        return None
    return (part["all"] if segment is None else part["segments"][segment])[key]


def load(directory):
    seeds = []
    for path in sorted(glob.glob(os.path.join(directory, "seed-*", "results.json")),
                       key=lambda p: int(os.path.basename(os.path.dirname(p))[5:])):
        with open(path) as f:
            seeds.append(json.load(f))
    if not seeds:
        raise evaluate.ExperimentError(f"{directory}: no seed-*/results.json; run `nighthawk experiment culvert` "
                                       f"(it evaluates every seed) or tools/experiment/evaluate.py on each")
    sensitivity = {}
    for path in sorted(glob.glob(os.path.join(directory, "sensitivity", "*", "results.json"))):
        with open(path) as f:
            sensitivity[os.path.basename(os.path.dirname(path))] = json.load(f)
    return seeds, sensitivity


def aggregate(seeds):
    """Per configuration: every measure's interval across seeds."""
    configs = seeds[0]["run"]["configs"]
    detectors = seeds[0]["options"]["detectors"]
    out = {}
    for c in configs:
        results = [s["configs"][c] for s in seeds if c in s["configs"]]
        entry = {"cost": {key: interval([r.get(key) for r in results]) for key, *_ in COST_KEYS},
                 "recorded_by": sorted({r.get("recorded_by") or "unknown" for r in results}), "detectors": {}}
        for d in detectors:
            per = {}
            for key in ("mean_track_length", "mean_surface_track_length", "matches_per_frame"):
                per[key] = interval([detector_value(r, d, key) for r in results])
                per[key + "_segments"] = {seg: interval([detector_value(r, d, key, seg) for r in results])
                                          for seg in tracking.SEGMENTS}
            for pairing in evaluate.VO_PAIRINGS:
                for key in ("failure_rate", "median_rotation_error_deg", "median_translation_error_deg"):
                    name = f"vo_{key}_{pairing}"
                    per[name] = interval([vo_value(r, d, pairing, key) for r in results])
                    per[name + "_segments"] = {seg: interval([vo_value(r, d, pairing, key, seg) for r in results])
                                               for seg in tracking.SEGMENTS}
            entry["detectors"][d] = per
        out[c] = entry
    return out


def paired(seeds, config, baseline, value):
    """The interval of value(config) − value(baseline) across the seeds that have both (the same seed is
    the same pipe and noise, so the pairing removes what the seeds share)."""
    differences = []
    for s in seeds:
        if config in s["configs"] and baseline in s["configs"]:
            x, y = value(s["configs"][config]), value(s["configs"][baseline])
            if x is not None and y is not None:
                differences.append(x - y)
    return interval(differences)


def paired_difference(seeds, config, baseline, detector, pairing, segment):
    """The paired interval of config − baseline VO failure rate."""
    return paired(seeds, config, baseline, lambda r: vo_value(r, detector, pairing, "failure_rate", segment))


# What "never worse, better over the mission" is judged on: (name, title, value, scale, digits, higher is better).
PAIRED_MEASURES = (
    ("vo_failure_walked", "VO failure (pp), walked pairs",
     lambda r, d, seg: vo_value(r, d, "walked", "failure_rate", seg), 100, 1, False),
    ("surface_track_length", "surface l̄ (frames)",
     lambda r, d, seg: detector_value(r, d, "mean_surface_track_length", seg), 1, 2, True),
)


def paired_cells(seeds, config, baseline, detectors):
    """config − baseline for each measure of PAIRED_MEASURES, over the whole mission and per segment, with
    the side its interval excludes said as better or worse."""
    cells = {}
    for name, _, value, _, _, higher_is_better in PAIRED_MEASURES:
        for d in detectors:
            for seg in (None, *tracking.SEGMENTS):
                difference = paired(seeds, config, baseline, lambda r: value(r, d, seg))
                cells[f"{name}/{d}/{seg or 'mission'}"] = judged(difference, higher_is_better)
    return cells


def judged(difference, higher_is_better):
    """The difference with its verdict, lower or higher said as better or worse (as it stays when neither
    way is better: higher_is_better None)."""
    side = verdict(difference)
    if side in ("lower", "higher") and higher_is_better is not None:
        side = "better" if (side == "higher") == higher_is_better else "worse"
    return {**difference, "verdict": side}


def paired_targets(configs, detectors, seeds):
    """Every optimised configuration against every AE baseline (paired_cells)."""
    optimised = [c for c in configs if not seeds[0]["configs"][c]["auto_exposure"]]
    baselines = [c for c in configs if seeds[0]["configs"][c]["auto_exposure"]]
    return {f"{c} vs {b}": paired_cells(seeds, c, b, detectors) for c in optimised for b in baselines}


def paired_section(targets, detectors):
    """Markdown tables of paired_targets."""
    parts = []
    columns = ("mission", *tracking.SEGMENTS)
    for pair, cells in targets.items():
        c, b = pair.split(" vs ")
        rows = []
        for name, title, _, scale, digits, _ in PAIRED_MEASURES:
            for d in detectors:
                row = [title, evaluate.DETECTOR_LABELS[d]]
                for seg in columns:
                    cell = cells[f"{name}/{d}/{seg}"]
                    mark = {"better": " **better**", "worse": " **worse**"}.get(cell["verdict"], "")
                    row.append(show(cell, scale, digits) + mark)
                rows.append(row)
        parts.append(f"### {evaluate.label(c)} − {evaluate.label(b)}, paired per seed\n\n"
                     "Each cell: the mean over seeds of the per-seed difference ± its 95 % t half-width; "
                     "**better** or **worse** where the interval excludes 0.\n\n"
                     + evaluate.table(["measure", "detector", "whole mission", *tracking.SEGMENTS], rows))
    return "\n\n".join(parts)


def verdict(difference):
    """Lower or higher only when the 95 % interval of the difference excludes 0."""
    if difference["mean"] is None or difference["ci95"] is None:
        return "not resolved: one seed"
    if difference["mean"] + difference["ci95"] < 0:
        return "lower"
    if difference["mean"] - difference["ci95"] > 0:
        return "higher"
    return "no difference resolved"


def ratio_findings(configs, detectors, agg, seeds):
    """NightHawk's surface l̄ and VO failure against each baseline, per seed and as a mean ratio."""
    lines = []
    optimised = [c for c in configs if not seeds[0]["configs"][c]["auto_exposure"]]
    baselines = [c for c in configs if seeds[0]["configs"][c]["auto_exposure"]]
    for c in optimised:
        for b in baselines:
            parts = []
            for d in detectors:
                ratios = []
                for s in seeds:
                    x = detector_value(s["configs"][c], d, "mean_surface_track_length")
                    y = detector_value(s["configs"][b], d, "mean_surface_track_length")
                    if x is not None and y:
                        ratios.append(x / y)
                stat = interval(ratios)
                if stat["mean"] is not None:
                    parts.append(f"{evaluate.DETECTOR_LABELS[d]} {show(stat, 1, 2)}×")
            paper = ""
            if c in evaluate.PAPER and b in evaluate.PAPER:
                paper = (f" (the paper's l̄ ratio: "
                         f"{evaluate.PAPER[c]['mean_track_length'] / evaluate.PAPER[b]['mean_track_length']:.2f}×)")
            if parts:
                lines.append(f"Surface l̄ of {evaluate.label(c)} over {evaluate.label(b)}, per-seed ratio: "
                             f"{', '.join(parts)}{paper}.")
            for pairing in ("stride_1", "walked"):
                for seg in ("entrance", "inside"):
                    cells = []
                    for d in detectors:
                        x = agg[c]["detectors"][d][f"vo_failure_rate_{pairing}_segments"][seg]
                        y = agg[b]["detectors"][d][f"vo_failure_rate_{pairing}_segments"][seg]
                        if x["mean"] is not None and y["mean"] is not None:
                            difference = paired_difference(seeds, c, b, d, pairing, seg)
                            cells.append(f"{evaluate.DETECTOR_LABELS[d]} {show(x, 100, 1)} % vs "
                                         f"{show(y, 100, 1)} %, per-seed difference {show(difference, 100, 1)} "
                                         f"pp ({verdict(difference)})")
                    if cells:
                        lines.append(f"VO failure rate {seg}, {evaluate.PAIRING_LABELS[pairing]}, "
                                     f"{evaluate.label(c)} vs {evaluate.label(b)}: {'; '.join(cells)}.")
        energy = [(agg[c]["cost"]["led_energy_wh"]["mean"], agg[b]["cost"]["led_energy_wh"]["mean"], b)
                  for b in baselines]
        for x, y, b in energy:
            if x is not None and y:
                lines.append(f"LED energy of {evaluate.label(c)}: {100 * x / y:.0f} % of {evaluate.label(b)}'s.")
    return lines


def plot_tracks(path, configs, detectors, agg):
    values = {evaluate.label(c): [agg[c]["detectors"][d]["mean_surface_track_length"]["mean"] for d in detectors]
              for c in configs}
    errors = {evaluate.label(c): [(agg[c]["detectors"][d]["mean_surface_track_length"]["ci95"],) * 2
                                  for d in detectors] for c in configs}
    references = {evaluate.label(c): evaluate.PAPER[c]["mean_track_length"] for c in configs
                  if c in evaluate.PAPER}
    evaluate.plot_bars(path, [evaluate.DETECTOR_LABELS[d] for d in detectors], list(values), values, errors,
                       "surface-track l̄ (frames)", "Surface-track l̄, mean ± 95 % interval across seeds "
                       "(dashed: the paper's l̄)", references)


def plot_vo(path, configs, detectors, agg):
    plt = evaluate._pyplot()
    fig, axes = plt.subplots(2, len(detectors), figsize=(4.2 * len(detectors), 7), squeeze=False)
    colours = plt.get_cmap("tab10")
    x = np.arange(len(tracking.SEGMENTS))
    width = 0.8 / len(configs)
    for column, d in enumerate(detectors):
        for row, (key, scale, ylabel) in enumerate((("vo_failure_rate_stride_1", 100, "VO failure rate (%)"),
                                                     ("vo_median_rotation_error_deg_stride_1", 1,
                                                      "median rotation error (°)"))):
            ax = axes[row][column]
            for i, c in enumerate(configs):
                stats = [agg[c]["detectors"][d][key + "_segments"][s] for s in tracking.SEGMENTS]
                heights = [np.nan if s["mean"] is None else s["mean"] * scale for s in stats]
                errs = [0 if s["ci95"] is None else s["ci95"] * scale for s in stats]
                ax.bar(x - 0.4 + width * (i + 0.5), heights, width, yerr=errs, capsize=2, ecolor="0.3",
                       color=colours(i), label=evaluate.label(c))
            ax.set_xticks(x, tracking.SEGMENTS)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{evaluate.DETECTOR_LABELS[d]}, consecutive frames")
            ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Visual odometry against ground truth per segment: mean ± 95 % interval across seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(path, directory, seeds, sensitivity, agg, findings, targets):
    run = seeds[0]["run"]
    configs, detectors = run["configs"], seeds[0]["options"]["detectors"]
    labels = [evaluate.label(c) for c in configs]
    table = evaluate.table
    parts = ["# NightHawk in the simulated culvert: several seeds, visual odometry against ground truth"]
    parts.append("## Run\n\n" + table(["item", "value"], [
        ["commit", f"`{run['commit']}`"], ["seeds", ", ".join(str(s["run"]["seed"]) for s in seeds)],
        ["command", f"`{run['command']}`"], ["pipe", f"{run['pipe_length_m']} m, start at {run['start_m']} m"],
        ["frames", f"{run['width']}x{run['height']} at {run['fps']} fps, every frame recorded and evaluated "
                   f"(paused frames left out)"],
        ["detectors", ", ".join(evaluate.DETECTOR_LABELS[d] for d in detectors)],
        ["VO pairs", "consecutive evaluated frames (stride 1), five apart (stride 5), and walked pairs (each "
                     "frame with the first later one 0.9 walking frames away: stride 1 for a mission that never "
                     "pauses)"],
        ["recordings made by", "; ".join(f"{c}: {', '.join(f'`{x}`' for x in agg[c]['recorded_by'])}"
                                         for c in configs)],
    ]) + "\n\nEvery cell is the mean over seeds ± the half-width of its 95 % t interval. Simulator parameters: "
       "`docs/simulator.md` (frozen table) and each seed's `run.json`.")
    paper_row = lambda key, scale=1, digits=2: [  # noqa: E731
        "–" if evaluate.PAPER.get(c, {}).get(key) is None else f"{evaluate.PAPER[c][key] * scale:.{digits}f}"
        for c in configs]
    rows = [["l̄, the paper (its own tracker)"] + paper_row("mean_track_length")]
    for d in detectors:
        name = evaluate.DETECTOR_LABELS[d]
        per = lambda key, scale=1, digits=2: [show(agg[c]["detectors"][d][key], scale, digits)  # noqa: E731
                                               for c in configs]
        rows += [[f"surface l̄, {name}"] + per("mean_surface_track_length"),
                 [f"l̄ (all tracks), {name}"] + per("mean_track_length"),
                 [f"matches per frame, {name}"] + per("matches_per_frame", 1, 1),
                 [f"VO failure (%), stride 1, {name}"] + per("vo_failure_rate_stride_1", 100, 1),
                 [f"VO failure (%), stride 5, {name}"] + per("vo_failure_rate_stride_5", 100, 1),
                 [f"VO failure (%), walked pairs, {name}"] + per("vo_failure_rate_walked", 100, 1),
                 [f"VO median rotation error (°), stride 1, {name}"]
                 + per("vo_median_rotation_error_deg_stride_1", 1, 3),
                 [f"VO median translation error (°), stride 5, {name}"]
                 + per("vo_median_translation_error_deg_stride_5", 1, 1)]
    rows += [["mean Δt (ms), the paper"] + paper_row("mean_exposure_ms"),
             ["mean LED power (%), the paper"] + paper_row("mean_led_power", 100, 0)]
    rows += [[title] + [show(agg[c]["cost"][key], scale, digits) for c in configs]
             for key, title, scale, digits in COST_KEYS]
    parts.append("## Results beside the paper\n\n" + table(["measure"] + labels, rows)
                 + "\n\n![surface tracks](tracks.png)")
    for key, title, scale, digits in (("mean_surface_track_length", "Surface-track l̄ (frames)", 1, 2),
                                      ("vo_failure_rate_stride_1", "VO failure rate (%), stride 1", 100, 1),
                                      ("vo_failure_rate_stride_5", "VO failure rate (%), stride 5", 100, 1),
                                      ("vo_failure_rate_walked", "VO failure rate (%), walked pairs", 100, 1),
                                      ("vo_median_rotation_error_deg_stride_1",
                                       "VO median rotation error (°), stride 1", 1, 3)):
        seg_rows = [[evaluate.label(c), evaluate.DETECTOR_LABELS[d]]
                    + [show(agg[c]["detectors"][d][key + "_segments"][s], scale, digits)
                       for s in tracking.SEGMENTS] for c in configs for d in detectors]
        parts.append(f"### {title} by segment\n\n" + table(["configuration", "detector", *tracking.SEGMENTS],
                                                            seg_rows))
    if targets:
        parts.append("## Paired differences: the whole mission and each segment\n\n"
                     + paired_section(targets, detectors))
    first = os.path.relpath(os.path.join(directory, f"seed-{run['seed']}", "mission.png"), directory)
    per_seed = ", ".join(f"[seed {s['run']['seed']}](seed-{s['run']['seed']}/report.md)" for s in seeds)
    parts.append(f"## Along the pipe (seed {run['seed']})\n\nM, P and Δt of every configuration:\n\n"
                 f"![mission]({first})\n\n![visual odometry](vo.png)\n\nEach seed's own report, with its "
                 f"tables per segment and, for the first seed, the metric study: {per_seed}.")
    if sensitivity:
        head = ["gait scale", "configuration"] + [f"surface l̄, {evaluate.DETECTOR_LABELS[d]}" for d in detectors] \
            + [f"VO failure inside (%), {evaluate.DETECTOR_LABELS[d]}" for d in detectors]
        srows = []
        base = {c: seeds[0]["configs"][c] for c in configs}
        for name, result in [("gait-x1 (seed " + str(run["seed"]) + ")", {"configs": base})] \
                + sorted(sensitivity.items()):
            for c, r in result["configs"].items():
                srows.append([name, evaluate.label(c)]
                             + [evaluate.fmt(detector_value(r, d, "mean_surface_track_length")) for d in detectors]
                             + [evaluate.fmt(None if vo_value(r, d, "stride_1", "failure_rate", "inside") is None
                                             else 100 * vo_value(r, d, "stride_1", "failure_rate", "inside"), 1)
                                for d in detectors])
        parts.append("## Sensitivity to the gait's amplitude (one seed)\n\nThe gait has no public source "
                     "(docs/simulator.md): bob, sway, roll, pitch, yaw and jitter are scaled together.\n\n"
                     + table(head, srows))
    parts.append("## Findings\n\nComputed from the numbers above.\n\n" + "\n".join(f"- {f}" for f in findings))
    parts.append("## Definitions\n\n" + "\n".join(f"- **{k}**: {v}" for k, v in evaluate.DEFINITIONS.items()))
    with open(path, "w") as f:
        f.write("\n\n".join(parts) + "\n")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    directory = argv[0]
    try:
        seeds, sensitivity = load(directory)
    except evaluate.ExperimentError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    configs, detectors = seeds[0]["run"]["configs"], seeds[0]["options"]["detectors"]
    agg = aggregate(seeds)
    findings = ratio_findings(configs, detectors, agg, seeds)
    targets = paired_targets(configs, detectors, seeds)
    output = {"seeds": [s["run"]["seed"] for s in seeds], "aggregate": agg,
              "per_seed": {str(s["run"]["seed"]): s["configs"] for s in seeds},
              "sensitivity": {k: v["configs"] for k, v in sensitivity.items()},
              "runs": {str(s["run"]["seed"]): s["run"] for s in seeds}, "findings": findings,
              "paired": targets, "definitions": evaluate.DEFINITIONS, "paper": evaluate.PAPER}
    with open(os.path.join(directory, "results.json"), "w") as f:
        json.dump(output, f, indent=2, ensure_ascii=False, allow_nan=False)
        f.write("\n")
    plot_tracks(os.path.join(directory, "tracks.png"), configs, detectors, agg)
    plot_vo(os.path.join(directory, "vo.png"), configs, detectors, agg)
    write_report(os.path.join(directory, "report.md"), directory, seeds, sensitivity, agg, findings, targets)
    evaluate.progress(f"wrote {os.path.join(directory, 'report.md')} and results.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
