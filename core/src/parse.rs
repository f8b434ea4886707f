//! The LLM-reply parser: raw reply bytes in, one recommended [`Action`] and
//! the `(neighbour, relation)` pairs out, each part valid or a typed error.
//!
//! It classifies the paper's five failure modes (E1 missing field, E2 action
//! not in the list, E3 tuple reversed, E4 relation not in the vocabulary, E5
//! more than one action) and four more: empty reply, reply over the length
//! bound, unknown vehicle, one vehicle given two relations (plus malformed
//! tuples and tuples beyond capacity). A bad tuple is dropped and reported;
//! the valid ones are kept. The exact rules are those of `docs/fixtures.md`
//! ("The parser's rules"); the `parse` fixtures pin them.
//!
//! No allocation: the pairs and issues live in `heapless` vectors of
//! capacity `T` (default [`DEFAULT_MAX_TUPLES`]); pairs beyond it are
//! reported as [`TupleError::TooMany`], issues beyond it are counted in
//! [`Reply::issues_lost`].

use crate::{Action, Relation, VehicleId};
use core::fmt;
use serde::{Deserialize, Serialize};

/// Default capacity of pairs and of issues in one [`Reply`].
pub const DEFAULT_MAX_TUPLES: usize = 32;
/// Most labels looked for on one line; text after the last is part of its value.
const MAX_LABELS_PER_LINE: usize = 16;

/// Parser limits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct ParseConfig {
    /// Longest reply accepted, in bytes (default 8192).
    pub max_reply_bytes: usize,
}

impl Default for ParseConfig {
    fn default() -> Self {
        ParseConfig {
            max_reply_bytes: 8192,
        }
    }
}

/// Why a reply as a whole was not parsed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ReplyError {
    /// Nothing but white space.
    Empty,
    /// Longer than [`ParseConfig::max_reply_bytes`].
    TooLong,
}

/// Why a field (`Action:` or `Relation:`) gave no value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum FieldError {
    /// E1: the field's label is missing.
    MissingField,
    /// E2: no action of the list is named.
    InvalidAction,
    /// E5: more than one action is named.
    MultipleActions,
}

/// Why one relation tuple was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum TupleError {
    /// E1: a two-element tuple, the ego left out.
    MissingField,
    /// E3: `(other, ego, relation)`.
    Reversed,
    /// E4: the relation is not in the vocabulary.
    UnknownRelation,
    /// The ego id is wrong, or the other vehicle was not in the prompt.
    UnknownVehicle,
    /// Not a tuple of two or three elements, or an element is no id.
    Malformed,
    /// A valid pair beyond the reply's capacity.
    TooMany,
    /// The vehicle was given two different relations; all its pairs dropped.
    Conflicting,
}

/// One dropped tuple.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TupleIssue {
    /// What was wrong.
    pub error: TupleError,
    /// The vehicle concerned, where one could be read.
    pub vehicle: Option<VehicleId>,
}

/// A parsed `(neighbour, relation)` pair (the ego is implied).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RelationPair {
    /// The neighbour.
    pub vehicle: VehicleId,
    /// Its relation as the LLM gave it.
    pub relation: Relation,
}

/// A parsed reply.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Reply<const T: usize = DEFAULT_MAX_TUPLES> {
    /// The recommended action, or why there is none.
    pub action: Result<Action, FieldError>,
    /// The valid pairs in order of first appearance, or
    /// [`FieldError::MissingField`] when no `Relation:` label was found.
    pub relations: Result<heapless::Vec<RelationPair, T>, FieldError>,
    /// Every dropped tuple, in reply order; conflicts last.
    pub issues: heapless::Vec<TupleIssue, T>,
    /// Issues that did not fit in `issues` (counted, never silent).
    pub issues_lost: u16,
}

impl<const T: usize> Reply<T> {
    /// The valid pairs (none when the field was missing).
    #[must_use]
    pub fn pairs(&self) -> &[RelationPair] {
        match &self.relations {
            Ok(v) => v,
            Err(_) => &[],
        }
    }

    /// The relation given for `vehicle`, if a valid pair names it.
    #[must_use]
    pub fn relation_of(&self, vehicle: VehicleId) -> Option<Relation> {
        self.pairs()
            .iter()
            .find(|p| p.vehicle == vehicle)
            .map(|p| p.relation)
    }

    /// Whether the reply is fully valid: an action, the relation field, no
    /// dropped tuple.
    #[must_use]
    pub fn is_clean(&self) -> bool {
        self.action.is_ok()
            && self.relations.is_ok()
            && self.issues.is_empty()
            && self.issues_lost == 0
    }

    fn report(&mut self, error: TupleError, vehicle: Option<VehicleId>) {
        if self.issues.push(TupleIssue { error, vehicle }).is_err() {
            self.issues_lost = self.issues_lost.saturating_add(1);
        }
    }
}

impl ReplyError {
    /// The name used in fixtures and logs.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            ReplyError::Empty => "empty_reply",
            ReplyError::TooLong => "reply_too_long",
        }
    }
}

impl FieldError {
    /// The name used in fixtures and logs.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            FieldError::MissingField => "missing_field",
            FieldError::InvalidAction => "invalid_action",
            FieldError::MultipleActions => "multiple_actions",
        }
    }

    /// The paper's failure code.
    #[must_use]
    pub const fn code(self) -> &'static str {
        match self {
            FieldError::MissingField => "E1",
            FieldError::InvalidAction => "E2",
            FieldError::MultipleActions => "E5",
        }
    }
}

impl TupleError {
    /// The name used in fixtures and logs.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            TupleError::MissingField => "missing_field",
            TupleError::Reversed => "reversed_tuple",
            TupleError::UnknownRelation => "unknown_relation",
            TupleError::UnknownVehicle => "unknown_vehicle",
            TupleError::Malformed => "malformed_tuple",
            TupleError::TooMany => "too_many_tuples",
            TupleError::Conflicting => "conflicting_relation",
        }
    }

    /// The paper's failure code, for the classes the paper names.
    #[must_use]
    pub const fn code(self) -> Option<&'static str> {
        match self {
            TupleError::MissingField => Some("E1"),
            TupleError::Reversed => Some("E3"),
            TupleError::UnknownRelation => Some("E4"),
            _ => None,
        }
    }
}

impl fmt::Display for ReplyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReplyError::Empty => f.write_str("empty reply"),
            ReplyError::TooLong => f.write_str("reply over the length bound"),
        }
    }
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FieldError::MissingField => f.write_str("E1: field missing"),
            FieldError::InvalidAction => f.write_str("E2: action not in the allowed list"),
            FieldError::MultipleActions => f.write_str("E5: more than one action"),
        }
    }
}

impl fmt::Display for TupleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TupleError::MissingField => f.write_str("E1: tuple without the ego"),
            TupleError::Reversed => f.write_str("E3: ego and other vehicle reversed"),
            TupleError::UnknownRelation => f.write_str("E4: relation not in the vocabulary"),
            TupleError::UnknownVehicle => f.write_str("vehicle not in the prompt"),
            TupleError::Malformed => f.write_str("malformed tuple"),
            TupleError::TooMany => f.write_str("more tuples than the reply can hold"),
            TupleError::Conflicting => f.write_str("vehicle given two different relations"),
        }
    }
}

/// Parses one reply for the prompt that named `ego` and `neighbours`.
pub fn parse_reply<const T: usize>(
    reply: &[u8],
    ego: VehicleId,
    neighbours: &[VehicleId],
    config: &ParseConfig,
) -> Result<Reply<T>, ReplyError> {
    if reply.len() > config.max_reply_bytes {
        return Err(ReplyError::TooLong);
    }
    if reply.iter().all(u8::is_ascii_whitespace) {
        return Err(ReplyError::Empty);
    }
    let mut state = ParseState::<T>::new(ego, neighbours);
    let mut lines = Lines::new(reply);
    while let Some(line) = lines.next() {
        let labels = find_labels(line);
        for (k, label) in labels.iter().enumerate() {
            let end = labels.get(k + 1).map_or(line.len(), |next| next.start);
            let value = line.get(label.value..end).unwrap_or(&[]);
            match label.kind {
                LabelKind::Action => {
                    let value = if trim(value).is_empty() {
                        lines.peek_unlabelled().unwrap_or(&[])
                    } else {
                        value
                    };
                    state.action_value(value);
                }
                LabelKind::Relation => {
                    state.relation_label_seen = true;
                    let mut section = Section::default();
                    section.feed(value, &mut state);
                    // Only the last label of a line may continue onto later lines.
                    if k + 1 == labels.len() {
                        while let Some(next) = lines.peek() {
                            let body = strip_list_marker(trim_ws(next));
                            if body.is_empty() && !section.has_group {
                                lines.next();
                            } else if matches!(body.first(), Some(b'(' | b'[')) {
                                lines.next();
                                section.feed(next, &mut state);
                            } else {
                                break;
                            }
                        }
                    }
                    section.finish(&mut state);
                }
            }
        }
    }
    Ok(state.finish())
}

struct ParseState<'n, const T: usize> {
    ego: VehicleId,
    neighbours: &'n [VehicleId],
    action_label_seen: bool,
    named: [bool; Action::COUNT],
    relation_label_seen: bool,
    conflicted: heapless::Vec<VehicleId, T>,
    reply: Reply<T>,
}

impl<'n, const T: usize> ParseState<'n, T> {
    fn new(ego: VehicleId, neighbours: &'n [VehicleId]) -> Self {
        ParseState {
            ego,
            neighbours,
            action_label_seen: false,
            named: [false; Action::COUNT],
            relation_label_seen: false,
            conflicted: heapless::Vec::new(),
            reply: Reply {
                action: Err(FieldError::MissingField),
                relations: Ok(heapless::Vec::new()),
                issues: heapless::Vec::new(),
                issues_lost: 0,
            },
        }
    }

    fn action_value(&mut self, value: &[u8]) {
        self.action_label_seen = true;
        for_each_item(value, |item| {
            if let Some((action, _)) = Action::match_prefix(item)
                && let Some(slot) = self.named.get_mut(action.index())
            {
                *slot = true;
            }
        });
    }

    fn tuple(&mut self, content: &[u8]) {
        let mut elements: [&[u8]; 3] = [&[]; 3];
        let mut count = 0usize;
        for element in content.split(|&b| b == b',') {
            if let Some(slot) = elements.get_mut(count) {
                *slot = trim_tuple_element(element);
            }
            count += 1;
        }
        let [a, b, r] = elements;
        match count {
            2 => self.reply.report(
                TupleError::MissingField,
                parse_id(a).and_then(|id| self.vehicle_of(id)),
            ),
            3 => match (parse_id(a), parse_id(b)) {
                (Some(a), Some(b)) => self.classify(a, b, r),
                _ => self.reply.report(TupleError::Malformed, None),
            },
            _ => self.reply.report(TupleError::Malformed, None),
        }
    }

    fn vehicle_of(&self, id: TupleId) -> Option<VehicleId> {
        match id {
            TupleId::Ego => Some(self.ego),
            TupleId::Vehicle(v) => Some(v),
        }
    }

    fn is_ego(&self, id: TupleId) -> bool {
        id == TupleId::Ego || id == TupleId::Vehicle(self.ego)
    }

    fn classify(&mut self, a: TupleId, b: TupleId, r: &[u8]) {
        let other = match b {
            TupleId::Vehicle(v) if !self.is_ego(b) => Some(v),
            _ => None,
        };
        if !self.is_ego(a) && self.is_ego(b) {
            return self.reply.report(TupleError::Reversed, self.vehicle_of(a));
        }
        if !self.is_ego(a) {
            return self
                .reply
                .report(TupleError::UnknownVehicle, self.vehicle_of(a));
        }
        let Some(vehicle) = other.filter(|v| self.neighbours.contains(v)) else {
            return self
                .reply
                .report(TupleError::UnknownVehicle, self.vehicle_of(b));
        };
        let Some(relation) = Relation::from_bytes(r) else {
            return self
                .reply
                .report(TupleError::UnknownRelation, Some(vehicle));
        };
        self.pair(RelationPair { vehicle, relation });
    }

    fn pair(&mut self, pair: RelationPair) {
        let Ok(pairs) = &mut self.reply.relations else {
            return;
        };
        match pairs.iter().find(|p| p.vehicle == pair.vehicle) {
            Some(p) if p.relation == pair.relation => {}
            Some(_) => {
                if !self.conflicted.contains(&pair.vehicle) {
                    // Capacity: at most one conflict per held pair, and pairs hold at most T.
                    let _ = self.conflicted.push(pair.vehicle);
                }
            }
            None => {
                if pairs.push(pair).is_err() {
                    self.reply.report(TupleError::TooMany, Some(pair.vehicle));
                }
            }
        }
    }

    fn finish(mut self) -> Reply<T> {
        let distinct = self.named.iter().filter(|&&n| n).count();
        self.reply.action = match (self.action_label_seen, distinct) {
            (false, _) => Err(FieldError::MissingField),
            (true, 0) => Err(FieldError::InvalidAction),
            (true, 1) => self
                .named
                .iter()
                .position(|&n| n)
                .and_then(Action::from_index)
                .ok_or(FieldError::InvalidAction),
            (true, _) => Err(FieldError::MultipleActions),
        };
        if !self.relation_label_seen {
            self.reply.relations = Err(FieldError::MissingField);
            return self.reply;
        }
        if !self.conflicted.is_empty()
            && let Ok(pairs) = &mut self.reply.relations
        {
            let mut kept: heapless::Vec<RelationPair, T> = heapless::Vec::new();
            for p in pairs.iter() {
                if self.conflicted.contains(&p.vehicle) {
                    if self
                        .reply
                        .issues
                        .push(TupleIssue {
                            error: TupleError::Conflicting,
                            vehicle: Some(p.vehicle),
                        })
                        .is_err()
                    {
                        self.reply.issues_lost = self.reply.issues_lost.saturating_add(1);
                    }
                } else {
                    // `kept` is never longer than `pairs`.
                    let _ = kept.push(*p);
                }
            }
            *pairs = kept;
        }
        self.reply
    }
}

/// The state of one relation section across its lines.
#[derive(Default)]
struct Section {
    has_group: bool,
    has_text: bool,
}

impl Section {
    fn feed<const T: usize>(&mut self, text: &[u8], state: &mut ParseState<'_, T>) {
        let mut open: Option<usize> = None;
        for (i, &b) in text.iter().enumerate() {
            match b {
                b'(' | b'[' => open = Some(i + 1),
                b')' | b']' => {
                    if let Some(start) = open.take() {
                        let content = text.get(start..i).unwrap_or(&[]);
                        if !trim_ws(content).is_empty() {
                            self.has_group = true;
                            state.tuple(content);
                        }
                    }
                }
                _ => {}
            }
        }
        if let Some(start) = open
            && !trim_ws(text.get(start..).unwrap_or(&[])).is_empty()
        {
            self.has_group = true;
            state.reply.report(TupleError::Malformed, None);
        }
        let stripped = trim(text);
        let empty_word = [&b"none"[..], b"n/a", b"[]"]
            .iter()
            .any(|w| stripped.eq_ignore_ascii_case(w));
        if !stripped.is_empty() && !empty_word {
            self.has_text = true;
        }
    }

    fn finish<const T: usize>(self, state: &mut ParseState<'_, T>) {
        if !self.has_group && self.has_text {
            state.reply.report(TupleError::Malformed, None);
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum TupleId {
    Ego,
    Vehicle(VehicleId),
}

/// `659`, `Vehicle 992`, `#712`, `ego`: an optional prefix of letters,
/// spaces, `#` and `_`, then digits and nothing after.
fn parse_id(element: &[u8]) -> Option<TupleId> {
    if element.eq_ignore_ascii_case(b"ego") {
        return Some(TupleId::Ego);
    }
    let first_digit = element.iter().position(u8::is_ascii_digit)?;
    let (prefix, digits) = element.split_at(first_digit);
    if !prefix
        .iter()
        .all(|b| b.is_ascii_alphabetic() || matches!(b, b' ' | b'#' | b'_' | b'\t'))
    {
        return None;
    }
    let mut id: u32 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        id = id.checked_mul(10)?.checked_add(u32::from(d - b'0'))?;
    }
    Some(TupleId::Vehicle(id))
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum LabelKind {
    Action,
    Relation,
}

#[derive(Clone, Copy)]
struct Label {
    kind: LabelKind,
    /// Where the label word starts.
    start: usize,
    /// Where its value starts (after the `:`).
    value: usize,
}

fn find_labels(line: &[u8]) -> heapless::Vec<Label, MAX_LABELS_PER_LINE> {
    let mut labels = heapless::Vec::new();
    let mut i = 0;
    while i < line.len() {
        let boundary = i == 0 || line.get(i - 1).is_none_or(|b| !b.is_ascii_alphanumeric());
        let rest = line.get(i..).unwrap_or(&[]);
        let found = if boundary {
            [
                (LabelKind::Action, &b"action"[..]),
                (LabelKind::Relation, b"relation"),
            ]
            .iter()
            .find_map(|(kind, word)| label_at(rest, word).map(|len| (*kind, len)))
        } else {
            None
        };
        match found {
            Some((kind, len)) => {
                if labels
                    .push(Label {
                        kind,
                        start: i,
                        value: i + len,
                    })
                    .is_err()
                {
                    break;
                }
                i += len;
            }
            None => i += 1,
        }
    }
    labels
}

/// The length of `word`, an optional `s`, `*`/`_`/`"`/spaces and a `:` at
/// the start of `text`. The `"` makes a JSON key a label: `"Action": "IDLE"`
/// (the JSON form of a constrained reply, `docs/llm.md`).
fn label_at(text: &[u8], word: &[u8]) -> Option<usize> {
    let head = text.get(..word.len())?;
    if !head.eq_ignore_ascii_case(word) {
        return None;
    }
    let mut pos = word.len();
    if text.get(pos).is_some_and(|b| b.eq_ignore_ascii_case(&b's')) {
        pos += 1;
    }
    while text
        .get(pos)
        .is_some_and(|b| matches!(b, b'*' | b'_' | b'"' | b' ' | b'\t'))
    {
        pos += 1;
    }
    (text.get(pos) == Some(&b':')).then_some(pos + 1)
}

/// Calls `f` with the start of each item of an action value, parenthesised
/// parts left out (rule 4 of `docs/fixtures.md`).
fn for_each_item<'v>(value: &'v [u8], mut f: impl FnMut(&'v [u8])) {
    let mut depth = 0usize;
    let mut first_run: Option<&'v [u8]> = None;
    let mut run_start = 0usize;
    let mut i = 0usize;
    let close_run = |first: &mut Option<&'v [u8]>, from: usize, to: usize| {
        if first.is_none() {
            let run = trim(value.get(from..to).unwrap_or(&[]));
            if !run.is_empty() {
                *first = Some(run);
            }
        }
    };
    while i < value.len() {
        let b = value.get(i).copied().unwrap_or(0);
        if depth > 0 {
            match b {
                b'(' => depth += 1,
                b')' => {
                    depth -= 1;
                    if depth == 0 {
                        run_start = i + 1;
                    }
                }
                _ => {}
            }
            i += 1;
            continue;
        }
        if b == b'(' {
            close_run(&mut first_run, run_start, i);
            depth = 1;
            i += 1;
            continue;
        }
        let separator_len = if matches!(b, b',' | b'/' | b'|' | b';' | b'&') {
            Some(1)
        } else {
            separator_word(value, i)
        };
        match separator_len {
            Some(len) => {
                close_run(&mut first_run, run_start, i);
                if let Some(item) = first_run.take() {
                    f(item);
                }
                i += len;
                run_start = i;
            }
            None => i += 1,
        }
    }
    if depth == 0 {
        close_run(&mut first_run, run_start, value.len());
    }
    if let Some(item) = first_run {
        f(item);
    }
}

/// `and`, `or`, `then` as whole words at `i`.
fn separator_word(value: &[u8], i: usize) -> Option<usize> {
    if i > 0 && value.get(i - 1).is_some_and(u8::is_ascii_alphanumeric) {
        return None;
    }
    let rest = value.get(i..)?;
    [&b"and"[..], b"or", b"then"].iter().find_map(|w| {
        let head = rest.get(..w.len())?;
        let after = rest.get(w.len());
        (head.eq_ignore_ascii_case(w) && after.is_none_or(|b| !b.is_ascii_alphanumeric()))
            .then_some(w.len())
    })
}

fn trim_by(text: &[u8], strip: impl Fn(u8) -> bool) -> &[u8] {
    let start = text.iter().position(|&b| !strip(b)).unwrap_or(text.len());
    let end = text
        .iter()
        .rposition(|&b| !strip(b))
        .map_or(start, |e| e + 1);
    text.get(start..end).unwrap_or(&[])
}

fn trim_ws(text: &[u8]) -> &[u8] {
    trim_by(text, |b| b.is_ascii_whitespace())
}

/// White space and the decoration models put around values.
fn trim(text: &[u8]) -> &[u8] {
    trim_by(text, |b| {
        b.is_ascii_whitespace()
            || matches!(
                b,
                b'*' | b'`' | b'"' | b'\'' | b'[' | b']' | b'.' | b'!' | b'<' | b'>' | b':'
            )
    })
}

fn trim_tuple_element(text: &[u8]) -> &[u8] {
    trim_by(text, |b| {
        b.is_ascii_whitespace() || matches!(b, b'*' | b'`' | b'"' | b'\'')
    })
}

/// Drops a leading `-`, `*`, `+`, `•`, `N.` or `N)` list marker.
fn strip_list_marker(line: &[u8]) -> &[u8] {
    const BULLET: &[u8] = "•".as_bytes();
    let rest = match line {
        [b'-' | b'*' | b'+', rest @ ..] => rest,
        _ if line.starts_with(BULLET) => line.get(BULLET.len()..).unwrap_or(&[]),
        _ => {
            let digits = line.iter().take_while(|b| b.is_ascii_digit()).count();
            match line.get(digits) {
                Some(b'.' | b')') if digits > 0 => line.get(digits + 1..).unwrap_or(&[]),
                _ => line,
            }
        }
    };
    trim_ws(rest)
}

/// The reply's lines, without `\r` and without code-fence lines.
#[derive(Clone)]
struct Lines<'a> {
    rest: Option<&'a [u8]>,
}

impl<'a> Lines<'a> {
    fn new(text: &'a [u8]) -> Self {
        Lines { rest: Some(text) }
    }

    fn raw_next(&mut self) -> Option<&'a [u8]> {
        let text = self.rest?;
        let (line, rest) = match text.iter().position(|&b| b == b'\n') {
            Some(i) => (text.get(..i).unwrap_or(&[]), text.get(i + 1..)),
            None => (text, None),
        };
        self.rest = rest;
        Some(line.strip_suffix(b"\r").unwrap_or(line))
    }

    fn peek(&self) -> Option<&'a [u8]> {
        self.clone().next()
    }

    /// The next non-empty line, if it has no label.
    fn peek_unlabelled(&self) -> Option<&'a [u8]> {
        let mut ahead = self.clone();
        loop {
            let line = ahead.next()?;
            if trim_ws(line).is_empty() {
                continue;
            }
            return find_labels(line).is_empty().then_some(line);
        }
    }
}

impl<'a> Iterator for Lines<'a> {
    type Item = &'a [u8];

    fn next(&mut self) -> Option<&'a [u8]> {
        loop {
            let line = self.raw_next()?;
            if !trim_ws(line).starts_with(b"```") {
                return Some(line);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EGO: VehicleId = 659;
    const NEAR: [VehicleId; 2] = [992, 712];

    fn parse(text: &str) -> Reply {
        parse_reply(text.as_bytes(), EGO, &NEAR, &ParseConfig::default()).unwrap_or(Reply {
            action: Err(FieldError::MissingField),
            relations: Err(FieldError::MissingField),
            issues: heapless::Vec::new(),
            issues_lost: u16::MAX,
        })
    }

    fn errors(reply: &Reply) -> std::vec::Vec<TupleError> {
        reply.issues.iter().map(|i| i.error).collect()
    }

    #[test]
    fn the_papers_correct_output() {
        let r = parse("Action: Turn-Left\nRelation: [(659, 992, RightAhead), (659, 712, Ahead)]");
        assert_eq!(r.action, Ok(Action::LaneLeft));
        assert_eq!(r.relation_of(992), Some(Relation::RightAhead));
        assert_eq!(r.relation_of(712), Some(Relation::Ahead));
        assert!(r.is_clean());
    }

    #[test]
    fn the_papers_failure_modes() {
        let e1 = parse("Turn-Left\n[(992, RightAhead), (712, Ahead)]");
        assert_eq!(e1.action, Err(FieldError::MissingField));
        assert_eq!(e1.relations, Err(FieldError::MissingField));

        let e2 = parse("Action: Move-Straight\nRelation: [(659, 992, RightAhead)]");
        assert_eq!(e2.action, Err(FieldError::InvalidAction));
        assert_eq!(e2.relation_of(992), Some(Relation::RightAhead));

        let e3 = parse("Action: Turn-Right\nRelation: [(992, 659, RightAhead)]");
        assert_eq!(e3.action, Ok(Action::LaneRight));
        assert_eq!(errors(&e3), [TupleError::Reversed]);
        assert!(e3.pairs().is_empty());

        let e4 = parse("Action: Faster\nRelation: [(659, 992, TopLeft)]");
        assert_eq!(errors(&e4), [TupleError::UnknownRelation]);

        let e5 = parse("Action: Turn-Left, Faster\nRelation: [(659, 992, RightAhead)]");
        assert_eq!(e5.action, Err(FieldError::MultipleActions));
        assert_eq!(e5.relation_of(992), Some(Relation::RightAhead));
    }

    #[test]
    fn chat_style_replies() {
        let r = parse(
            "Sure! Here is my analysis.\n\n```text\n**Action:** Faster (the lane ahead is free)\n**Relations:**\n- (659, 992, \"right ahead\")\n- (Ego, Vehicle 712, Ahead)\n```\nI hope this helps.",
        );
        assert_eq!(r.action, Ok(Action::Faster));
        assert_eq!(r.relation_of(992), Some(Relation::RightAhead));
        assert_eq!(r.relation_of(712), Some(Relation::Ahead));
        assert!(r.is_clean(), "{r:?}");

        let one_line = parse("action: idle relation: [(659, 712, Ahead)]");
        assert_eq!(one_line.action, Ok(Action::Idle));
        assert_eq!(one_line.relation_of(712), Some(Relation::Ahead));

        let next_line = parse("Action:\n  Slower\nRelation: none");
        assert_eq!(next_line.action, Ok(Action::Slower));
        assert!(next_line.is_clean());
    }

    #[test]
    fn the_json_form_of_a_constrained_reply() {
        let compact = parse(
            r#"{"Action": "Faster", "Relation": [[659, 992, "RightAhead"], [659, 712, "Ahead"]]}"#,
        );
        assert_eq!(compact.action, Ok(Action::Faster));
        assert_eq!(compact.relation_of(992), Some(Relation::RightAhead));
        assert!(compact.is_clean(), "{compact:?}");
        // As a JSON-schema grammar may write it: every tuple on a line of
        // its own, the list's brackets on lines of their own.
        let pretty = parse(
            "{\n  \"Action\": \"Slower\",\n  \"Relation\": [\n    [659, 992, \"Right\"],\n    [659, 712, \"Ahead\"]\n  ]\n}",
        );
        assert_eq!(pretty.action, Ok(Action::Slower));
        assert_eq!(pretty.relation_of(992), Some(Relation::Right));
        assert_eq!(pretty.relation_of(712), Some(Relation::Ahead));
        assert!(pretty.is_clean(), "{pretty:?}");
        // A quote alone before the colon is no label without the word.
        let not_a_label = parse(r#"{"reaction": "Faster"}"#);
        assert_eq!(not_a_label.action, Err(FieldError::MissingField));
    }

    #[test]
    fn bad_tuples_are_dropped_and_the_rest_kept() {
        let r = parse(
            "Action: IDLE\nRelation: [(659, 992, Ahead), (659, 992, Back), (659, 5, Left), (659, 712, Left), (659, 712, Left), (659, 712\n",
        );
        assert_eq!(r.relation_of(712), Some(Relation::Left));
        assert_eq!(r.relation_of(992), None);
        assert_eq!(
            errors(&r),
            [
                TupleError::UnknownVehicle,
                TupleError::Malformed,
                TupleError::Conflicting
            ]
        );
    }

    #[test]
    fn reply_bounds() {
        let cfg = ParseConfig { max_reply_bytes: 8 };
        assert_eq!(
            parse_reply::<4>(b"Action: Faster", EGO, &NEAR, &cfg),
            Err(ReplyError::TooLong)
        );
        assert_eq!(
            parse_reply::<4>(b" \n\t", EGO, &NEAR, &cfg),
            Err(ReplyError::Empty)
        );
    }

    #[test]
    fn capacity_overflow_is_reported() {
        let near: [VehicleId; 3] = [1, 2, 3];
        let r = parse_reply::<2>(
            b"Action: IDLE\nRelation: (659,1,Ahead) (659,2,Back) (659,3,Left)",
            EGO,
            &near,
            &ParseConfig::default(),
        );
        let r = r.unwrap_or_else(|_| Reply {
            action: Err(FieldError::MissingField),
            relations: Err(FieldError::MissingField),
            issues: heapless::Vec::new(),
            issues_lost: 9,
        });
        assert_eq!(r.pairs().len(), 2);
        assert_eq!(r.issues.first().map(|i| i.error), Some(TupleError::TooMany));
    }
}
