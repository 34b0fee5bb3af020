//! The energy model: two power domains (FC and cluster), each `P = k·f·V² + L·V^γ` (switching
//! plus leakage), the cluster's switching reduced while its cores wait on a DMA. Energy per layer
//! and per frame follows from the cycle estimate's timeline at an operating point. The
//! coefficients are fitted to measured points (`frontnet-compile fit-power`, docs/cost-model.md).

use serde::Serialize;

use crate::cost::Timeline;
use crate::cost::operating_point::OperatingPoint;
use crate::error::Result;
use crate::target::Target;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PowerModel {
    /// mW per MHz per V² (switching).
    pub fc_dynamic: f64,
    pub cl_dynamic: f64,
    /// mW at 1 V (leakage), scaled by `V^gamma`.
    pub fc_leakage: f64,
    pub cl_leakage: f64,
    pub gamma: f64,
    /// Fraction of the cluster's switching power left while its cores wait.
    pub cl_idle_fraction: f64,
}

/// Energy of a piece of work, µJ.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Energy {
    pub fc_uj: f64,
    pub cl_uj: f64,
}

impl Energy {
    pub fn total_uj(&self) -> f64 {
        self.fc_uj + self.cl_uj
    }
}

impl PowerModel {
    pub fn from_target(t: &Target) -> Result<Self> {
        Ok(PowerModel {
            fc_dynamic: t.figures.fc_dynamic_mw_per_mhz_v2,
            cl_dynamic: t.figures.cl_dynamic_mw_per_mhz_v2,
            fc_leakage: t.figures.fc_leakage_mw_at_1v,
            cl_leakage: t.figures.cl_leakage_mw_at_1v,
            gamma: t.figures.leakage_voltage_exponent,
            cl_idle_fraction: t.figures.cl_idle_dynamic_fraction,
        })
    }

    fn volts(op: &OperatingPoint) -> f64 {
        op.vdd_mv as f64 / 1000.0
    }

    pub fn fc_mw(&self, op: &OperatingPoint) -> f64 {
        let v = Self::volts(op);
        self.fc_dynamic * op.fc_mhz * v * v + self.fc_leakage * v.powf(self.gamma)
    }

    /// Cluster power while computing (`busy`) or waiting.
    pub fn cl_mw(&self, op: &OperatingPoint, busy: bool) -> f64 {
        let v = Self::volts(op);
        let switching = self.cl_dynamic * op.cl_mhz * v * v;
        (if busy { switching } else { switching * self.cl_idle_fraction }) + self.cl_leakage * v.powf(self.gamma)
    }

    /// Energy of a timeline (cluster cycles) at `op`: the FC domain is on throughout.
    pub fn energy(&self, op: &OperatingPoint, t: &Timeline) -> Energy {
        // cycles / MHz = µs; mW · µs = nJ.
        let us = |cycles: f64| cycles / op.cl_mhz;
        let busy = us(t.compute_cycles.min(t.cycles));
        let idle = (us(t.cycles) - busy).max(0.0);
        Energy {
            fc_uj: self.fc_mw(op) * us(t.cycles) / 1000.0,
            cl_uj: (self.cl_mw(op, true) * busy + self.cl_mw(op, false) * idle) / 1000.0,
        }
    }
}
