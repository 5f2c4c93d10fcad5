//! Bayesian optimiser (being written).
