"""Which single-shot decisions made the frames of a stretch of the mission: the frame trace of a mission
beside its graph log at debug level for the optimiser, each frame credited to the decision whose target
the fast loop then held.

    RUST_LOG=info,nighthawk_optimize=debug nighthawk run GRAPH 2> graph.log   # the trace: camera's `trace`
    python tools/experiment/decisions.py trace.csv graph.log [--from-m -5 --to-m 0] [--bright 150]

A decision is applied for its posterior *gain* (above its threshold), as a *tie* nearer the tie grey, or as
the *first* target; a frame is credited to the last applied decision before it. Prints, per kind, the frames,
their median grey, the targets' median grey and the share brighter than --bright, then the applied decisions
of the stretch with their gain as a share of the threshold.
"""

import argparse
import csv
import re
import statistics

DECISION = re.compile(r"\bdecision decision=(\d+) (.*)")
FIELD = re.compile(r"(\w+)=(\S+)")
COLOUR = re.compile(r"\x1b\[[0-9;]*m")


def read_decisions(lines):
    """The decision debug lines, by the frame they were made on."""
    decisions = {}
    for line in lines:
        match = DECISION.search(COLOUR.sub("", line))
        if not match:
            continue
        fields = dict(FIELD.findall(match.group(2)))
        try:
            decisions[int(fields["frame"])] = {
                "gain": float(fields["gain"]), "threshold": float(fields["threshold"]),
                "nearer": fields["nearer"] == "true", "apply": fields["apply"] == "true",
                "mean_grey": float(fields["mean_grey"]),
            }
        except KeyError as missing:
            raise SystemExit(f"a decision line without {missing}: log the optimiser at debug level "
                             f"with a binary from 7e68b95 or later ({line.strip()[:120]})")
    return decisions


def kind_of(decision):
    if decision["gain"] > decision["threshold"]:
        return "gain"
    return "tie" if decision["nearer"] else "first"


def credit(rows, decisions):
    """Each trace row with the kind and target grey of the decision whose target it was under."""
    kind, target = None, None
    for row in rows:
        decision = decisions.get(int(row["seq"]))
        if decision and decision["apply"]:
            kind, target = kind_of(decision), decision["mean_grey"]
        yield row, kind, target


def summarise(rows, decisions, from_m, to_m, bright):
    stretch = [(float(r["mean_intensity"]), k, t) for r, k, t in credit(rows, decisions)
               if from_m <= float(r["position_m"]) < to_m]
    table = {}
    for kind in ("gain", "tie", "first", None):
        frames = [(g, t) for g, k, t in stretch if k == kind]
        if frames:
            targets = [t for _, t in frames if t is not None]
            table[kind or "none"] = {
                "frames": len(frames),
                "grey_median": statistics.median(g for g, _ in frames),
                "target_grey_median": statistics.median(targets) if targets else None,
                "bright_share": sum(g > bright for g, _ in frames) / len(frames),
            }
    return len(stretch), table


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("trace")
    p.add_argument("log")
    p.add_argument("--from-m", type=float, default=float("-inf"))
    p.add_argument("--to-m", type=float, default=0.0, help="default: outside, up to the portal")
    p.add_argument("--bright", type=float, default=150.0, help="grey above which a frame counts as bright")
    args = p.parse_args(argv)
    with open(args.trace) as f:
        rows = list(csv.DictReader(f))
    with open(args.log, errors="replace") as f:
        decisions = read_decisions(f)
    if not decisions:
        raise SystemExit(f"no decision lines in {args.log}: run with RUST_LOG=info,nighthawk_optimize=debug")
    n, table = summarise(rows, decisions, args.from_m, args.to_m, args.bright)
    print(f"{n} frames from {args.from_m} m to {args.to_m} m, each credited to the decision whose target it held")
    print("| applied for | frames | grey, median | target grey, median | share > %g |" % args.bright)
    print("|---|---|---|---|---|")
    for kind, t in table.items():
        target = "–" if t["target_grey_median"] is None else f"{t['target_grey_median']:.1f}"
        print(f"| {kind} | {t['frames']} | {t['grey_median']:.1f} | {target} | {t['bright_share']:.0%} |")
    positions = {int(r["seq"]): float(r["position_m"]) for r in rows}
    applied = [(frame, d) for frame, d in sorted(decisions.items())
               if d["apply"] and args.from_m <= positions.get(frame, float("nan")) < args.to_m]
    gains = [d["gain"] / d["threshold"] for _, d in applied if kind_of(d) == "gain" and d["threshold"] > 0]
    print(f"\napplied decisions: {len(applied)}, for their gain {len(gains)}"
          + (f" (gain / threshold median {statistics.median(gains):.2f}, range {min(gains):.2f}–{max(gains):.2f})"
             if gains else ""))


if __name__ == "__main__":
    main()
