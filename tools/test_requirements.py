"""tools/requirements.txt resolves, wheels only, for Python 3.10 on aarch64 and x86_64: the Jetson's
JetPack 6 and Ubuntu 22.04 (pip's dry run with PyPI's metadata, nothing installed), and its ONNX
Runtime is one score/r2d2 can load (ort's API level 23: ≥ 1.23)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PLATFORMS = {
    "aarch64": ["manylinux2014_aarch64", "manylinux_2_17_aarch64", "manylinux_2_27_aarch64", "manylinux_2_28_aarch64",
                "manylinux_2_31_aarch64", "manylinux_2_35_aarch64"],
    "x86_64": ["manylinux2014_x86_64", "manylinux_2_17_x86_64", "manylinux_2_27_x86_64", "manylinux_2_28_x86_64",
               "manylinux_2_31_x86_64", "manylinux_2_35_x86_64"],
}


def pins_for(python: str, machine: str) -> list[str]:
    """The requirement lines whose markers hold on that interpreter (pip evaluates them for the one it runs on)."""
    env = {"python_version": python, "python_full_version": f"{python}.12", "platform_machine": machine,
           "sys_platform": "linux", "platform_system": "Linux", "os_name": "posix",
           "implementation_name": "cpython", "platform_python_implementation": "CPython"}
    pins = []
    for line in (ROOT / "tools" / "requirements.txt").read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            requirement = Requirement(line)
            if requirement.marker is None or requirement.marker.evaluate(env):
                pins.append(f"{requirement.name}{requirement.specifier}")
    return pins


@pytest.mark.parametrize("machine", sorted(PLATFORMS))
def test_python_3_10_resolves_with_wheels_only(machine, tmp_path):
    pins = pins_for("3.10", machine)
    assert len({Requirement(p).name.lower() for p in pins}) == len(pins), "one pin per package"
    requirements = tmp_path / "requirements.txt"
    requirements.write_text("\n".join(pins) + "\n")
    platforms = [arg for platform in PLATFORMS[machine] for arg in ("--platform", platform)]
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--disable-pip-version-check", "--quiet", "--dry-run",
         "--ignore-installed", "--target", str(tmp_path / "target"), "--only-binary=:all:", "--python-version", "3.10",
         "--implementation", "cp", *platforms, "--report", str(tmp_path / "report.json"), "-r", str(requirements)],
        capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    installed = {item["metadata"]["name"].lower(): item["metadata"]["version"]
                 for item in json.loads((tmp_path / "report.json").read_text())["install"]}
    assert Version(installed["onnxruntime"]) >= Version("1.23"), installed["onnxruntime"]
    assert Version(installed["numpy"]) >= Version("2"), "the tools use numpy 2's API"


def test_newer_pythons_keep_the_newest_pins():
    pins = pins_for("3.11", "x86_64")
    assert "onnxruntime==1.32.0" in pins and "numpy==2.4.6" in pins
