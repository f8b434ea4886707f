//! The paper's commonsense graph prompt (its figure "Commonsense Graph
//! Prompt"), built from an [`Observation`]: task, scenario, the ego and every
//! neighbour, intention, available actions and relations, response format.

use ctrail_core::observation::{Observation, RoadObservation, Scenario, VehicleObservation};
use ctrail_core::relation::{self, RelationConfig};
use ctrail_core::sim::planning::actions_of;
use ctrail_core::{Action, Relation};
use std::fmt::Write;

const TASK: &str = "[TASK]\n\
You are given a structured description of a driving environment, including the driving scenario, \
the ego vehicle's intention, and a predefined set of high-level actions and relations. Your task is \
to analyze the provided context and generate two types of outputs:\n\
• [Action] A recommended high-level driving action selected from the available action set.\n\
• [Relations] A structured set of spatial relations between the ego vehicle and neighboring vehicles, \
using only the predefined relation types.\n";

const INTENTION: &str = "[INTENTION]\nDrive safely and avoid potential collisions.\n";

const RESPONSE_FORMAT: &str = "[RESPONSE FORMAT]\nAction: ActionName\nRelation: [(Ego Vehicle ID, Surrounding Vehicle ID, Relation)]\n";

/// The actions in the order the paper's prompt lists them.
const PROMPT_ACTIONS: [Action; 5] = [
    Action::Idle,
    Action::LaneRight,
    Action::LaneLeft,
    Action::Faster,
    Action::Slower,
];

/// Where the scene stands in the prompt.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PromptLayout {
    /// What never changes within an episode first (task, intention,
    /// actions, relations, response format), then the scene: a server's
    /// prompt cache keeps the unchanging prefix from one cycle to the next
    /// and evaluates only the scene (`docs/llm.md`).
    #[default]
    StableFirst,
    /// The paper's figure's order: task, scene, intention, actions,
    /// relations, response format.
    Paper,
}

/// Builds the prompt for one observation in the default layout
/// ([`PromptLayout::StableFirst`]).
#[must_use]
pub fn commonsense_prompt<const N: usize>(
    observation: &Observation<N>,
    oracle: &RelationConfig,
) -> String {
    commonsense_prompt_in(observation, oracle, PromptLayout::default())
}

/// Builds the prompt for one observation in `layout`. Where each neighbour
/// is comes from the kinematic oracle (SPEC §2), as in the paper's example.
#[must_use]
pub fn commonsense_prompt_in<const N: usize>(
    observation: &Observation<N>,
    oracle: &RelationConfig,
    layout: PromptLayout,
) -> String {
    let mut out = String::with_capacity(2048);
    out.push_str(TASK);
    out.push('\n');
    match layout {
        PromptLayout::Paper => {
            push_scene(&mut out, observation, oracle);
            out.push('\n');
            push_instructions(&mut out, observation.road.scenario);
        }
        PromptLayout::StableFirst => {
            push_instructions(&mut out, observation.road.scenario);
            out.push('\n');
            push_scene(&mut out, observation, oracle);
        }
    }
    out
}

/// The actions a scenario offers, in the order the prompt lists them
/// (intersection-v0: no lane change).
#[must_use]
pub fn offered_actions(scenario: Scenario) -> Vec<Action> {
    let offered = actions_of(scenario);
    PROMPT_ACTIONS
        .iter()
        .copied()
        .filter(|a| offered.contains(*a))
        .collect()
}

/// `[DRIVING SCENARIO]`: the road, the ego and every neighbour.
fn push_scene<const N: usize>(
    out: &mut String,
    observation: &Observation<N>,
    oracle: &RelationConfig,
) {
    out.push_str("[DRIVING SCENARIO]\n");
    let _ = writeln!(
        out,
        "The driving scenario is {}.",
        scenario_phrase(observation.road.scenario, observation.road.lanes)
    );
    let ego = &observation.ego;
    let _ = writeln!(
        out,
        "• Ego Vehicle [{}]: The ego vehicle is driving in lane {}. {}",
        ego.id,
        ego.lane + 1,
        kinematics(ego)
    );
    for other in &observation.neighbours {
        let place = relation::relation(ego.pose(), other.x, other.y, oracle)
            .map_or("is positioned near the ego vehicle.", placement);
        let _ = writeln!(
            out,
            "• Vehicle [{}]: This vehicle {} {}",
            other.id,
            place,
            kinematics(other)
        );
    }
}

/// Intention, available actions and relations, response format: the same
/// for every cycle of a scenario.
fn push_instructions(out: &mut String, scenario: Scenario) {
    out.push_str(INTENTION);
    out.push('\n');
    out.push_str("[AVAILABLE ACTIONS]\nExactly one high-level action must be selected from:\n");
    let actions: Vec<&str> = offered_actions(scenario)
        .iter()
        .map(|a| a.prompt_name())
        .collect();
    out.push_str(&actions.join(" | "));
    out.push_str("\n\n[AVAILABLE RELATIONS]\nEach relation should be selected from:\n");
    let relations: Vec<&str> = Relation::ALL.iter().map(|r| r.name()).collect();
    out.push_str(&relations.join(" | "));
    out.push_str("\n\n");
    out.push_str(RESPONSE_FORMAT);
}

/// The paper's example scene (its prompt figure): ego 659 in the leftmost
/// lane of a four-lane highway, 992 ahead on the right, 712 ahead.
#[must_use]
pub fn paper_example() -> Observation {
    let vehicle = |id, x, y, speed, accel, lane| VehicleObservation {
        id,
        x,
        y,
        heading: 0.0,
        speed,
        accel,
        lane,
        target_lane: lane,
        target_speed: speed,
    };
    let mut neighbours = heapless::Vec::new();
    for v in [
        vehicle(992, 422.72, 4.0, 17.25, -1.33, 1),
        vehicle(712, 442.23, 0.0, 22.84, -1.49, 0),
    ] {
        // Two vehicles always fit the default capacity.
        let _ = neighbours.push(v);
    }
    Observation {
        sequence: 0,
        time: 0.0,
        road: RoadObservation {
            scenario: Scenario::Highway,
            lanes: 4,
            speed_limit: 30.0,
            length: 10_000.0,
        },
        ego: vehicle(659, 408.13, 0.0, 24.03, -0.05, 0),
        neighbours,
    }
}

fn kinematics(v: &VehicleObservation) -> String {
    format!(
        "Its position is ({:.2}, {:.2}), with a velocity of {:.2} m/s and an acceleration of {:.2} m/s².",
        v.x, v.y, v.speed, v.accel
    )
}

fn placement(relation: Relation) -> &'static str {
    match relation {
        Relation::Ahead => {
            "is driving in the same lane as the ego vehicle and is positioned ahead."
        }
        Relation::Back => {
            "is driving in the same lane as the ego vehicle and is positioned behind."
        }
        Relation::Left => "is positioned to the left of the ego vehicle.",
        Relation::Right => "is positioned to the right of the ego vehicle.",
        Relation::LeftAhead => "is positioned ahead and left of the ego vehicle.",
        Relation::RightAhead => "is positioned ahead and right of the ego vehicle.",
        Relation::LeftBack => "is positioned behind and left of the ego vehicle.",
        Relation::RightBack => "is positioned behind and right of the ego vehicle.",
    }
}

fn scenario_phrase(scenario: Scenario, lanes: u8) -> String {
    const WORDS: [&str; 9] = [
        "zero", "one", "two", "three", "four", "five", "six", "seven", "eight",
    ];
    let count = WORDS
        .get(usize::from(lanes))
        .map_or_else(|| lanes.to_string(), |w| (*w).to_owned());
    match scenario {
        Scenario::Highway => format!("a {count}-lane highway"),
        Scenario::Merge => format!("a {count}-lane highway with an on-ramp merging into it"),
        Scenario::Roundabout => format!("a {count}-lane roundabout"),
        Scenario::Intersection => "a four-way intersection".to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_prompt_is_reproduced() {
        let prompt = commonsense_prompt_in(
            &paper_example(),
            &RelationConfig::default(),
            PromptLayout::Paper,
        );
        let golden = "[TASK]
You are given a structured description of a driving environment, including the driving scenario, the ego vehicle's intention, and a predefined set of high-level actions and relations. Your task is to analyze the provided context and generate two types of outputs:
• [Action] A recommended high-level driving action selected from the available action set.
• [Relations] A structured set of spatial relations between the ego vehicle and neighboring vehicles, using only the predefined relation types.

[DRIVING SCENARIO]
The driving scenario is a four-lane highway.
• Ego Vehicle [659]: The ego vehicle is driving in lane 1. Its position is (408.13, 0.00), with a velocity of 24.03 m/s and an acceleration of -0.05 m/s².
• Vehicle [992]: This vehicle is positioned ahead and right of the ego vehicle. Its position is (422.72, 4.00), with a velocity of 17.25 m/s and an acceleration of -1.33 m/s².
• Vehicle [712]: This vehicle is driving in the same lane as the ego vehicle and is positioned ahead. Its position is (442.23, 0.00), with a velocity of 22.84 m/s and an acceleration of -1.49 m/s².

[INTENTION]
Drive safely and avoid potential collisions.

[AVAILABLE ACTIONS]
Exactly one high-level action must be selected from:
IDLE | Turn-Right | Turn-Left | Faster | Slower

[AVAILABLE RELATIONS]
Each relation should be selected from:
Ahead | Back | Left | Right | LeftAhead | RightAhead | LeftBack | RightBack

[RESPONSE FORMAT]
Action: ActionName
Relation: [(Ego Vehicle ID, Surrounding Vehicle ID, Relation)]
";
        assert_eq!(prompt, golden);
    }

    #[test]
    fn the_stable_first_layout_holds_the_same_lines_with_the_scene_last() {
        let o = paper_example();
        let paper = commonsense_prompt_in(&o, &RelationConfig::default(), PromptLayout::Paper);
        let stable = commonsense_prompt(&o, &RelationConfig::default());
        let mut a: Vec<&str> = paper.lines().collect();
        let mut b: Vec<&str> = stable.lines().collect();
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(a, b);
        let scene = stable.find("[DRIVING SCENARIO]").unwrap();
        assert!(stable.find("[RESPONSE FORMAT]").unwrap() < scene);
        // Two cycles of one scene share everything before the scene.
        let mut later = o.clone();
        later.ego.x += 20.0;
        let next = commonsense_prompt(&later, &RelationConfig::default());
        assert_eq!(next.get(..scene), stable.get(..scene));
    }
}
