//! A one-parameter model with views, whose answers are known, for the kernels' tests: x is
//! theta's coordinate 6, the target log prior(x) + log((1/m) sum_i exp l(x, v_i)) + sum_i
//! log p(v_i) (without views, log prior(x) alone).

use super::jump::DominantView;
use super::kernel::Model;
use crate::pose::Params;
use crate::view::{View, ViewKde};

/// The toy model: its view density, log prior and per-view l.
pub struct Toy {
    pub kde: ViewKde,
    pub log_prior: fn(f64) -> f64,
    pub l: fn(f64, View) -> f64,
}

/// An evaluation of the toy model.
#[derive(Clone)]
pub struct ToyEval {
    pub x: f64,
    pub views: Vec<View>,
    pub l: Vec<f64>,
    pub log_views: f64,
}

impl Model for Toy {
    type Eval = ToyEval;
    fn evaluate(&self, theta: &Params, views: &[View], _: Option<&ToyEval>) -> ToyEval {
        let x = theta.0[6];
        ToyEval {
            x,
            views: views.to_vec(),
            l: views.iter().map(|v| (self.l)(x, *v)).collect(),
            log_views: views.iter().map(|v| self.kde.log_density(*v)).sum(),
        }
    }
    fn evaluate_view(&self, _: &Params, e: &ToyEval, i: usize, v: View) -> ToyEval {
        let mut out = e.clone();
        out.l[i] = (self.l)(e.x, v);
        out.log_views += self.kde.log_density(v) - self.kde.log_density(e.views[i]);
        out.views[i] = v;
        out
    }
    fn log_target(&self, e: &ToyEval) -> f64 {
        let lik = if e.l.is_empty() {
            0.0
        } else {
            crate::math::logsumexp(e.l.iter().copied()) - (e.l.len() as f64).ln()
        };
        (self.log_prior)(e.x) + lik + e.log_views
    }
    fn kde(&self) -> &ViewKde {
        &self.kde
    }
}

impl DominantView for Toy {
    fn dominant_view(&self, e: &ToyEval) -> Option<usize> {
        let mut best: Option<usize> = None;
        for (i, l) in e.l.iter().enumerate() {
            if best.is_none_or(|b| *l > e.l[b]) {
                best = Some(i);
            }
        }
        best
    }
}

/// Parameters with x = `x`.
pub fn at(x: f64) -> Params {
    let mut t = Params([0.0; crate::pose::NP2]);
    t.0[6] = x;
    t
}
