//! Optimiser benchmark: prints tables, asserts nothing.
//!
//! 1. Time per iteration (model fit + acquisition maximisation) at n observations.
//! 2. Evaluations needed to come within 1 % (of the function's range) of the optimum, over 20
//!    seeds: Branin, the image-utility landscape in `fixtures/utility_landscape.json`, and the
//!    held-out landscapes in `fixtures/held-out/`. Then, at the episode's budget: how much of
//!    each landscape lies within 1 / 2 / 3 % against how close the runs get; the runs within
//!    1 % under a few optimiser settings; and the true gap of the setting a run ends on when
//!    every told score carries the live loop's frame-to-frame noise.
//! 3. Warm start on a shifted, rescaled Branin: evaluations to 1 % with and without the
//!    previous run's observations.
//! 4. Ratios against scikit-optimize when `tools/bench-optimizer/skopt_results.json` exists
//!    (written by `tools/bench-optimizer/skopt_compare.py`; `tools/bench-optimizer/run` does
//!    both).

use std::time::Instant;

use nighthawk_bayesopt::{
    Acquisition, Bounds, GridLandscape, Kernel, Observation, Optimizer, OptimizerConfig, Point,
    SearchSpace, WarmStart,
};

const SEEDS: u64 = 20;
/// Evaluation budget of the evaluations-to-1 % runs (the same in skopt_compare.py).
const BUDGET: usize = 30;
/// The default graph's evaluations per episode (dataflow.yaml's max_evaluations).
const EPISODE_BUDGET: usize = 15;
const TOLERANCE: f64 = 0.01;
const SIZES: [usize; 5] = [5, 10, 20, 40, 80];
const LANDSCAPE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/fixtures/utility_landscape.json"
);
/// Held-out landscapes, `seed{S}-at-{M}m.json` (M may be `minus3` and so on), recorded by
/// `nighthawk sim --landscape --config seedS.yaml --start-m M` (`fixtures/held-out/README.md`).
const HELD_OUT_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/held-out");
/// The held-out landscapes by the order they were used in, so the variants table keeps apart
/// the ones settings were compared on and the ones recorded afterwards to check the comparison.
const HELD_OUT_GROUPS: [(&str, u64, u64); 3] = [
    ("seed 2, looked at while comparing", 2, 2),
    ("seeds 3–6, recorded to check the comparison", 3, 6),
    ("seeds 7–9, recorded to check it again", 7, 9),
];
/// Gaps (fractions of each landscape's range) of the difficulty table.
const GAPS: [f64; 3] = [0.01, 0.02, 0.03];
/// Relative frame-to-frame noise of the score in the noisy table. 2.8 % is what the 66 m
/// missions' walking frames inside the pipe show at a fixed setting (the spread of consecutive
/// scores, divided by √2, in `results/culvert-3seeds/seed-*/nighthawk-motion/scores.csv`).
const SCORE_NOISE: [f64; 4] = [0.0, 0.01, 0.028, 0.05];
const SKOPT_RESULTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tools/bench-optimizer/skopt_results.json"
);

fn branin(x1: f64, x2: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let b = 5.1 / (4.0 * pi * pi);
    let c = 5.0 / pi;
    let t = 1.0 / (8.0 * pi);
    (x2 - b * x1 * x1 + c * x1 - 6.0).powi(2) + 10.0 * (1.0 - t) * x1.cos() + 10.0
}

type UnitBoxFunction = Box<dyn Fn(&[f64]) -> f64>;

/// An objective on the unit box of the model (the Python side optimises the same box).
struct Objective {
    name: String,
    space: SearchSpace,
    value: UnitBoxFunction,
    maximum: f64,
    minimum: f64,
}

impl Objective {
    fn at(&self, p: &Point) -> f64 {
        (self.value)(&self.space.to_unit(p))
    }

    fn within_tolerance(&self, value: f64) -> bool {
        self.gap(value) <= TOLERANCE
    }

    /// How far `value` is below the maximum, as a fraction of the range.
    fn gap(&self, value: f64) -> f64 {
        (self.maximum - value) / (self.maximum - self.minimum)
    }
}

fn camera_space() -> SearchSpace {
    match SearchSpace::new(Bounds::new(0.0, 1.0), Bounds::new(100.0, 16_000.0)) {
        Ok(space) => space,
        Err(e) => panic!("benchmark space: {e}"),
    }
}

/// −Branin on its domain [−5, 10] × [0, 15], mapped onto the unit box, optionally shifted by
/// `shift` (unit-box units) and rescaled, as a scene that moved between two runs.
fn branin_objective(name: &str, shift: [f64; 2], scale: f64, offset: f64) -> Objective {
    let value = move |u: &[f64]| {
        let x1 = -5.0 + 15.0 * (u[0] - shift[0]);
        let x2 = 15.0 * (u[1] - shift[1]);
        offset - scale * branin(x1, x2)
    };
    // Range by a dense grid: 1 % of it is ~3 units, far coarser than the grid's error.
    let (mut maximum, mut minimum) = (f64::NEG_INFINITY, f64::INFINITY);
    let steps = 600;
    for i in 0..=steps {
        for j in 0..=steps {
            let v = value(&[i as f64 / steps as f64, j as f64 / steps as f64]);
            maximum = maximum.max(v);
            minimum = minimum.min(v);
        }
    }
    Objective {
        name: name.to_string(),
        space: camera_space(),
        value: Box::new(value),
        maximum,
        minimum,
    }
}

/// A held-out landscape: its seed, position and objective.
struct HeldOut {
    seed: u64,
    position_m: f64,
    objective: Objective,
}

/// Seed and position from a held-out file name, `seed{S}-at-{M}m.json`.
fn parse_held_out_name(file: &str) -> Option<(u64, f64)> {
    let rest = file.strip_prefix("seed")?.strip_suffix("m.json")?;
    let (seed, position) = rest.split_once("-at-")?;
    let position_m = match position.strip_prefix("minus") {
        Some(magnitude) => -magnitude.parse::<f64>().ok()?,
        None => position.parse().ok()?,
    };
    Some((seed.parse().ok()?, position_m))
}

/// The held-out landscapes (other seeds, from outside the portal to the exit), which the
/// fixture's settings were not chosen on, by seed and position.
fn held_out_landscapes() -> Vec<HeldOut> {
    let entries = match std::fs::read_dir(HELD_OUT_DIR) {
        Ok(entries) => entries,
        Err(e) => {
            println!("note: {HELD_OUT_DIR} unreadable ({e}); no held-out landscapes");
            return Vec::new();
        }
    };
    let mut held_out: Vec<HeldOut> = entries
        .filter_map(|entry| {
            let file = entry.ok()?.file_name().into_string().ok()?;
            let (seed, position_m) = parse_held_out_name(&file)?;
            let path = format!("{HELD_OUT_DIR}/{file}");
            let objective = landscape_objective(&format!("seed {seed}, {position_m} m"), &path)?;
            Some(HeldOut {
                seed,
                position_m,
                objective,
            })
        })
        .collect();
    held_out.sort_by(|a, b| {
        a.seed
            .cmp(&b.seed)
            .then(a.position_m.total_cmp(&b.position_m))
    });
    held_out
}

fn landscape_objective(name: &str, path: &str) -> Option<Objective> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(_) => {
            println!(
                "note: {path} not found; skipping {name} (`nighthawk sim --landscape` records one)"
            );
            return None;
        }
    };
    let grid = match GridLandscape::from_json(&text) {
        Ok(grid) => grid,
        Err(e) => {
            println!("note: skipping {name}: {e}");
            return None;
        }
    };
    let space = match SearchSpace::new(grid.led_power_range(), grid.exposure_range()) {
        Ok(space) => space,
        Err(e) => {
            println!("note: skipping {name}: its grid is no search space: {e}");
            return None;
        }
    };
    let (_, maximum) = grid.maximum();
    let minimum = grid.minimum_value();
    let mapping = space.clone();
    Some(Objective {
        name: name.to_string(),
        space,
        value: Box::new(move |u: &[f64]| {
            let p = mapping.from_unit(u);
            grid.value(p.led_power, p.exposure_us)
        }),
        maximum,
        minimum,
    })
}

fn config(objective: &Objective, seed: u64, budget: usize) -> OptimizerConfig {
    let mut config = OptimizerConfig::new(objective.space.clone());
    config.max_evaluations = budget;
    config.early_stop = None;
    config.seed = seed;
    config
}

/// Runs to the budget; returns the 1-based evaluation that first came within tolerance (or
/// `None`) and the observations.
fn run(objective: &Objective, config: OptimizerConfig) -> (Option<usize>, Vec<Observation>) {
    let mut first_hit = None;
    let optimizer = drive(config, |point, evaluation| {
        let value = objective.at(point);
        if first_hit.is_none() && objective.within_tolerance(value) {
            first_hit = Some(evaluation);
        }
        value
    });
    (first_hit, optimizer.observations().to_vec())
}

/// Asks and tells until the optimiser stops; `score(point, n)` gives the value told for the
/// n-th (1-based) evaluation. Returns the finished optimiser.
fn drive(config: OptimizerConfig, mut score: impl FnMut(&Point, usize) -> f64) -> Optimizer {
    let mut optimizer = match Optimizer::new(config) {
        Ok(o) => o,
        Err(e) => panic!("benchmark configuration: {e}"),
    };
    while optimizer.should_stop().is_none() {
        let point = match optimizer.ask() {
            Ok(p) => p,
            Err(e) => panic!("ask failed: {e}"),
        };
        let value = score(&point, optimizer.observations().len() + 1);
        if let Err(e) = optimizer.tell(point, value) {
            panic!("tell failed: {e}");
        }
    }
    optimizer
}

/// Linear-interpolation quantile (numpy's default), so the tables agree with the Python side.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

struct Summary {
    median: f64,
    q1: f64,
    q3: f64,
    reached: usize,
}

/// Runs that never came within tolerance count as budget + 1.
fn summarise(hits: &[Option<usize>], budget: usize) -> Summary {
    let mut values: Vec<f64> = hits
        .iter()
        .map(|h| h.unwrap_or(budget + 1) as f64)
        .collect();
    values.sort_by(f64::total_cmp);
    Summary {
        median: quantile(&values, 0.5),
        q1: quantile(&values, 0.25),
        q3: quantile(&values, 0.75),
        reached: hits.iter().filter(|h| h.is_some()).count(),
    }
}

fn iteration_times_ms() -> Vec<(usize, f64, f64)> {
    let objective = branin_objective("branin", [0.0, 0.0], 1.0, 0.0);
    let repeats = 15;
    SIZES
        .iter()
        .map(|&n| {
            let mut config = config(&objective, 1, n + 1);
            config.n_initial = n - 1;
            let mut optimizer = match Optimizer::new(config) {
                Ok(o) => o,
                Err(e) => panic!("{e}"),
            };
            // n − 1 design points, one model-driven point (so the timed fit starts from the
            // previous fit, as it does in a run), then time the n-th observation's ask.
            for _ in 0..n {
                let point = match optimizer.ask() {
                    Ok(p) => p,
                    Err(e) => panic!("{e}"),
                };
                if let Err(e) = optimizer.tell(point, objective.at(&point)) {
                    panic!("{e}");
                }
            }
            let mut times: Vec<f64> = (0..repeats)
                .map(|_| {
                    let mut copy = optimizer.clone();
                    let start = Instant::now();
                    if let Err(e) = copy.ask() {
                        panic!("{e}");
                    }
                    start.elapsed().as_secs_f64() * 1e3
                })
                .collect();
            times.sort_by(f64::total_cmp);
            (n, quantile(&times, 0.5), times[0])
        })
        .collect()
}

fn read_skopt() -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(SKOPT_RESULTS).ok()?;
    match serde_json::from_str(&text) {
        Ok(v) => Some(v),
        Err(e) => {
            println!("note: {SKOPT_RESULTS} is not valid JSON ({e}); no ratios");
            None
        }
    }
}

fn main() {
    let skopt = read_skopt();

    println!("\n## Time per iteration (fit + acquisition), one core, Branin observations");
    println!("| n | median ms | min ms | skopt median ms | skopt / ours |");
    println!("|---|---|---|---|---|");
    for (n, median, min) in iteration_times_ms() {
        let theirs = skopt
            .as_ref()
            .and_then(|s| s["iteration_ms"][n.to_string()].as_f64());
        match theirs {
            Some(t) => println!(
                "| {n} | {median:.3} | {min:.3} | {t:.1} | {:.0}× |",
                t / median
            ),
            None => println!("| {n} | {median:.3} | {min:.3} | – | – |"),
        }
    }

    let fixture = landscape_objective("utility landscape (fixture, 8 m)", LANDSCAPE);
    let held_out = held_out_landscapes();
    let branin = branin_objective("branin", [0.0, 0.0], 1.0, 0.0);
    let landscapes: Vec<&Objective> = fixture
        .iter()
        .chain(held_out.iter().map(|h| &h.objective))
        .collect();
    let objectives: Vec<&Objective> = std::iter::once(&branin)
        .chain(landscapes.iter().copied())
        .collect();
    println!("\n## Evaluations to within 1 % of the optimum ({SEEDS} seeds, budget {BUDGET}, misses count as {})", BUDGET + 1);
    println!("| objective | median | IQR | reached | within {EPISODE_BUDGET} | skopt median | skopt IQR | skopt reached |");
    println!("|---|---|---|---|---|---|---|---|");
    for objective in objectives {
        let hits: Vec<Option<usize>> = (0..SEEDS)
            .map(|seed| run(objective, config(objective, seed, BUDGET)).0)
            .collect();
        let s = summarise(&hits, BUDGET);
        let theirs = skopt
            .as_ref()
            .map(|v| &v["objectives"][objective.name.as_str()]);
        let other = match theirs {
            Some(t) if t.is_object() => format!(
                "{} | {}–{} | {}/{}",
                t["median"], t["q1"], t["q3"], t["reached"], t["seeds"]
            ),
            _ => "– | – | –".to_string(),
        };
        let within_episode = hits
            .iter()
            .filter(|h| h.is_some_and(|h| h <= EPISODE_BUDGET))
            .count();
        println!(
            "| {} | {} | {}–{} | {}/{SEEDS} | {within_episode}/{SEEDS} | {other} |",
            objective.name, s.median, s.q1, s.q3, s.reached
        );
    }

    difficulty_table(&landscapes);
    variants_table(fixture.as_ref(), &held_out);
    noisy_table(&landscapes);
    warm_start_table();
}

/// An optimiser setting the tables compare: its label, how it changes the default config, and
/// whether the noisy table runs it too (the default and the two closest rivals).
type Variant = (&'static str, fn(&mut OptimizerConfig), bool);

const VARIANTS: [Variant; 8] = [
    (
        "default (5 initial, Matérn 5/2, EI ξ 0.01, 2 fit starts)",
        |_| {},
        true,
    ),
    ("4 initial", |c| c.n_initial = 4, true),
    ("Matérn 3/2", |c| c.kernel = Kernel::Matern32, false),
    (
        "EI ξ 0",
        |c| c.acquisition = Acquisition::ExpectedImprovement { xi: 0.0 },
        false,
    ),
    (
        "EI ξ 0.1",
        |c| c.acquisition = Acquisition::ExpectedImprovement { xi: 0.1 },
        false,
    ),
    ("5 fit starts", |c| c.hyperparameter_restarts = 5, false),
    (
        "PI ξ 0.01",
        |c| c.acquisition = Acquisition::ProbabilityOfImprovement { xi: 0.01 },
        true,
    ),
    (
        "exposure axis linear, not log",
        |c| c.space = c.space.clone().with_log_exposure(false),
        false,
    ),
];

/// Each landscape under a few settings of the optimiser, at the episode's budget: does any
/// knob bring more seeds within 1 %, on the held-out landscapes as well as the fixture?
fn variants_table(fixture: Option<&Objective>, held_out: &[HeldOut]) {
    let mut groups: Vec<(&str, Vec<&Objective>)> = Vec::new();
    if let Some(fixture) = fixture {
        groups.push(("fixture (8 m)", vec![fixture]));
    }
    for (name, first_seed, last_seed) in HELD_OUT_GROUPS {
        let group: Vec<&Objective> = held_out
            .iter()
            .filter(|h| (first_seed..=last_seed).contains(&h.seed))
            .map(|h| &h.objective)
            .collect();
        if !group.is_empty() {
            groups.push((name, group));
        }
    }
    let landscapes: usize = groups.iter().map(|(_, group)| group.len()).sum();
    if landscapes == 0 {
        return;
    }
    println!("\n## Seeds within 1 % by evaluation {EPISODE_BUDGET}, per optimiser setting ({SEEDS} seeds per landscape)");
    let header: Vec<String> = groups
        .iter()
        .map(|(name, group)| match group.len() {
            1 => name.to_string(),
            n => format!("{name} ({n} landscapes)"),
        })
        .collect();
    println!("| setting | {} | all |", header.join(" | "));
    println!("|---|{}---|", "---|".repeat(groups.len()));
    for (label, apply, _) in VARIANTS {
        let mut cells = Vec::new();
        let mut total = 0;
        for (_, group) in &groups {
            let reached: usize = group
                .iter()
                .map(|objective| {
                    (0..SEEDS)
                        .filter(|&seed| {
                            let mut c = config(objective, seed, EPISODE_BUDGET);
                            apply(&mut c);
                            run(objective, c).0.is_some()
                        })
                        .count()
                })
                .sum();
            total += reached;
            cells.push(format!("{reached}/{}", SEEDS as usize * group.len()));
        }
        println!(
            "| {label} | {} | {total}/{} |",
            cells.join(" | "),
            SEEDS as usize * landscapes
        );
    }
}

/// A small xorshift generator for the score noise: the benchmark's own stream, so the optimiser's
/// seeds stay as they are in the other tables.
struct Noise(u64);

impl Noise {
    fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03)
    }

    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// A standard normal draw (Box–Muller).
    fn normal(&mut self) -> f64 {
        let radius = (-2.0 * self.uniform().ln()).sqrt();
        radius * (2.0 * std::f64::consts::PI * self.uniform()).cos()
    }
}

/// The true gaps (fractions of the range) of the setting the episode applies (the best
/// observation) and of the model's predicted best, after a run whose every told score carries
/// relative noise `noise`.
fn run_noisy(objective: &Objective, config: OptimizerConfig, noise: f64) -> (f64, f64) {
    let mut draws = Noise::new(config.seed);
    let optimizer = drive(config, |point, _| {
        objective.at(point) * (1.0 + noise * draws.normal())
    });
    let result = match optimizer.result() {
        Ok(r) => r,
        Err(e) => panic!("result failed: {e}"),
    };
    (
        objective.gap(objective.at(&result.best.point)),
        objective.gap(objective.at(&result.predicted_best.point)),
    )
}

/// The live loop scores each setting once, on a noisy frame: how good is the setting an
/// episode ends on, judged by the noise-free landscape, as the noise grows? Also whether the
/// model's predicted best would be a better choice than the best observation, and whether the
/// settings that win without noise still win with it.
fn noisy_table(landscapes: &[&Objective]) {
    if landscapes.is_empty() {
        return;
    }
    let runs = SEEDS as usize * landscapes.len();
    println!("\n## True gap of the chosen setting after {EPISODE_BUDGET} noisy evaluations ({} landscapes × {SEEDS} seeds; mean gap, and runs within 1 % / 3 %)", landscapes.len());
    println!("| score noise | setting | best observation (applied) | within 1 / 3 % | predicted best | within 1 / 3 % |");
    println!("|---|---|---|---|---|---|");
    for noise in SCORE_NOISE {
        for (label, apply, _) in VARIANTS.iter().filter(|v| v.2) {
            let mut gaps = Vec::with_capacity(runs);
            for objective in landscapes {
                for seed in 0..SEEDS {
                    let mut c = config(objective, seed, EPISODE_BUDGET);
                    apply(&mut c);
                    gaps.push(run_noisy(objective, c, noise));
                }
            }
            let summary = |pick: fn(&(f64, f64)) -> f64| {
                let mean = gaps.iter().map(pick).sum::<f64>() / runs as f64;
                let within = |limit: f64| gaps.iter().filter(|g| pick(g) <= limit).count();
                (
                    format!("{:.2} %", 100.0 * mean),
                    format!("{} / {} of {runs}", within(0.01), within(0.03)),
                )
            };
            let (best_mean, best_within) = summary(|g| g.0);
            let (predicted_mean, predicted_within) = summary(|g| g.1);
            println!(
                "| {:.1} % | {label} | {best_mean} | {best_within} | {predicted_mean} | {predicted_within} |",
                100.0 * noise
            );
        }
    }
}

/// Why some landscapes are hard at 1 %: the share of the box within 1, 2 and 3 % of the
/// range (bilinear values on a 201 × 201 grid of the unit box), against how many default runs
/// get that close by the episode's budget, and the median gap they leave.
fn difficulty_table(landscapes: &[&Objective]) {
    if landscapes.is_empty() {
        return;
    }
    let steps = 200;
    println!("\n## How much of each landscape is near its optimum, and how close the default gets by evaluation {EPISODE_BUDGET} ({SEEDS} seeds)");
    println!("| landscape | box within 1 / 2 / 3 % | seeds within 1 / 2 / 3 % | median gap left | worst gap |");
    println!("|---|---|---|---|---|");
    for objective in landscapes {
        let mut near = [0usize; GAPS.len()];
        for i in 0..=steps {
            for j in 0..=steps {
                let u = [i as f64 / steps as f64, j as f64 / steps as f64];
                let gap = objective.gap((objective.value)(&u));
                for (count, limit) in near.iter_mut().zip(GAPS) {
                    *count += usize::from(gap <= limit);
                }
            }
        }
        let cells = (steps + 1) * (steps + 1);
        let mut gaps: Vec<f64> = (0..SEEDS)
            .map(|seed| {
                let observations = run(objective, config(objective, seed, EPISODE_BUDGET)).1;
                observations
                    .iter()
                    .map(|o| objective.gap(o.value))
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        gaps.sort_by(f64::total_cmp);
        let share: Vec<String> = near
            .iter()
            .map(|&n| format!("{:.1} %", 100.0 * n as f64 / cells as f64))
            .collect();
        let reached: Vec<String> = GAPS
            .iter()
            .map(|&limit| gaps.iter().filter(|&&g| g <= limit).count().to_string())
            .collect();
        println!(
            "| {} | {} | {} | {:.2} % | {:.2} % |",
            objective.name,
            share.join(" / "),
            reached.join(" / "),
            100.0 * quantile(&gaps, 0.5),
            100.0 * gaps[gaps.len() - 1],
        );
    }
}

/// Does seeding with the previous scene's observations save evaluations after the scene moved?
/// The fair baseline is a cold start from the previous best setting, where the camera is.
/// Two moves: a small one (the landscape shifts by 10 % and 8 % of the axes and gets 10 %
/// brighter) and a large one (25 % and 20 %, 20 % darker).
fn warm_start_table() {
    let before = branin_objective("branin", [0.0, 0.0], 1.0, 0.0);
    let previous: Vec<Vec<Observation>> = (0..SEEDS)
        .map(|seed| run(&before, config(&before, 1000 + seed, 20)).1)
        .collect();
    println!("\n## Warm start on a shifted Branin ({SEEDS} seeds, budget {BUDGET}; previous run: 20 evaluations on Branin)");
    println!("| scene move | start | extra noise var | initial points | median | IQR | reached |");
    println!("|---|---|---|---|---|---|---|");
    for (label, after) in [
        (
            "small",
            branin_objective("shifted branin", [0.1, 0.08], 1.1, 5.0),
        ),
        (
            "large",
            branin_objective("shifted branin", [0.25, 0.2], 0.8, -5.0),
        ),
    ] {
        let print = |start: &str, noise: &str, n_initial: usize, hits: &[Option<usize>]| {
            let s = summarise(hits, BUDGET);
            println!(
                "| {label} | {start} | {noise} | {n_initial} | {} | {}–{} | {}/{SEEDS} |",
                s.median, s.q1, s.q3, s.reached
            );
        };
        let cold: Vec<Option<usize>> = (0..SEEDS)
            .map(|seed| run(&after, config(&after, seed, BUDGET)).0)
            .collect();
        print("cold", "–", 5, &cold);
        let from_previous_best: Vec<Option<usize>> = (0..SEEDS)
            .map(|seed| {
                let mut c = config(&after, seed, BUDGET);
                c.current_setting = best_point(&previous[seed as usize]);
                run(&after, c).0
            })
            .collect();
        print("cold from previous best", "–", 5, &from_previous_best);
        for (noise, n_initial) in [(0.01, 1), (0.1, 1), (0.3, 1), (1.0, 1), (0.1, 3)] {
            let warm: Vec<Option<usize>> = (0..SEEDS)
                .map(|seed| {
                    let mut c = config(&after, seed, BUDGET);
                    let mut warm = WarmStart::new(previous[seed as usize].clone());
                    warm.extra_noise_variance = noise;
                    warm.n_initial = n_initial;
                    c.warm_start = Some(warm);
                    run(&after, c).0
                })
                .collect();
            print("warm", &noise.to_string(), n_initial, &warm);
        }
    }
}

fn best_point(observations: &[Observation]) -> Option<Point> {
    observations
        .iter()
        .max_by(|a, b| a.objective.total_cmp(&b.objective))
        .map(|o| o.point)
}
