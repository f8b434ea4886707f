//! One planning cycle's whole input as one byte string: the observation
//! (postcard, as it crosses a wire), the LLM's raw replies, the reward and
//! the deadline flag. The fuzz target `observation_cycle` (`fuzz/`) decodes
//! the fuzzer's bytes with [`CycleInput::decode`], and the cost measurement
//! (`host/examples/cycle_cost.rs`) replays the inputs it found with the same
//! decoding, so an input means the same cycle to both.
//!
//! Layout: `postcard(Observation)`, then one flag byte (bit 0: the LLM
//! missed its deadline), then the reward as 4 little-endian bytes (NaN
//! bits: no reward), then up to [`MAX_REPLIES`] replies separated by the
//! byte `0xFF` (never part of UTF-8 text).

use crate::episode::EpisodeWorld;
use ctrail_core::Config;
use ctrail_core::observation::Observation;
use ctrail_core::parse::{Reply, parse_reply};
use ctrail_core::planner::{Ablation, Plan, PlanError, Planner};
use ctrail_core::sim::SimError;
use postcard::experimental::max_size::MaxSize;

/// Most replies one input holds (the default `M` is 5).
pub const MAX_REPLIES: usize = 8;

/// Separates replies.
const REPLY_SEPARATOR: u8 = 0xFF;

/// A decoded cycle input.
#[derive(Clone, Debug, PartialEq)]
pub struct CycleInput {
    /// What the vehicle observes.
    pub observation: Observation,
    /// Whether the LLM missed its deadline.
    pub deadline_missed: bool,
    /// The reward passed to `update` after the plan, if any.
    pub reward: Option<f32>,
    /// The LLM's replies, raw.
    pub replies: Vec<Vec<u8>>,
}

impl CycleInput {
    /// Reads the layout of the [module docs](self); `None` when the bytes
    /// do not start with an observation.
    #[must_use]
    pub fn decode(data: &[u8]) -> Option<CycleInput> {
        let (observation, rest) = postcard::take_from_bytes::<Observation>(data).ok()?;
        let (flags, rest) = rest.split_first().map_or((0, rest), |(f, r)| (*f, r));
        let (reward, rest) = match rest.split_first_chunk::<4>() {
            Some((bits, rest)) => {
                let r = f32::from_le_bytes(*bits);
                (if r.is_nan() { None } else { Some(r) }, rest)
            }
            None => (None, rest),
        };
        let replies = if rest.is_empty() {
            Vec::new()
        } else {
            rest.split(|b| *b == REPLY_SEPARATOR)
                .take(MAX_REPLIES)
                .map(<[u8]>::to_vec)
                .collect()
        };
        Some(CycleInput {
            observation,
            deadline_missed: flags & 1 == 1,
            reward,
            replies,
        })
    }

    /// The bytes [`CycleInput::decode`] reads back as `self` (replies that
    /// contain `0xFF` are cut there).
    ///
    /// # Errors
    /// When the observation cannot be encoded (it always can: its size is
    /// bounded by `MaxSize`).
    pub fn encode(&self) -> Result<Vec<u8>, postcard::Error> {
        let mut buffer = [0u8; <Observation>::POSTCARD_MAX_SIZE];
        let mut out = postcard::to_slice(&self.observation, &mut buffer)?.to_vec();
        out.push(u8::from(self.deadline_missed));
        out.extend_from_slice(&self.reward.unwrap_or(f32::NAN).to_le_bytes());
        for (k, r) in self.replies.iter().take(MAX_REPLIES).enumerate() {
            if k > 0 {
                out.push(REPLY_SEPARATOR);
            }
            let end = r
                .iter()
                .position(|b| *b == REPLY_SEPARATOR)
                .unwrap_or(r.len());
            out.extend_from_slice(r.get(..end).unwrap_or(&[]));
        }
        Ok(out)
    }

    /// The replies parsed for this observation's ego and neighbours (a
    /// reply that does not parse is a failed query: `None`).
    #[must_use]
    pub fn answers(&self, config: &Config) -> Vec<Option<Reply>> {
        let ids: Vec<u32> = self.observation.neighbours.iter().map(|n| n.id).collect();
        self.replies
            .iter()
            .map(|r| parse_reply(r, self.observation.ego.id, &ids, &config.parse).ok())
            .collect()
    }

    /// One whole cycle on a fresh planner: recall, plan, then `update`
    /// with the same observation and the reward (when there is one).
    ///
    /// # Errors
    /// The first call the planner refused.
    pub fn run(&self, config: Config, seed: u64) -> Result<Plan, PlanError<SimError>> {
        let mut planner: Planner<EpisodeWorld> = Planner::new(config, Ablation::default(), seed);
        planner.recall(&self.observation, &self.answers(&config))?;
        let plan = planner.plan(self.deadline_missed)?;
        if let Some(reward) = self.reward {
            planner.update(&self.observation, reward)?;
        }
        Ok(plan)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ctrail_core::observation::Scenario;
    use ctrail_core::sim::planning::observe;
    use ctrail_core::sim::setup::{SceneConfig, spawn_scene};

    fn input() -> CycleInput {
        let world: EpisodeWorld = spawn_scene(Scenario::Merge, &SceneConfig::SEEN, 3).unwrap();
        CycleInput {
            observation: observe(&world, 4).unwrap(),
            deadline_missed: true,
            reward: Some(0.25),
            replies: vec![b"Action: Faster".to_vec(), Vec::new(), b"x\xc3".to_vec()],
        }
    }

    #[test]
    fn an_input_round_trips_and_plans() {
        let a = input();
        let bytes = a.encode().unwrap();
        assert_eq!(CycleInput::decode(&bytes), Some(a.clone()));
        let plan = a.run(Config::default(), 1).unwrap();
        assert_eq!(
            plan.degraded,
            Some(ctrail_core::planner::Degradation::DeadlineMissed)
        );
        let no_reward = CycleInput {
            reward: None,
            replies: Vec::new(),
            ..a
        };
        assert_eq!(
            CycleInput::decode(&no_reward.encode().unwrap()),
            Some(no_reward)
        );
    }

    #[test]
    fn short_or_broken_bytes_decode_to_less_or_nothing() {
        assert_eq!(CycleInput::decode(&[]), None);
        let bytes = input().encode().unwrap();
        let mut buffer = [0u8; <Observation>::POSTCARD_MAX_SIZE];
        let observation_only = postcard::to_slice(&input().observation, &mut buffer).unwrap();
        let bare = CycleInput::decode(observation_only).unwrap();
        assert_eq!((bare.reward, bare.replies.len()), (None, 0));
        assert!(CycleInput::decode(&bytes[..bytes.len() / 3]).is_none());
        let mut many = bytes.clone();
        many.extend(std::iter::repeat_n(REPLY_SEPARATOR, 20));
        assert_eq!(
            CycleInput::decode(&many).unwrap().replies.len(),
            MAX_REPLIES
        );
    }
}
