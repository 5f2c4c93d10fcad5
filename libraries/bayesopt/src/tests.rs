//! Behaviour of the whole optimiser: it stays in the space, is reproducible, finds known
//! optima and stops for the documented reasons.

use crate::rng::SplitMix64;
use crate::*;

const BRANIN_MIN: f64 = 0.397_887_357_729_738_2;
/// Branin at (−5, 0), its maximum over the usual domain.
const BRANIN_MAX: f64 = 308.129_096_012_541_2;

fn branin(x1: f64, x2: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let b = 5.1 / (4.0 * pi * pi);
    let c = 5.0 / pi;
    let t = 1.0 / (8.0 * pi);
    (x2 - b * x1 * x1 + c * x1 - 6.0).powi(2) + 10.0 * (1.0 - t) * x1.cos() + 10.0
}

/// −Branin with its domain [−5, 10] × [0, 15] mapped onto the model's unit box of `space`.
fn negated_branin(space: &SearchSpace, p: &Point) -> f64 {
    let u = space.to_unit(p);
    -branin(-5.0 + 15.0 * u[0], 15.0 * u[1])
}

fn camera_space() -> SearchSpace {
    SearchSpace::new(Bounds::new(0.0, 1.0), Bounds::new(100.0, 16_000.0)).unwrap()
}

fn run(
    config: OptimizerConfig,
    mut objective: impl FnMut(&Point) -> f64,
) -> (Vec<Point>, Optimizer) {
    let mut optimizer = Optimizer::new(config).unwrap();
    let mut asked = Vec::new();
    while optimizer.should_stop().is_none() {
        let p = optimizer.ask().unwrap();
        asked.push(p);
        optimizer.tell(p, objective(&p)).unwrap();
    }
    (asked, optimizer)
}

/// Evaluations until −Branin comes within 1 % of its range of the optimum, or `None` within
/// `budget`.
fn branin_evaluations_to_one_percent(seed: u64, budget: usize) -> Option<usize> {
    let tolerance = 0.01 * (BRANIN_MAX - BRANIN_MIN);
    let space = camera_space();
    let mut config = OptimizerConfig::new(space.clone());
    config.max_evaluations = budget;
    config.early_stop = None;
    config.seed = seed;
    let mut optimizer = Optimizer::new(config).unwrap();
    for evaluation in 1..=budget {
        let p = optimizer.ask().unwrap();
        let value = negated_branin(&space, &p);
        if -value - BRANIN_MIN <= tolerance {
            return Some(evaluation);
        }
        optimizer.tell(p, value).unwrap();
    }
    None
}

#[test]
fn finds_the_branin_optimum_on_most_seeds() {
    // Two threads: the GP fits dominate this suite's run time in debug builds.
    let results: Vec<Option<usize>> = std::thread::scope(|scope| {
        let handles: Vec<_> = [0u64, 1]
            .into_iter()
            .map(|half| {
                scope.spawn(move || {
                    (0..5)
                        .map(|i| branin_evaluations_to_one_percent(2 * i + half, 30))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    let found = results.iter().filter(|r| r.is_some()).count();
    assert!(found >= 8, "found on {found}/10 seeds: {results:?}");
    // Random search also gets there on about half the seeds within 30; the model must be
    // much faster than that.
    let mut evaluations: Vec<usize> = results.iter().map(|r| r.unwrap_or(31)).collect();
    evaluations.sort();
    assert!(
        evaluations[5] <= 15,
        "median evaluations to 1 %: {results:?}"
    );
}

#[test]
fn asks_stay_inside_the_space() {
    let base = camera_space();
    let spaces = [
        base.clone(),
        base.clone().with_log_exposure(false),
        SearchSpace::new(Bounds::new(0.2, 0.7), Bounds::new(50.0, 33_000.0))
            .unwrap()
            .with_gain_db(Bounds::new(-3.0, 24.0))
            .unwrap(),
    ];
    let acquisitions = [
        Acquisition::default(),
        Acquisition::ProbabilityOfImprovement { xi: 0.01 },
        Acquisition::LowerConfidenceBound { kappa: 1.96 },
    ];
    for (s, space) in spaces.iter().enumerate() {
        for (a, acquisition) in acquisitions.iter().enumerate() {
            let mut config = OptimizerConfig::new(space.clone());
            config.max_evaluations = 12;
            config.acquisition = *acquisition;
            config.early_stop = None;
            config.seed = (s * 3 + a) as u64;
            let mut noise = SplitMix64::new(config.seed);
            // Optimum in a corner pushes asks against the bounds, where rounding could escape.
            let (asked, _) = run(config, |p| {
                p.led_power + p.exposure_us.ln() + p.gain_db.unwrap_or(0.0) + 0.1 * noise.next_f64()
            });
            assert_eq!(asked.len(), 12);
            for p in &asked {
                let lp = space.led_power();
                let ex = space.exposure_us();
                assert!(p.led_power >= lp.min && p.led_power <= lp.max, "{p}");
                assert!(p.exposure_us >= ex.min && p.exposure_us <= ex.max, "{p}");
                match (space.gain_db(), p.gain_db) {
                    (Some(g), Some(v)) => assert!(v >= g.min && v <= g.max, "{p}"),
                    (None, None) => {}
                    _ => panic!("gain axis mismatch: {p}"),
                }
            }
        }
    }
}

#[test]
fn same_seed_gives_the_same_sequence() {
    let space = camera_space().with_gain_db(Bounds::new(0.0, 12.0)).unwrap();
    let objective = |p: &Point| {
        -(p.led_power - 0.6).powi(2)
            - (p.exposure_us.ln() - 7.5).powi(2)
            - 0.02 * p.gain_db.unwrap_or(0.0)
    };
    let sequence = |seed| {
        let mut config = OptimizerConfig::new(space.clone());
        config.max_evaluations = 10;
        config.early_stop = None;
        config.seed = seed;
        run(config, objective).0
    };
    let a = sequence(7);
    assert_eq!(a.len(), 10);
    assert_eq!(a, sequence(7));
    assert_ne!(a, sequence(8));
    // Queries between tells (result, repeated ask) must not change the sequence.
    let mut config = OptimizerConfig::new(space.clone());
    config.max_evaluations = 10;
    config.early_stop = None;
    config.seed = 7;
    let mut optimizer = Optimizer::new(config).unwrap();
    for expected in &a {
        let p = optimizer.ask().unwrap();
        assert_eq!(optimizer.ask().unwrap(), p);
        assert_eq!(&p, expected);
        optimizer.tell(p, objective(&p)).unwrap();
        let _ = optimizer.result().unwrap();
    }
}

#[test]
fn starts_from_the_current_setting() {
    let mut config = OptimizerConfig::new(camera_space());
    let current = Point {
        led_power: 0.3,
        exposure_us: 2000.0,
        gain_db: None,
    };
    config.current_setting = Some(current);
    let mut optimizer = Optimizer::new(config.clone()).unwrap();
    assert_eq!(optimizer.ask().unwrap(), current);
    config.current_setting = Some(Point {
        exposure_us: 50.0,
        ..current
    });
    assert!(matches!(
        Optimizer::new(config),
        Err(Error::PointOutsideSpace { .. })
    ));
}

#[test]
fn tell_validates_and_budget_is_enforced() {
    let mut config = OptimizerConfig::new(camera_space());
    config.max_evaluations = 2;
    let mut optimizer = Optimizer::new(config).unwrap();
    assert!(matches!(optimizer.result(), Err(Error::NoObservations)));
    let p = optimizer.ask().unwrap();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(matches!(
            optimizer.tell(p, bad),
            Err(Error::NonFiniteValue { .. })
        ));
    }
    let outside = Point {
        led_power: 1.2,
        ..p
    };
    assert!(matches!(
        optimizer.tell(outside, 1.0),
        Err(Error::PointOutsideSpace { .. })
    ));
    optimizer.tell(p, 1.0).unwrap();
    let q = optimizer.ask().unwrap();
    optimizer.tell(q, 2.0).unwrap();
    assert_eq!(optimizer.should_stop(), Some(StopReason::BudgetExhausted));
    assert!(matches!(
        optimizer.ask(),
        Err(Error::BudgetExhausted { .. })
    ));
    assert!(matches!(
        optimizer.tell(q, 2.0),
        Err(Error::BudgetExhausted { .. })
    ));
    let result = optimizer.result().unwrap();
    assert_eq!(result.best.value, 2.0);
    assert_eq!(result.evaluations, 2);
    assert_eq!(result.stop_reason, Some(StopReason::BudgetExhausted));
}

#[test]
fn early_stop_relative_and_absolute() {
    // Values 0, 10, 10.05, 10.06, 10.07, 10.08 — relative δ = 0.01 of the range 10.08 is 0.1008,
    // and the best five span 10.08 − 10.0 = 0.08, so it stops at six values; absolute δ = 0.01
    // does not.
    let values = [0.0, 10.0, 10.05, 10.06, 10.07, 10.08];
    let stop_after = |mode| {
        let mut config = OptimizerConfig::new(camera_space());
        config.n_initial = 6;
        config.early_stop = Some(EarlyStop {
            best_count: 5,
            delta: 0.01,
            mode,
        });
        let mut optimizer = Optimizer::new(config).unwrap();
        for v in values {
            let p = optimizer.ask().unwrap();
            optimizer.tell(p, v).unwrap();
        }
        optimizer.should_stop()
    };
    assert_eq!(
        stop_after(DeltaMode::Relative),
        Some(StopReason::BestValuesConverged)
    );
    assert_eq!(stop_after(DeltaMode::Absolute), None);
}

#[test]
fn stops_when_expected_improvement_vanishes() {
    let space = camera_space();
    let mut config = OptimizerConfig::new(space.clone());
    config.max_evaluations = 40;
    config.early_stop = None;
    config.min_expected_improvement = Some(1e-3);
    let (asked, mut optimizer) = run(config.clone(), |p| {
        -(p.led_power - 0.5).powi(2) - 0.1 * (space.to_unit(p)[1] - 0.5).powi(2)
    });
    assert!(asked.len() < 40, "never stopped");
    assert_eq!(
        optimizer.should_stop(),
        Some(StopReason::ExpectedImprovementBelowThreshold)
    );
    assert_eq!(
        optimizer.result().unwrap().stop_reason,
        Some(StopReason::ExpectedImprovementBelowThreshold)
    );
    config.acquisition = Acquisition::LowerConfidenceBound { kappa: 1.0 };
    assert!(matches!(
        Optimizer::new(config),
        Err(Error::ImprovementThresholdNeedsEi)
    ));
}

#[test]
fn power_penalty_trades_light_for_battery() {
    // Utility saturates with LED power; a penalty should pull the optimum to low power.
    let space = camera_space();
    let utility = |p: &Point| (3.0 * p.led_power).tanh() - (p.exposure_us.ln() - 8.0).powi(2) * 0.1;
    let mut config = OptimizerConfig::new(space);
    config.max_evaluations = 20;
    config.early_stop = None;
    config.power_penalty = 2.0;
    let (_, optimizer) = run(config, utility);
    let result = optimizer.result().unwrap();
    let best = result.best;
    assert!((best.objective - (best.value - 2.0 * best.point.led_power)).abs() < 1e-12);
    // d/dP [tanh(3P) − 2P] = 0 at P ≈ 0.29.
    assert!(best.point.led_power < 0.5, "{}", best.point);
    assert!(result.predicted_best.std >= 0.0);
}

#[test]
fn warm_start_seeds_the_design_from_the_previous_best() {
    let space = camera_space();
    let previous = vec![
        Observation {
            point: Point {
                led_power: 0.2,
                exposure_us: 500.0,
                gain_db: None,
            },
            value: 1.0,
            objective: 1.0,
        },
        Observation {
            point: Point {
                led_power: 0.7,
                exposure_us: 4000.0,
                gain_db: None,
            },
            value: 3.0,
            objective: 3.0,
        },
        // Outside the new space: ignored.
        Observation {
            point: Point {
                led_power: 0.7,
                exposure_us: 40_000.0,
                gain_db: None,
            },
            value: 9.0,
            objective: 9.0,
        },
    ];
    let mut config = OptimizerConfig::new(space);
    config.warm_start = Some(WarmStart::new(previous));
    let mut optimizer = Optimizer::new(config).unwrap();
    let first = optimizer.ask().unwrap();
    assert_eq!((first.led_power, first.exposure_us), (0.7, 4000.0));
    optimizer.tell(first, 2.5).unwrap();
    // The second ask already comes from the model, which knows the old observations.
    let second = optimizer.ask().unwrap();
    optimizer.tell(second, 1.0).unwrap();
    let result = optimizer.result().unwrap();
    assert_eq!(result.evaluations, 2);
    assert_eq!(result.best.value, 2.5);
}

#[test]
fn posterior_means_do_not_share_the_winners_curse() {
    // A flat landscape seen through unit noise: the best of 12 noisy values beats the first
    // (the current setting) by about 1.6 σ on average, though nothing is better. The posterior
    // means, which learn the noise, must claim much less.
    let (mut observed_gain, mut posterior_gain) = (0.0, 0.0);
    let seeds = 20;
    for seed in 0..seeds {
        let mut config = OptimizerConfig::new(camera_space());
        config.max_evaluations = 12;
        config.early_stop = None;
        config.seed = seed;
        config.current_setting = Some(Point {
            led_power: 0.5,
            exposure_us: 5000.0,
            gain_db: None,
        });
        let mut noise = SplitMix64::new(1000 + seed);
        let (_, optimizer) = run(config, |_| 10.0 + noise.next_normal());
        let observations = optimizer.observations();
        let means = optimizer.posterior_means().unwrap();
        assert_eq!(means.len(), observations.len());
        let best = observations
            .iter()
            .map(|o| o.objective)
            .fold(f64::NEG_INFINITY, f64::max);
        observed_gain += best - observations[0].objective;
        let best_mean = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        posterior_gain += best_mean - means[0];
    }
    let (observed_gain, posterior_gain) =
        (observed_gain / seeds as f64, posterior_gain / seeds as f64);
    assert!(observed_gain > 1.0, "observed gain {observed_gain}");
    assert!(
        posterior_gain < 0.5 * observed_gain,
        "posterior gain {posterior_gain} against observed {observed_gain}"
    );
}

#[test]
fn posterior_means_need_an_observation() {
    let optimizer = Optimizer::new(OptimizerConfig::new(camera_space())).unwrap();
    assert!(matches!(
        optimizer.posterior_means(),
        Err(Error::NoObservations)
    ));
}
