//! The estimators' entry points: one constraint common to many demonstrations, or one per
//! demonstration, by the fixed-size closed form of [`crate::constant`] when the regressor's
//! [`RegressorForm`](crate::RegressorForm) allows it and by the general one (eqs 17-21)
//! otherwise.

use rayon::prelude::*;

use crate::constant;
use crate::error::{ConstraintError, Result};
use crate::model::{ConstraintModel, EstimationOptions};
use crate::regressor::ConstraintRegressor;
use crate::samples::Samples;
use crate::statistics::SampleStatistics;

impl<R: ConstraintRegressor> ConstraintModel<R> {
    /// Learns one constraint common to all `demos` (their statistics are accumulated in
    /// parallel and merged).
    ///
    /// # Errors
    /// [`ConstraintError::Demonstration`] wrapping the first failing demonstration's error,
    /// then as [`from_statistics`](Self::from_statistics).
    pub fn fit(regressor: R, demos: &[Samples<'_>], opts: EstimationOptions) -> Result<Self> {
        let regressor = match constant::fit(regressor, demos, opts) {
            Ok(fitted) => return fitted,
            Err(regressor) => regressor,
        };
        if demos.is_empty() {
            return Err(ConstraintError::Empty {
                what: "demonstrations",
            });
        }
        let parts: Vec<SampleStatistics> = demos
            .par_iter()
            .enumerate()
            .map(|(i, d)| {
                SampleStatistics::from_samples(&regressor, d).map_err(|e| e.in_demonstration(i))
            })
            .collect::<Result<_>>()?;
        let mut stats = SampleStatistics::new(&regressor)?;
        for p in &parts {
            stats.merge(p)?;
        }
        Self::from_statistics(regressor, &stats, opts)
    }

    /// Learns one constraint per demonstration (e.g. the 12 tables of §7.1, Table 1), in
    /// parallel, each with a copy of `regressor`.
    ///
    /// # Errors
    /// [`ConstraintError::Demonstration`] wrapping the first failing demonstration's error.
    pub fn fit_each(
        regressor: &R,
        demos: &[Samples<'_>],
        opts: EstimationOptions,
    ) -> Result<Vec<Self>>
    where
        R: Clone,
    {
        if let Some(fitted) = constant::fit_each(regressor, demos, opts) {
            return fitted;
        }
        demos
            .par_iter()
            .enumerate()
            .map(|(i, d)| {
                SampleStatistics::from_samples(regressor, d)
                    .and_then(|st| Self::from_statistics(regressor.clone(), &st, opts))
                    .map_err(|e| e.in_demonstration(i))
            })
            .collect()
    }
}
