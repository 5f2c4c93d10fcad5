"""One configuration in two experiment folders, paired per seed: a candidate against the version it would
replace, on the seeds both folders have (the same seed is the same pipe, gait and noise).

    python tools/experiment/compare.py NEW OLD [--config nighthawk-single-shot] [--old-config C] [--names new,old] [--out FILE]

NEW and OLD are folders that aggregate.py reads (seed-*/results.json). Writes FILE.md and FILE.json (default
NEW/against-OLDNAME): the paired differences NEW − OLD of walked-pair VO failure and surface l̄ for every
detector, whole mission and per segment, and of the mission's costs, each with its 95 % t interval and
better or worse where the interval excludes 0.

--old-config pairs NEW's configuration with another one of OLD's: a candidate recorded alone against a
baseline already evaluated in OLD. That is only a pairing when the baseline's missions replay exactly (AE &
P=1's do: its frames depend on the seed and its own metering, not on the scores), so the report names both.
"""

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import aggregate  # noqa: E402
import evaluate  # noqa: E402

# The costs compared, and whether higher is better (None: neither way is); shown as aggregate.COST_KEYS shows them.
DIRECTIONS = {"led_energy_wh": False, "brightness_jumps": False, "mean_exposure_ms": None, "paused_s": False,
              **{f"grey_p{p}_{seg}": None for seg in ("outside", "exit") for p in (10, 90)},
              **{f"mean_score_{seg}": True for seg in ("outside", "exit")}}
SHOWN = {key: (title, scale, digits) for key, title, scale, digits in aggregate.COST_KEYS}
COSTS = tuple((key, *SHOWN[key], higher_is_better) for key, higher_is_better in DIRECTIONS.items())


def paired_seeds(new_seeds, old_seeds, config, old_config, names):
    """Seeds present in both, as aggregate.paired reads them: {"configs": {new name: …, old name: …}}."""
    old_by_seed = {s["run"]["seed"]: s for s in old_seeds}
    out = []
    for s in new_seeds:
        old = old_by_seed.get(s["run"]["seed"])
        if old is not None and config in s["configs"] and old_config in old["configs"]:
            out.append({"seed": s["run"]["seed"], "configs": {names[0]: s["configs"][config],
                                                               names[1]: old["configs"][old_config]}})
    return out


def compare(new_dir, old_dir, config, names, old_config=None):
    old_config = old_config or config
    new_seeds, _ = aggregate.load(new_dir)
    old_seeds, _ = aggregate.load(old_dir)
    seeds = paired_seeds(new_seeds, old_seeds, config, old_config, names)
    if not seeds:
        raise evaluate.ExperimentError(f"{new_dir} ({config}) and {old_dir} ({old_config}) share no seed "
                                       "evaluated in both")
    detectors = [d for d in new_seeds[0]["options"]["detectors"] if d in old_seeds[0]["options"]["detectors"]]
    cells = aggregate.paired_cells(seeds, names[0], names[1], detectors)
    costs = {}
    for key, _, _, _, higher_is_better in COSTS:
        difference = aggregate.paired(seeds, names[0], names[1], lambda r: r.get(key))
        costs[key] = aggregate.judged(difference, higher_is_better)
    return {"config": config, "old_config": old_config, "new": new_dir, "old": old_dir, "names": list(names),
            "seeds": [s["seed"] for s in seeds], "paired": cells, "costs": costs}, detectors


def report(result, detectors):
    new, old = result["names"]
    rows = []
    for key, title, scale, digits, _ in COSTS:
        cell = result["costs"][key]
        mark = {"better": " **better**", "worse": " **worse**"}.get(cell["verdict"], "")
        rows.append([title, aggregate.show(cell, scale, digits) + mark])
    section = aggregate.paired_section({f"{new} vs {old}": result["paired"]}, detectors)
    config, old_config = result["config"], result["old_config"]
    title = config if config == old_config else f"{config} against {old_config}"
    flag = "" if config == old_config else f" --old-config {old_config}"
    return (f"# {title}: {new} − {old}, paired per seed\n\n"
            f"{new}: `{result['new']}` ({config}); {old}: `{result['old']}` ({old_config}); "
            f"seeds {', '.join(map(str, result['seeds']))}. "
            f"Regenerate: `python tools/experiment/compare.py {result['new']} {result['old']} "
            f"--config {config}{flag} --names {new},{old}`.\n\n"
            "## Costs\n\n" + evaluate.table(["measure", f"{new} − {old}"], rows) + "\n\n" + section + "\n")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("new")
    p.add_argument("old")
    p.add_argument("--config", default="nighthawk-single-shot")
    p.add_argument("--old-config", default=None,
                   help="OLD's configuration to pair with (default: --config); for a baseline that replays exactly")
    p.add_argument("--names", default="new,old", help="what to call NEW and OLD in the report (default new,old)")
    p.add_argument("--out", default=None, help="FILE: writes FILE.md and FILE.json (default NEW/against-OLDNAME)")
    args = p.parse_args(argv)
    names = args.names.split(",")
    if len(names) != 2 or names[0] == names[1] or not all(names):
        p.error(f"--names {args.names!r}: two different names, comma-separated (e.g. v4,v3)")
    try:
        result, detectors = compare(args.new, args.old, args.config, names, args.old_config)
    except evaluate.ExperimentError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = args.out or os.path.join(args.new, f"against-{names[1]}")
    with open(out + ".json", "w") as f:
        json.dump(result, f, indent=2, ensure_ascii=False, allow_nan=False)
        f.write("\n")
    with open(out + ".md", "w") as f:
        f.write(report(result, detectors))
    evaluate.progress(f"wrote {out}.md and {out}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
