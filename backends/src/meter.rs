//! Cost ceilings: a meter per search and one per sweep, checked before every call.

use std::sync::{Arc, Mutex};

use crate::backend::{Backend, BoxFuture, Error, Stats};
use crate::types::{Request, Response};

/// Money spent under one ceiling (shared by every backend handle that draws on it).
#[derive(Debug)]
pub struct CostMeter {
    scope: String,
    ceiling: Option<f64>,
    spent: Mutex<f64>,
}

impl CostMeter {
    /// A meter named `scope` (`search`, `sweep`) with an optional ceiling in USD.
    pub fn new(scope: impl Into<String>, ceiling: Option<f64>) -> Arc<Self> {
        Arc::new(CostMeter {
            scope: scope.into(),
            ceiling,
            spent: Mutex::new(0.0),
        })
    }

    /// USD spent so far.
    pub fn spent(&self) -> f64 {
        *self.spent.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn check(&self) -> Result<(), Error> {
        let spent = self.spent();
        match self.ceiling {
            Some(c) if spent >= c => Err(Error::CostCeiling {
                scope: self.scope.clone(),
                ceiling: c,
                spent,
            }),
            _ => Ok(()),
        }
    }

    fn add(&self, usd: f64) {
        *self.spent.lock().unwrap_or_else(|e| e.into_inner()) += usd;
    }
}

/// A backend that refuses calls once any of its meters is at its ceiling. A call in flight
/// when the ceiling is crossed still completes and is charged: the ceiling stops new calls.
pub struct Metered {
    inner: Arc<dyn Backend>,
    meters: Vec<Arc<CostMeter>>,
}

impl Metered {
    /// `inner` drawing on `meters`.
    pub fn new(inner: Arc<dyn Backend>, meters: Vec<Arc<CostMeter>>) -> Self {
        Metered { inner, meters }
    }
}

impl Backend for Metered {
    fn model(&self) -> String {
        self.inner.model()
    }

    fn complete<'a>(&'a self, request: &'a Request) -> BoxFuture<'a, Result<Response, Error>> {
        Box::pin(async move {
            for m in &self.meters {
                m.check()?;
            }
            let r = self.inner.complete(request).await?;
            for m in &self.meters {
                m.add(r.cost_usd);
            }
            Ok(r)
        })
    }

    fn embed<'a>(&'a self, texts: &'a [String]) -> BoxFuture<'a, Result<Vec<Vec<f32>>, Error>> {
        Box::pin(async move {
            for m in &self.meters {
                m.check()?;
            }
            self.inner.embed(texts).await
        })
    }

    fn stats(&self) -> Stats {
        self.inner.stats()
    }
}
