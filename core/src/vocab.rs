//! The closed vocabularies of C-TRAIL: meta-actions and spatial relations
//! (SPEC §1), with their indices, names and the spellings the parser accepts.

use core::fmt;
use core::marker::PhantomData;
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

/// A vehicle's identifier, as it appears in prompts and replies.
pub type VehicleId = u32;

/// A high-level driving meta-action (SPEC §1). The discriminant is the index
/// in highway-env's `DiscreteMetaAction` order.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, MaxSize,
)]
#[repr(u8)]
pub enum Action {
    /// Change to the lane on the left (lower lane index).
    LaneLeft = 0,
    /// Keep lane and speed.
    Idle = 1,
    /// Change to the lane on the right (higher lane index).
    LaneRight = 2,
    /// Raise the target speed one step.
    Faster = 3,
    /// Lower the target speed one step.
    Slower = 4,
}

/// A spatial relation from the ego to another vehicle (SPEC §1).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, MaxSize,
)]
#[repr(u8)]
pub enum Relation {
    /// Same lane, in front.
    Ahead = 0,
    /// Same lane, behind.
    Back = 1,
    /// Lane on the left, alongside.
    Left = 2,
    /// Lane on the right, alongside.
    Right = 3,
    /// Lane on the left, more than a vehicle length in front.
    LeftAhead = 4,
    /// Lane on the right, more than a vehicle length in front.
    RightAhead = 5,
    /// Lane on the left, more than a vehicle length behind.
    LeftBack = 6,
    /// Lane on the right, more than a vehicle length behind.
    RightBack = 7,
}

/// Accepted spellings of each action, normalised (lower case, single
/// spaces), SPEC §1: the SPEC name, the prompt spelling and the aliases.
const ACTION_SPELLINGS: [(Action, &[&str]); Action::COUNT] = [
    (Action::LaneLeft, &["lane left", "turn left", "left"]),
    (Action::Idle, &["idle", "keep lane", "keep"]),
    (Action::LaneRight, &["lane right", "turn right", "right"]),
    (Action::Faster, &["faster", "accelerate"]),
    (Action::Slower, &["slower", "decelerate", "brake"]),
];

impl Action {
    /// Number of actions.
    pub const COUNT: usize = 5;
    /// All actions in index order.
    pub const ALL: [Action; Action::COUNT] = [
        Action::LaneLeft,
        Action::Idle,
        Action::LaneRight,
        Action::Faster,
        Action::Slower,
    ];

    /// The index of SPEC §1 (highway-env's order).
    #[must_use]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The action at `index`, if there is one.
    #[must_use]
    pub fn from_index(index: usize) -> Option<Action> {
        Action::ALL.get(index).copied()
    }

    /// SPEC's name (`LANE_LEFT`, …), as highway-env spells it.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Action::LaneLeft => "LANE_LEFT",
            Action::Idle => "IDLE",
            Action::LaneRight => "LANE_RIGHT",
            Action::Faster => "FASTER",
            Action::Slower => "SLOWER",
        }
    }

    /// The spelling used in prompts (`Turn-Left`, …).
    #[must_use]
    pub const fn prompt_name(self) -> &'static str {
        match self {
            Action::LaneLeft => "Turn-Left",
            Action::Idle => "IDLE",
            Action::LaneRight => "Turn-Right",
            Action::Faster => "Faster",
            Action::Slower => "Slower",
        }
    }

    /// Parses a whole name: SPEC name, prompt spelling or alias,
    /// case-insensitive, with `-`, `_` and white space interchangeable.
    #[must_use]
    pub fn from_name(text: &str) -> Option<Action> {
        match Action::match_prefix(text.as_bytes()) {
            Some((action, used))
                if trim_separators(text.as_bytes().get(used..).unwrap_or(&[])).is_empty() =>
            {
                Some(action)
            }
            _ => None,
        }
    }

    /// Matches a spelling at the start of `text`, followed by the end or by a
    /// byte that is not a letter or digit. Returns the action and the number
    /// of bytes the spelling took.
    #[must_use]
    pub fn match_prefix(text: &[u8]) -> Option<(Action, usize)> {
        ACTION_SPELLINGS.iter().find_map(|(action, spellings)| {
            spellings.iter().find_map(|spelling| {
                match_spelling(text, spelling.as_bytes()).map(|used| (*action, used))
            })
        })
    }
}

/// A set of meta-actions: the ones a scenario offers. highway-env's
/// intersection-v0 offers only `SLOWER`, `IDLE` and `FASTER`
/// (`DiscreteMetaAction(lateral=False)`); every other scenario all five.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
pub struct ActionSet(u8);

impl ActionSet {
    /// All five actions.
    pub const ALL: ActionSet = ActionSet(0b1_1111);
    /// `IDLE`, `FASTER` and `SLOWER`: no lane change.
    pub const LONGITUDINAL: ActionSet = ActionSet(0b1_1010);
    /// No action.
    pub const EMPTY: ActionSet = ActionSet(0);

    /// The set of `actions`.
    #[must_use]
    pub fn of(actions: &[Action]) -> ActionSet {
        ActionSet(actions.iter().fold(0u8, |m, a| m | (1u8 << a.index())))
    }

    /// The set with `action` added.
    #[must_use]
    pub const fn with(self, action: Action) -> ActionSet {
        ActionSet(self.0 | (1u8 << action.index()))
    }

    /// The set with `action` taken out.
    #[must_use]
    pub const fn without(self, action: Action) -> ActionSet {
        ActionSet(self.0 & !(1u8 << action.index()))
    }

    /// The actions in both sets.
    #[must_use]
    pub const fn and(self, other: ActionSet) -> ActionSet {
        ActionSet(self.0 & other.0)
    }

    /// Whether `action` is in the set.
    #[must_use]
    pub const fn contains(self, action: Action) -> bool {
        self.0 & (1u8 << action.index()) != 0
    }

    /// How many actions it holds.
    #[must_use]
    pub const fn len(self) -> usize {
        self.0.count_ones() as usize
    }

    /// Whether it holds none.
    #[must_use]
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The set, or all actions when it is empty (no choice is never a
    /// choice the search can make).
    #[must_use]
    pub const fn or_all(self) -> ActionSet {
        if self.is_empty() {
            ActionSet::ALL
        } else {
            self
        }
    }

    /// Its actions in index order.
    pub fn iter(self) -> impl Iterator<Item = Action> {
        Action::ALL.into_iter().filter(move |a| self.contains(*a))
    }

    /// Its `k`-th action in index order.
    #[must_use]
    pub fn nth(self, k: usize) -> Option<Action> {
        self.iter().nth(k)
    }
}

impl Default for ActionSet {
    fn default() -> Self {
        ActionSet::ALL
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl Relation {
    /// Number of relations.
    pub const COUNT: usize = 8;
    /// All relations in index order.
    pub const ALL: [Relation; Relation::COUNT] = [
        Relation::Ahead,
        Relation::Back,
        Relation::Left,
        Relation::Right,
        Relation::LeftAhead,
        Relation::RightAhead,
        Relation::LeftBack,
        Relation::RightBack,
    ];

    /// The index of SPEC §1.
    #[must_use]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The relation at `index`, if there is one.
    #[must_use]
    pub fn from_index(index: usize) -> Option<Relation> {
        Relation::ALL.get(index).copied()
    }

    /// The name as SPEC spells it (`RightAhead`, …).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Relation::Ahead => "Ahead",
            Relation::Back => "Back",
            Relation::Left => "Left",
            Relation::Right => "Right",
            Relation::LeftAhead => "LeftAhead",
            Relation::RightAhead => "RightAhead",
            Relation::LeftBack => "LeftBack",
            Relation::RightBack => "RightBack",
        }
    }

    /// Parses a name case-insensitively, ignoring `-`, `_` and white space
    /// (`right ahead` and `RIGHT_AHEAD` are `RightAhead`).
    #[must_use]
    pub fn from_name(text: &str) -> Option<Relation> {
        Relation::from_bytes(text.as_bytes())
    }

    /// The name exactly as SPEC spells it, up to ASCII case (`rightahead`
    /// is `RightAhead`; `right ahead` is not): the reading of fixtures and
    /// data files, where SPEC §1 fixes the spelling.
    #[must_use]
    pub fn from_exact_name(text: &str) -> Option<Relation> {
        Relation::ALL
            .iter()
            .copied()
            .find(|r| r.name().eq_ignore_ascii_case(text))
    }

    /// [`Relation::from_name`] over raw bytes.
    #[must_use]
    pub fn from_bytes(text: &[u8]) -> Option<Relation> {
        Relation::ALL.iter().copied().find(|relation| {
            let mut wanted = relation.name().bytes();
            let mut given = text.iter().copied().filter(|b| !is_separator(*b));
            loop {
                match (wanted.next(), given.next()) {
                    (None, None) => return true,
                    (Some(w), Some(g)) if w.eq_ignore_ascii_case(&g) => {}
                    _ => return false,
                }
            }
        })
    }
}

impl fmt::Display for Relation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A closed vocabulary whose words have indices (SPEC §1).
pub trait Vocabulary: Copy + Eq {
    /// Number of words.
    const COUNT: usize;
    /// The word's index.
    fn index(self) -> usize;
    /// The word at `index`.
    fn from_index(index: usize) -> Option<Self>;
}

impl Vocabulary for Action {
    const COUNT: usize = Action::COUNT;
    fn index(self) -> usize {
        Action::index(self)
    }
    fn from_index(index: usize) -> Option<Self> {
        Action::from_index(index)
    }
}

impl Vocabulary for Relation {
    const COUNT: usize = Relation::COUNT;
    fn index(self) -> usize {
        Relation::index(self)
    }
    fn from_index(index: usize) -> Option<Self> {
        Relation::from_index(index)
    }
}

/// How many answers gave each word of a vocabulary of `K` words.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Votes<T, const K: usize> {
    /// Count per word, in index order.
    pub counts: [u16; K],
    of: PhantomData<T>,
}

/// Votes over the relations (SPEC §3).
pub type RelationVotes = Votes<Relation, { Relation::COUNT }>;
/// Votes over the actions (SPEC §7).
pub type ActionVotes = Votes<Action, { Action::COUNT }>;

impl<T, const K: usize> Default for Votes<T, K> {
    fn default() -> Self {
        Votes {
            counts: [0; K],
            of: PhantomData,
        }
    }
}

impl<T: Vocabulary, const K: usize> Votes<T, K> {
    /// Votes with these counts.
    #[must_use]
    pub fn from_counts(counts: [u16; K]) -> Self {
        Votes {
            counts,
            of: PhantomData,
        }
    }

    /// Counts one answer.
    pub fn add(&mut self, word: T) {
        if let Some(c) = self.counts.get_mut(word.index()) {
            *c = c.saturating_add(1);
        }
    }

    /// Number of answers counted.
    #[must_use]
    pub fn total(&self) -> u32 {
        self.counts.iter().map(|&c| u32::from(c)).sum()
    }

    /// The most frequent word, ties to the lower index (SPEC §6); `None`
    /// without any answer.
    #[must_use]
    pub fn majority(&self) -> Option<T> {
        let mut best: Option<(usize, u16)> = None;
        for (i, &c) in self.counts.iter().enumerate() {
            if c > 0 && best.is_none_or(|(_, b)| c > b) {
                best = Some((i, c));
            }
        }
        best.and_then(|(i, _)| T::from_index(i))
    }
}

/// `-`, `_` and ASCII white space: interchangeable inside names.
const fn is_separator(b: u8) -> bool {
    matches!(b, b'-' | b'_' | b' ' | b'\t')
}

fn trim_separators(mut text: &[u8]) -> &[u8] {
    while let [first, rest @ ..] = text {
        if is_separator(*first) {
            text = rest;
        } else {
            break;
        }
    }
    text
}

/// Matches a normalised spelling (lower case, single spaces) at the start of
/// `text`, where any run of separators in `text` stands for one space.
/// Returns the bytes consumed when the match ends at a word boundary.
fn match_spelling(text: &[u8], spelling: &[u8]) -> Option<usize> {
    let mut pos = 0;
    for &want in spelling {
        if want == b' ' {
            let start = pos;
            while text.get(pos).is_some_and(|b| is_separator(*b)) {
                pos += 1;
            }
            if pos == start {
                return None;
            }
        } else {
            match text.get(pos) {
                Some(got) if got.eq_ignore_ascii_case(&want) => pos += 1,
                _ => return None,
            }
        }
    }
    match text.get(pos) {
        Some(next) if next.is_ascii_alphanumeric() => None,
        _ => Some(pos),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_sets() {
        assert_eq!(ActionSet::ALL.len(), 5);
        assert_eq!(
            ActionSet::ALL
                .iter()
                .collect::<heapless::Vec<Action, 5>>()
                .as_slice(),
            &Action::ALL
        );
        let l = ActionSet::LONGITUDINAL;
        assert_eq!(
            l,
            ActionSet::of(&[Action::Idle, Action::Faster, Action::Slower])
        );
        assert!(!l.contains(Action::LaneLeft) && !l.contains(Action::LaneRight));
        assert_eq!(
            (l.len(), l.nth(0), l.nth(2), l.nth(3)),
            (3, Some(Action::Idle), Some(Action::Slower), None)
        );
        assert!(ActionSet::of(&[]).is_empty());
    }

    #[test]
    fn indices_follow_spec() {
        for (i, a) in Action::ALL.iter().enumerate() {
            assert_eq!(a.index(), i);
            assert_eq!(Action::from_index(i), Some(*a));
        }
        for (i, r) in Relation::ALL.iter().enumerate() {
            assert_eq!(r.index(), i);
        }
        assert_eq!(Action::from_index(5), None);
    }

    #[test]
    fn every_spelling_parses() {
        let cases = [
            ("LANE_LEFT", Action::LaneLeft),
            ("Turn-Left", Action::LaneLeft),
            ("turn left", Action::LaneLeft),
            ("left", Action::LaneLeft),
            ("IDLE", Action::Idle),
            ("Keep_Lane", Action::Idle),
            ("keep", Action::Idle),
            ("Turn-Right", Action::LaneRight),
            ("LANE-RIGHT", Action::LaneRight),
            ("Faster", Action::Faster),
            ("ACCELERATE", Action::Faster),
            ("Slower", Action::Slower),
            ("brake", Action::Slower),
            ("decelerate", Action::Slower),
        ];
        for (text, want) in cases {
            assert_eq!(Action::from_name(text), Some(want), "{text}");
        }
        for bad in ["Move-Straight", "lefty", "", "turn", "faster faster"] {
            assert_eq!(Action::from_name(bad), None, "{bad}");
        }
        for a in Action::ALL {
            assert_eq!(Action::from_name(a.name()), Some(a));
            assert_eq!(Action::from_name(a.prompt_name()), Some(a));
        }
    }

    #[test]
    fn prefix_needs_a_word_boundary() {
        assert_eq!(
            Action::match_prefix(b"Faster because"),
            Some((Action::Faster, 6))
        );
        assert_eq!(Action::match_prefix(b"Fastest"), None);
        assert_eq!(
            Action::match_prefix(b"turn--left!"),
            Some((Action::LaneLeft, 10))
        );
    }

    #[test]
    fn relations_parse_loosely() {
        assert_eq!(
            Relation::from_name("RightAhead"),
            Some(Relation::RightAhead)
        );
        assert_eq!(
            Relation::from_name("right ahead"),
            Some(Relation::RightAhead)
        );
        assert_eq!(Relation::from_name("LEFT_BACK"), Some(Relation::LeftBack));
        assert_eq!(Relation::from_name("TopLeft"), None);
        assert_eq!(
            Relation::from_exact_name("rightahead"),
            Some(Relation::RightAhead)
        );
        assert_eq!(Relation::from_exact_name("right-ahead"), None);
        assert_eq!(Relation::from_name(""), None);
        for r in Relation::ALL {
            assert_eq!(Relation::from_name(r.name()), Some(r));
        }
    }
}
