#!/usr/bin/env python3
"""scikit-optimize baseline for operators/optimize/benches/optimizer.rs.

Runs gp_minimize (EI, xi = 0.01, 5 initial points, the same budget) on the benchmark's
objectives, minimising their negated values, and prints the time per iteration (GP fit +
acquisition) and the evaluations needed to come within 1 % of the optimum in the Rust
benchmark's format. Writes skopt_results.json next to this script; the Rust benchmark reads it
and prints ratios. Installs scikit-optimize into the repository's .venv if it is missing.
"""

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
VENV = ROOT / ".venv"
RESULTS = HERE / "skopt_results.json"
FIXTURE = ROOT / "operators" / "optimize" / "fixtures" / "utility_landscape.json"

SEEDS = 20
BUDGET = 30
N_INITIAL = 5
TOLERANCE = 0.01
SIZES = [5, 10, 20, 40, 80]
TIMING_REPEATS = 5


def ensure_environment():
    """Re-executes under the repository's venv (creating it and installing scikit-optimize if
    needed), pinned to one core like the Rust benchmark."""
    single_core = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    in_venv = Path(sys.prefix).resolve() == VENV.resolve()
    if in_venv and all(os.environ.get(k) == v for k, v in single_core.items()):
        try:
            import skopt  # noqa: F401

            return
        except ImportError:
            subprocess.run([str(VENV / "bin" / "pip"), "install", "scikit-optimize"], check=True)
    if not (VENV / "bin" / "python").exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
    os.environ.update(single_core)
    python = str(VENV / "bin" / "python")
    os.execv(python, [python, str(Path(__file__).resolve()), *sys.argv[1:]])


def branin(x1, x2):
    import math

    b = 5.1 / (4.0 * math.pi**2)
    c = 5.0 / math.pi
    t = 1.0 / (8.0 * math.pi)
    return (x2 - b * x1 * x1 + c * x1 - 6.0) ** 2 + 10.0 * (1.0 - t) * math.cos(x1) + 10.0


def branin_objective():
    """Value to maximise on the unit box: -Branin on [-5, 10] x [0, 15], as in the Rust bench."""
    import numpy as np

    def value(u):
        return -branin(-5.0 + 15.0 * u[0], 15.0 * u[1])

    # Range on the same 601 x 601 grid as the Rust benchmark.
    g = np.linspace(0.0, 1.0, 601)
    u0, u1 = np.meshgrid(g, g, indexing="ij")
    pi = np.pi
    x1, x2 = -5.0 + 15.0 * u0, 15.0 * u1
    grid = -((x2 - 5.1 / (4 * pi**2) * x1**2 + 5 / pi * x1 - 6) ** 2
             + 10 * (1 - 1 / (8 * pi)) * np.cos(x1) + 10)
    return {
        "name": "branin",
        "dimensions": [(0.0, 1.0), (0.0, 1.0)],
        "value": value,
        "maximum": float(grid.max()),
        "minimum": float(grid.min()),
    }


def landscape_objective():
    """The simulator's image-utility grid, bilinearly interpolated, over LED power x exposure
    (log-uniform, as the Rust optimiser log-scales exposure)."""
    import numpy as np
    from skopt.space import Real

    if not FIXTURE.exists():
        print(f"note: {FIXTURE} not found; skipping the image-utility landscape")
        return None
    data = json.loads(FIXTURE.read_text())
    power = np.asarray(data["led_power"], dtype=float)
    exposure = np.asarray(data["exposure_us"], dtype=float)
    grid = np.asarray(data["value"], dtype=float)

    def locate(axis, x):
        cell = int(np.clip(np.searchsorted(axis, x, side="right") - 1, 0, len(axis) - 2))
        frac = float(np.clip((x - axis[cell]) / (axis[cell + 1] - axis[cell]), 0.0, 1.0))
        return cell, frac

    def value(point):
        i, s = locate(power, point[0])
        j, t = locate(exposure, point[1])
        return float((1 - s) * ((1 - t) * grid[i, j] + t * grid[i, j + 1])
                     + s * ((1 - t) * grid[i + 1, j] + t * grid[i + 1, j + 1]))

    return {
        "name": "utility landscape",
        "dimensions": [
            Real(float(power[0]), float(power[-1])),
            Real(float(exposure[0]), float(exposure[-1]), prior="log-uniform"),
        ],
        "value": value,
        "maximum": float(grid.max()),
        "minimum": float(grid.min()),
    }


def summarise(hits):
    """Median and IQR (numpy's linear quantiles, as in the Rust bench); misses count as
    BUDGET + 1."""
    import numpy as np

    values = np.asarray([h if h is not None else BUDGET + 1 for h in hits], dtype=float)
    return {
        "median": float(np.quantile(values, 0.5)),
        "q1": float(np.quantile(values, 0.25)),
        "q3": float(np.quantile(values, 0.75)),
        "reached": sum(h is not None for h in hits),
        "seeds": len(hits),
        "evaluations": hits,
    }


def evaluations_to_tolerance(objective, seed):
    from skopt import gp_minimize

    result = gp_minimize(
        lambda x: -objective["value"](x),
        objective["dimensions"],
        n_calls=BUDGET,
        n_initial_points=N_INITIAL,
        acq_func="EI",
        xi=0.01,
        random_state=seed,
        n_jobs=1,
    )
    band = TOLERANCE * (objective["maximum"] - objective["minimum"])
    for i, minimised in enumerate(result.func_vals):
        if objective["maximum"] - (-minimised) <= band:
            return i + 1
    return None


def make_optimizer(dimensions, seed):
    """An Optimizer set up exactly as gp_minimize sets up its own."""
    import numpy as np
    from skopt import Optimizer
    from skopt.space import Space
    from skopt.utils import cook_estimator

    rng = np.random.RandomState(seed)
    estimator = cook_estimator(
        "GP",
        space=Space(dimensions),
        random_state=rng.randint(0, np.iinfo(np.int32).max),
        noise="gaussian",
    )
    return Optimizer(
        dimensions,
        estimator,
        n_initial_points=N_INITIAL,
        initial_point_generator="random",
        acq_func="EI",
        acq_optimizer="lbfgs",
        random_state=rng,
        acq_func_kwargs={"xi": 0.01, "kappa": 1.96},
        acq_optimizer_kwargs={"n_points": 10000, "n_restarts_optimizer": 5, "n_jobs": 1},
    )


def iteration_times_ms(objective):
    """skopt fits the GP and maximises the acquisition inside tell(); time the tell of the n-th
    observation after n - 1 were told at once."""
    import numpy as np

    times = {}
    for n in SIZES:
        rng = np.random.RandomState(n)
        points = rng.uniform(size=(n, 2)).tolist()
        values = [-objective["value"](p) for p in points]
        samples = []
        for repeat in range(TIMING_REPEATS):
            optimizer = make_optimizer(objective["dimensions"], repeat)
            optimizer.tell(points[:-1], values[:-1])
            start = time.perf_counter()
            optimizer.tell(points[-1], values[-1])
            samples.append((time.perf_counter() - start) * 1e3)
        times[n] = (float(np.median(samples)), float(min(samples)))
    return times


def main():
    ensure_environment()
    import skopt

    branin_obj = branin_objective()
    print("\n## scikit-optimize: time per iteration (fit + acquisition), one core, Branin observations")
    print("| n | median ms | min ms |")
    print("|---|---|---|")
    times = iteration_times_ms(branin_obj)
    for n, (median, least) in times.items():
        print(f"| {n} | {median:.1f} | {least:.1f} |")

    objectives = [branin_obj]
    landscape = landscape_objective()
    if landscape is not None:
        objectives.append(landscape)
    print(f"\n## scikit-optimize: evaluations to within 1 % of the optimum ({SEEDS} seeds, budget {BUDGET}, misses count as {BUDGET + 1})")
    print("| objective | median | IQR | reached |")
    print("|---|---|---|---|")
    summaries = {}
    for objective in objectives:
        hits = [evaluations_to_tolerance(objective, seed) for seed in range(SEEDS)]
        s = summarise(hits)
        summaries[objective["name"]] = s
        print(f"| {objective['name']} | {s['median']:g} | {s['q1']:g}–{s['q3']:g} | {s['reached']}/{SEEDS} |")

    RESULTS.write_text(json.dumps({
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}",
        "skopt_version": skopt.__version__,
        "budget": BUDGET,
        "iteration_ms": {str(n): t[0] for n, t in times.items()},
        "iteration_min_ms": {str(n): t[1] for n, t in times.items()},
        "objectives": summaries,
    }, indent=1) + "\n")
    print(f"\nwrote {RESULTS}")


if __name__ == "__main__":
    main()
