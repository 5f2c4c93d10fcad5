"""decisions.py against a hand-made trace and log: which decision each frame is credited to."""

import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import decisions  # noqa: E402

LOG = [
    "\x1b[2m2026-12-22T00:00:00Z\x1b[0m DEBUG node{id=optimize}: decision decision=1 frame=0 evaluations=12 ms=600 "
    "gain=0.0 threshold=0.0 nearer=false apply=true mean_grey=120.0 led_power=1.0 exposure_us=1400",
    "DEBUG decision decision=2 frame=2 evaluations=12 ms=600 gain=300.0 threshold=200.0 nearer=false apply=true "
    "mean_grey=180.0 led_power=0.0 exposure_us=2500",
    "DEBUG decision decision=3 frame=4 evaluations=12 ms=600 gain=10.0 threshold=200.0 nearer=false apply=false "
    "mean_grey=125.0 led_power=0.0 exposure_us=1500",
    "DEBUG decision decision=4 frame=6 evaluations=12 ms=600 gain=50.0 threshold=200.0 nearer=true apply=true "
    "mean_grey=128.0 led_power=0.0 exposure_us=1600",
    "INFO something else frame=7",
]
GREYS = [121, 122, 150, 175, 181, 179, 160, 130]


def rows(position_m=-1.0):
    return [{"seq": str(i), "position_m": str(position_m + 0.1 * i), "mean_intensity": str(g)}
            for i, g in enumerate(GREYS)]


def test_frames_are_credited_to_the_last_applied_decision():
    found = decisions.read_decisions(LOG)
    assert sorted(found) == [0, 2, 4, 6]
    credited = [(k, t) for _, k, t in decisions.credit(rows(), found)]
    # Frame 4's decision was not applied: its frames stay with frame 2's gain decision.
    assert credited == [("first", 120.0)] * 2 + [("gain", 180.0)] * 4 + [("tie", 128.0)] * 2


def test_the_summary_counts_bright_frames_by_kind_within_the_stretch():
    found = decisions.read_decisions(LOG)
    n, table = decisions.summarise(rows(), found, -1.0, -0.35, 170.0)
    assert n == 7  # positions -1.0 … -0.4
    assert table["gain"]["frames"] == 4 and table["gain"]["bright_share"] == pytest.approx(0.75)
    assert table["tie"]["frames"] == 1 and table["first"]["frames"] == 2


def test_a_log_without_the_decisions_fields_names_the_fix():
    with pytest.raises(SystemExit, match="debug level"):
        decisions.read_decisions(["DEBUG decision decision=1 frame=0 gain=1 threshold=0 nearer=false apply=true"])
