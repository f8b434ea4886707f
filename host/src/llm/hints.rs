//! Says, once per kind, which limit a timeout or a missed deadline hit and
//! how to raise it ([`LlmBackend::limit_hint`]), as the cycles come in: a
//! first run against a slow server tells its user what to change.

use super::{LlmBackend, LlmCycle, LlmFault, LlmRequest};

/// A back-end that hands each new limit hint to a sink.
pub struct LimitHints<'b, F: FnMut(&str)> {
    inner: &'b mut dyn LlmBackend,
    sink: F,
    said: Vec<&'static str>,
}

impl<'b, F: FnMut(&str)> LimitHints<'b, F> {
    /// Wraps `inner`; `sink` gets each hint (one line) the first time its
    /// kind of fault is seen.
    pub fn new(inner: &'b mut dyn LlmBackend, sink: F) -> Self {
        LimitHints {
            inner,
            sink,
            said: Vec::new(),
        }
    }
}

impl<F: FnMut(&str)> LlmBackend for LimitHints<'_, F> {
    fn name(&self) -> String {
        self.inner.name()
    }

    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
        let cycle = self.inner.query(request);
        for fault in &cycle.faults {
            if !matches!(fault, LlmFault::Timeout | LlmFault::DeadlineMissed)
                || self.said.contains(&fault.name())
            {
                continue;
            }
            if let Some(hint) = self.inner.limit_hint(fault) {
                self.said.push(fault.name());
                (self.sink)(&hint);
            }
        }
        cycle
    }

    fn limit_hint(&self, fault: &LlmFault) -> Option<String> {
        self.inner.limit_hint(fault)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::llm::LlmAnswer;
    use ctrail_core::observation::Observation;
    use std::time::Duration;

    struct TimesOut;

    impl LlmBackend for TimesOut {
        fn name(&self) -> String {
            "times-out".to_owned()
        }

        fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
            LlmCycle {
                answers: vec![
                    LlmAnswer::failed(LlmFault::Timeout, Duration::ZERO, 1);
                    request.samples
                ],
                elapsed: Duration::ZERO,
                deadline_missed: false,
                faults: vec![LlmFault::Timeout, LlmFault::Timeout, LlmFault::RateLimited],
            }
        }

        fn limit_hint(&self, fault: &LlmFault) -> Option<String> {
            (*fault == LlmFault::Timeout).then(|| "raise --request-timeout".to_owned())
        }
    }

    #[test]
    fn each_kind_of_limit_is_named_once() {
        let mut inner = TimesOut;
        let mut seen = Vec::new();
        let observation = Observation::default();
        let request = LlmRequest {
            prompt: "p",
            samples: 2,
            temperature: 0.0,
            max_tokens: 1,
            cycle: 0,
            observation: &observation,
        };
        {
            let mut b = LimitHints::new(&mut inner, |h| seen.push(h.to_owned()));
            assert_eq!(b.query(&request).answers.len(), 2);
            b.query(&request);
            assert_eq!(b.name(), "times-out");
        }
        assert_eq!(seen, ["raise --request-timeout"]);
    }
}
