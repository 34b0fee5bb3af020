//! Operating points: FC and cluster frequencies and the supply voltage they need.

use serde::Serialize;

use crate::error::{CompileError, Result};
use crate::target::Target;

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OperatingPoint {
    pub fc_mhz: f64,
    pub cl_mhz: f64,
    pub vdd_mv: u32,
}

/// The highest FC and cluster frequencies at `mv` (SDK `pmu_driver.c`).
pub fn max_mhz(t: &Target, mv: u32) -> Result<(f64, f64)> {
    let dv = mv as f64 - f64::from(t.figures.vdd_min_mv);
    Ok((
        t.figures.fc_max_mhz_at_vdd_min + t.figures.fc_max_mhz_per_mv * dv,
        t.figures.cl_max_mhz_at_vdd_min + t.figures.cl_max_mhz_per_mv * dv,
    ))
}

/// The operating point of two frequencies: the lowest VDD step that allows both.
/// A number as a user typed it, or in exponent form when that would run to hundreds of digits.
fn short(v: f64) -> String {
    if v == 0.0 || (1e-3..1e9).contains(&v.abs()) || !v.is_finite() { format!("{v}") } else { format!("{v:e}") }
}

pub fn operating_point(t: &Target, fc_mhz: f64, cl_mhz: f64) -> Result<OperatingPoint> {
    let min = t.figures.clock_min_mhz;
    if !(fc_mhz >= min && cl_mhz >= min && fc_mhz.is_finite() && cl_mhz.is_finite()) {
        return Err(CompileError::file(
            &t.name,
            format!(
                "frequencies FC {} MHz / cluster {} MHz: the clocks run from {min} MHz up",
                short(fc_mhz),
                short(cl_mhz)
            ),
        ));
    }
    let (lo, hi, step) = (t.figures.vdd_min_mv, t.figures.vdd_max_mv, t.figures.vdd_step_mv.max(1));
    let mut mv = lo;
    while mv <= hi {
        let (fc_max, cl_max) = max_mhz(t, mv)?;
        if fc_mhz <= fc_max + 1e-9 && cl_mhz <= cl_max + 1e-9 {
            return Ok(OperatingPoint { fc_mhz, cl_mhz, vdd_mv: mv });
        }
        mv += step;
    }
    let (fc_max, cl_max) = max_mhz(t, hi)?;
    Err(CompileError::file(
        &t.name,
        format!(
            "FC {} MHz / cluster {} MHz need more than {hi} mV (at {hi} mV: FC ≤ {fc_max} MHz, cluster ≤ {cl_max} MHz)",
            short(fc_mhz),
            short(cl_mhz)
        ),
    ))
}

/// The target's default (peak-throughput) operating point.
pub fn default_point(t: &Target) -> Result<OperatingPoint> {
    operating_point(t, t.figures.fc_mhz, t.figures.cluster_mhz)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vdd_is_the_lowest_50_mv_step_that_allows_both_clocks() {
        let t = crate::target::builtin("gap8").unwrap();
        assert_eq!(operating_point(&t, 250.0, 175.0).unwrap().vdd_mv, 1200);
        assert_eq!(operating_point(&t, 50.0, 75.0).unwrap().vdd_mv, 1000);
        assert_eq!(operating_point(&t, 150.0, 87.0).unwrap().vdd_mv, 1000);
        // 175 MHz FC needs 1050 mV; 100 MHz cluster needs 1000 + 13/0.44 = 1029.5 → 1050.
        assert_eq!(operating_point(&t, 175.0, 25.0).unwrap().vdd_mv, 1050);
        assert_eq!(operating_point(&t, 25.0, 100.0).unwrap().vdd_mv, 1050);
        assert!(operating_point(&t, 300.0, 100.0).is_err());
        assert!(operating_point(&t, 0.0, 100.0).is_err());
    }
}
