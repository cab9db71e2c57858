//! Learning-rate schedules of §4.1: piecewise-constant steps (pre-training 1e-3 then 1e-4;
//! fine-tuning 1e-4 then 1e-5) with an optional linear warm-up. Milestones and the warm-up are
//! [`Cadence`]s: steps, or fractions of the stage's steps.

use crate::cadence::Cadence;

/// A step schedule: `lr` until the first milestone, then each milestone's rate.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleConfig {
    /// Initial learning rate.
    pub lr: f64,
    /// `[at, lr]` pairs in increasing order: from step `at` (steps, or a fraction of the stage)
    /// on, the rate is `lr`.
    #[serde(default)]
    pub milestones: Vec<(Cadence, f64)>,
    /// Linear warm-up from `lr / warmup_steps` to `lr` over this many steps (or this fraction).
    #[serde(default)]
    pub warmup_steps: Cadence,
}

impl ScheduleConfig {
    /// The milestones in steps of a stage of `steps` steps.
    pub fn milestone_steps(&self, steps: u64) -> Vec<(u64, f64)> {
        self.milestones.iter().map(|(at, lr)| (at.of(steps), *lr)).collect()
    }

    /// The learning rate for (0-based) optimiser step `step` of a stage of `steps` steps.
    pub fn lr_at(&self, step: u64, steps: u64) -> f64 {
        let base = self.milestone_steps(steps).into_iter().filter(|(at, _)| step >= *at).last().map_or(self.lr, |(_, lr)| lr);
        let warmup = self.warmup_steps.of(steps);
        if step < warmup {
            base * (step + 1) as f64 / warmup as f64
        } else {
            base
        }
    }

    /// Milestones must increase (in steps of a stage of `steps`), fractions lie in [0, 1], and
    /// rates be positive and finite.
    pub fn validate(&self, steps: u64) -> Result<(), String> {
        let rates = std::iter::once(self.lr).chain(self.milestones.iter().map(|m| m.1));
        if rates.into_iter().any(|r| !(r.is_finite() && r > 0.0)) {
            return Err("learning rates must be positive and finite".into());
        }
        self.warmup_steps.validate("warmup_steps")?;
        for (at, _) in &self.milestones {
            at.validate("milestones")?;
        }
        if self.milestone_steps(steps).windows(2).any(|w| w[0].0 >= w[1].0) {
            return Err("milestone steps must increase".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_and_warm_up() {
        let s = ScheduleConfig { lr: 1e-3, milestones: vec![(100.into(), 1e-4), (150.into(), 1e-5)], warmup_steps: 4.into() };
        assert!((s.lr_at(0, 200) - 2.5e-4).abs() < 1e-12);
        assert!((s.lr_at(3, 200) - 1e-3).abs() < 1e-12);
        assert_eq!(s.lr_at(99, 200), 1e-3);
        assert_eq!(s.lr_at(100, 200), 1e-4);
        assert_eq!(s.lr_at(10_000, 200), 1e-5);
        assert!(s.validate(200).is_ok());
        let bad = ScheduleConfig { lr: 1e-3, milestones: vec![(10.into(), 1e-4), (5.into(), 1e-5)], warmup_steps: 0.into() };
        assert!(bad.validate(200).is_err());
    }

    /// Fractions of the stage: the same schedule shape at 64 and at 2000 steps.
    #[test]
    fn fractional_milestones_and_warm_up_scale_with_the_stage() {
        let s = ScheduleConfig { lr: 1e-3, milestones: vec![(Cadence::Fraction(0.75), 1e-4)], warmup_steps: Cadence::Fraction(0.05) };
        assert_eq!((s.milestone_steps(64), s.milestone_steps(2000)), (vec![(48, 1e-4)], vec![(1500, 1e-4)]));
        assert_eq!((s.lr_at(47, 64), s.lr_at(48, 64), s.lr_at(1499, 2000), s.lr_at(1500, 2000)), (1e-3, 1e-4, 1e-3, 1e-4));
        assert!((s.lr_at(0, 2000) - 1e-3 / 100.0).abs() < 1e-15, "warm-up over 5 % of 2000 steps");
        let over = ScheduleConfig { milestones: vec![(Cadence::Fraction(1.5), 1e-4)], ..s };
        assert!(over.validate(64).unwrap_err().contains("milestones = 1.5"));
    }
}
