//! An LLM back-end on a thread of its own, so that the planner asks
//! asynchronously and never waits past its deadline: a cycle whose
//! answers are not in by then gets `M` answers failed with
//! [`LlmFault::DeadlineMissed`] (the plan then degrades to UCB1, SPEC §8),
//! and the late answers are thrown away when they arrive. A request that
//! queued behind a late one is skipped when a newer one is waiting: the
//! thread always works on the newest question.

use super::{LlmAnswer, LlmBackend, LlmCycle, LlmFault, LlmRequest};
use ctrail_core::observation::Observation;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::thread;
use std::time::{Duration, Instant};

/// One question, owned, for the thread.
struct Job {
    ticket: u64,
    prompt: String,
    samples: usize,
    temperature: f32,
    max_tokens: u32,
    cycle: u64,
    observation: Observation,
}

/// A back-end answering on its own thread within a deadline.
pub struct DeadlineBackend {
    name: String,
    deadline: Duration,
    jobs: Sender<Job>,
    answers: Receiver<(u64, LlmCycle)>,
    ticket: u64,
}

impl DeadlineBackend {
    /// Starts the thread, which builds its back-end with `make` (a back-end
    /// need not be `Send`; its recipe must be).
    ///
    /// # Errors
    /// `make` failed, or the thread could not start.
    pub fn spawn<F>(make: F, deadline: Duration) -> Result<Self, LlmFault>
    where
        F: FnOnce() -> Result<Box<dyn LlmBackend>, String> + Send + 'static,
    {
        let (jobs, job_rx) = mpsc::channel::<Job>();
        let (answer_tx, answers) = mpsc::channel();
        let (ready_tx, ready_rx) = mpsc::channel();
        thread::Builder::new()
            .name("ctrail-llm".to_owned())
            .spawn(move || {
                let mut backend = match make() {
                    Ok(b) => {
                        let _ = ready_tx.send(Ok(b.name()));
                        b
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                while let Ok(mut job) = job_rx.recv() {
                    while let Ok(newer) = job_rx.try_recv() {
                        job = newer;
                    }
                    let request = LlmRequest {
                        prompt: &job.prompt,
                        samples: job.samples,
                        temperature: job.temperature,
                        max_tokens: job.max_tokens,
                        cycle: job.cycle,
                        observation: &job.observation,
                    };
                    let cycle = backend.query(&request);
                    if answer_tx.send((job.ticket, cycle)).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| LlmFault::Setup(format!("LLM thread: {e}")))?;
        let name = ready_rx
            .recv()
            .map_err(|_| LlmFault::Setup("the LLM thread stopped while starting".to_owned()))?
            .map_err(LlmFault::Setup)?;
        Ok(DeadlineBackend {
            name,
            deadline,
            jobs,
            answers,
            ticket: 0,
        })
    }

    /// The longest wait for one cycle's answers.
    #[must_use]
    pub fn deadline(&self) -> Duration {
        self.deadline
    }
}

/// `samples` answers that all failed with `fault` after `elapsed`.
fn failed_cycle(samples: usize, fault: &LlmFault, elapsed: Duration, missed: bool) -> LlmCycle {
    LlmCycle {
        answers: (0..samples)
            .map(|_| LlmAnswer::failed(fault.clone(), elapsed, 0))
            .collect(),
        elapsed,
        deadline_missed: missed,
        faults: vec![fault.clone()],
    }
}

impl LlmBackend for DeadlineBackend {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn limit_hint(&self, fault: &LlmFault) -> Option<String> {
        (*fault == LlmFault::DeadlineMissed).then(|| {
            format!(
                "a cycle's answers were not in by the planner's deadline of {:.2} s; \
                 raise it with --deadline SECONDS",
                self.deadline.as_secs_f64()
            )
        })
    }

    fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
        let start = Instant::now();
        self.ticket = self.ticket.wrapping_add(1);
        let job = Job {
            ticket: self.ticket,
            prompt: request.prompt.to_owned(),
            samples: request.samples,
            temperature: request.temperature,
            max_tokens: request.max_tokens,
            cycle: request.cycle,
            observation: request.observation.clone(),
        };
        let stopped = LlmFault::Setup("the LLM thread stopped".to_owned());
        if self.jobs.send(job).is_err() {
            return failed_cycle(request.samples, &stopped, start.elapsed(), false);
        }
        loop {
            let left = self.deadline.saturating_sub(start.elapsed());
            match self.answers.recv_timeout(left) {
                Ok((ticket, cycle)) if ticket == self.ticket => return cycle,
                // A late answer to an earlier cycle: its plan is long gone.
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout) => {
                    return failed_cycle(
                        request.samples,
                        &LlmFault::DeadlineMissed,
                        start.elapsed(),
                        true,
                    );
                }
                Err(RecvTimeoutError::Disconnected) => {
                    return failed_cycle(request.samples, &stopped, start.elapsed(), false);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Answers after `delay`, with its cycle number as the text.
    struct Slow {
        delay: Duration,
    }

    impl LlmBackend for Slow {
        fn name(&self) -> String {
            "slow".to_owned()
        }

        fn query(&mut self, request: &LlmRequest<'_>) -> LlmCycle {
            thread::sleep(self.delay);
            LlmCycle {
                answers: (0..request.samples)
                    .map(|_| LlmAnswer {
                        text: Ok(request.cycle.to_string()),
                        latency: self.delay,
                        attempts: 1,
                        cached: false,
                    })
                    .collect(),
                elapsed: self.delay,
                deadline_missed: false,
                faults: Vec::new(),
            }
        }
    }

    fn ask(b: &mut DeadlineBackend, cycle: u64) -> LlmCycle {
        let observation = Observation::default();
        b.query(&LlmRequest {
            prompt: "p",
            samples: 2,
            temperature: 0.0,
            max_tokens: 1,
            cycle,
            observation: &observation,
        })
    }

    #[test]
    fn answers_in_time_pass_through_and_late_ones_are_cut_off() {
        let mut fast = DeadlineBackend::spawn(
            || {
                Ok(Box::new(Slow {
                    delay: Duration::ZERO,
                }))
            },
            Duration::from_secs(30),
        )
        .unwrap();
        assert_eq!(fast.name(), "slow");
        let c = ask(&mut fast, 4);
        assert!(!c.deadline_missed);
        assert_eq!(c.texts().collect::<Vec<_>>(), ["4", "4"]);

        let mut slow = DeadlineBackend::spawn(
            || {
                Ok(Box::new(Slow {
                    delay: Duration::from_millis(300),
                }))
            },
            Duration::from_millis(20),
        )
        .unwrap();
        let start = Instant::now();
        let c = ask(&mut slow, 1);
        assert!(start.elapsed() < Duration::from_millis(290));
        assert!(c.deadline_missed);
        assert_eq!(c.answers.len(), 2);
        assert!(
            c.answers
                .iter()
                .all(|a| a.text == Err(LlmFault::DeadlineMissed))
        );
        // The late answer to cycle 1 is never taken for cycle 2's.
        slow.deadline = Duration::from_secs(30);
        let c = ask(&mut slow, 2);
        assert_eq!(c.texts().collect::<Vec<_>>(), ["2", "2"]);
    }

    #[test]
    fn a_back_end_that_cannot_start_is_a_setup_fault() {
        let e = DeadlineBackend::spawn(|| Err("no model".to_owned()), Duration::from_secs(1));
        assert_eq!(e.err(), Some(LlmFault::Setup("no model".to_owned())));
    }
}
