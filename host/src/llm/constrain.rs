//! Constrained decoding: the shape every reply to one prompt must have,
//! written as a GBNF grammar (llama.cpp's `grammar` field) and as an
//! equivalent JSON schema (`response_format`), both generated from the
//! prompt's own content, so that a model can only write a legal action of
//! the scene and relation tuples that name the ego and this scene's
//! vehicles (`docs/llm.md`, "Constrained decoding").
//!
//! - The text form (GBNF) is the paper's response format, which the parser
//!   reads as ever: `Action: Faster\nRelation: [(659, 992, Ahead), …]`.
//! - The JSON form is `{"Action": "Faster", "Relation": [[659, 992,
//!   "Ahead"], …]}`; the parser reads it too (`docs/fixtures.md`, rule 3).
//!
//! The grammar lists each neighbour at most once, in the prompt's order, and
//! at least one of them (a reply with no pair says nothing about the scene).
//! JSON Schema has no way to say "distinct first elements", so the schema
//! bounds the list at one tuple per neighbour instead; a repeated vehicle is
//! then the parser's `conflicting_relation` or a harmless duplicate.

use crate::prompt::offered_actions;
use ctrail_core::config::Profile;
use ctrail_core::observation::Observation;
use ctrail_core::{Action, Relation, VehicleId};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::fmt::Write;

/// Which constraint the HTTP back-end sends (`--constrain`, `[openai]
/// constrain` in the file).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ConstrainMode {
    /// Probe the server once (per URL and model, cached for the process)
    /// and use the grammar if it takes one, else the JSON schema, else
    /// nothing (with a one-line notice). The `ctrail` profile's default.
    #[default]
    Auto,
    /// A GBNF grammar in a top-level `grammar` field (llama.cpp's servers).
    Grammar,
    /// A JSON schema in `response_format` (OpenAI-compatible servers).
    JsonSchema,
    /// No constraint: the paper's setting and the `paper` profile's default.
    Off,
}

impl ConstrainMode {
    /// The default of a profile: `auto` for `ctrail`, `off` (the paper's
    /// unconstrained prompt) for `paper`.
    #[must_use]
    pub const fn for_profile(profile: Profile) -> Self {
        match profile {
            Profile::Ctrail => ConstrainMode::Auto,
            Profile::Paper => ConstrainMode::Off,
        }
    }

    /// The name used on the command line and in logs.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            ConstrainMode::Auto => "auto",
            ConstrainMode::Grammar => "grammar",
            ConstrainMode::JsonSchema => "json-schema",
            ConstrainMode::Off => "off",
        }
    }
}

/// The constraint actually sent, once `auto` is resolved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Constraint {
    /// Unconstrained.
    Off,
    /// `"grammar": "<GBNF>"`.
    Grammar,
    /// `"response_format"` with the schema, in the spelling the server takes.
    JsonSchema(SchemaField),
}

impl Constraint {
    /// `off`, `grammar`, `json-schema` or `json-object` (the run log's word).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Constraint::Off => "off",
            Constraint::Grammar => "grammar",
            Constraint::JsonSchema(SchemaField::JsonSchema) => "json-schema",
            Constraint::JsonSchema(SchemaField::JsonObject) => "json-object",
        }
    }
}

/// How a server wants a JSON schema in `response_format`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SchemaField {
    /// OpenAI's `{"type": "json_schema", "json_schema": {"name", "schema",
    /// "strict"}}` (OpenAI, vLLM, llama.cpp's C++ server).
    JsonSchema,
    /// `{"type": "json_object", "schema": …}`: llama-cpp-python's server,
    /// which answers HTTP 500 to the other spelling.
    JsonObject,
}

impl SchemaField {
    /// The `response_format` value carrying `schema`.
    #[must_use]
    pub fn response_format(self, schema: &Value) -> Value {
        match self {
            SchemaField::JsonSchema => json!({
                "type": "json_schema",
                "json_schema": {"name": "ctrail_reply", "schema": schema, "strict": true},
            }),
            SchemaField::JsonObject => json!({"type": "json_object", "schema": schema}),
        }
    }
}

/// What a reply to one prompt may say: the ego, the neighbours in prompt
/// order and the scene's legal actions in the prompt's order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReplyShape {
    ego: VehicleId,
    neighbours: Vec<VehicleId>,
    actions: Vec<Action>,
}

/// Longest relation name (`RightAhead`, `RightBack`), in bytes.
fn longest_relation() -> usize {
    Relation::ALL
        .iter()
        .map(|r| r.name().len())
        .max()
        .unwrap_or(0)
}

impl ReplyShape {
    /// The shape of a reply to the prompt built from `observation`
    /// ([`crate::prompt::commonsense_prompt`]).
    #[must_use]
    pub fn of<const N: usize>(observation: &Observation<N>) -> Self {
        let mut neighbours: Vec<VehicleId> = Vec::new();
        for n in &observation.neighbours {
            // A duplicated id would make the grammar ambiguous, not wrong.
            if n.id != observation.ego.id && !neighbours.contains(&n.id) {
                neighbours.push(n.id);
            }
        }
        ReplyShape {
            ego: observation.ego.id,
            neighbours,
            actions: offered_actions(observation.road.scenario),
        }
    }

    /// The GBNF grammar of the text form.
    #[must_use]
    pub fn gbnf(&self) -> String {
        let mut g = String::with_capacity(256 + 48 * self.neighbours.len());
        g.push_str("root ::= \"Action: \" action \"\\nRelation: [\" list \"]\"\n");
        g.push_str("action ::= ");
        push_alternatives(&mut g, self.actions.iter().map(|a| a.prompt_name()));
        g.push_str("\nrel ::= ");
        push_alternatives(&mut g, Relation::ALL.iter().map(|r| r.name()));
        g.push('\n');
        let n = self.neighbours.len();
        if n == 0 {
            g.push_str("list ::= \"\"\n");
            return g;
        }
        // `from-k`: a non-empty ordered choice of the neighbours k.. ;
        // `t-k`: neighbour k's tuple, then optionally more from k+1 on.
        g.push_str("list ::= from-0\n");
        for (k, id) in self.neighbours.iter().enumerate() {
            if k + 1 < n {
                let _ = writeln!(g, "from-{k} ::= t-{k} | from-{}", k + 1);
                let _ = writeln!(
                    g,
                    "t-{k} ::= \"({}, {id}, \" rel \")\" (\", \" from-{})?",
                    self.ego,
                    k + 1
                );
            } else {
                let _ = writeln!(g, "from-{k} ::= t-{k}");
                let _ = writeln!(g, "t-{k} ::= \"({}, {id}, \" rel \")\"", self.ego);
            }
        }
        g
    }

    /// The JSON schema of the JSON form.
    #[must_use]
    pub fn json_schema(&self) -> Value {
        let actions: Vec<&str> = self.actions.iter().map(|a| a.prompt_name()).collect();
        let relations: Vec<&str> = Relation::ALL.iter().map(|r| r.name()).collect();
        let tuple = json!({
            "type": "array",
            "prefixItems": [
                {"const": self.ego},
                {"enum": self.neighbours},
                {"type": "string", "enum": relations},
            ],
            "items": false,
            "minItems": 3,
            "maxItems": 3,
        });
        let list = if self.neighbours.is_empty() {
            json!({"type": "array", "maxItems": 0})
        } else {
            json!({
                "type": "array",
                "items": tuple,
                "minItems": 1,
                "maxItems": self.neighbours.len(),
            })
        };
        json!({
            "type": "object",
            "properties": {
                "Action": {"type": "string", "enum": actions},
                "Relation": list,
            },
            "required": ["Action", "Relation"],
            "additionalProperties": false,
        })
    }

    /// The longest reply the constraint allows, in tokens, for
    /// `max_tokens`: no token is shorter than a byte, so the longest reply
    /// in bytes bounds it (a reply is never cut short by `max_tokens`).
    /// The JSON form counts one space after each `,` and `:` and two bytes
    /// of line break and indent per tuple, more than a schema grammar's
    /// optional white space is ever used for.
    #[must_use]
    pub fn max_tokens(&self, constraint: Constraint) -> Option<u32> {
        let action = self
            .actions
            .iter()
            .map(|a| a.prompt_name().len())
            .max()
            .unwrap_or(0);
        let ego = digits(self.ego);
        let tuples: usize = self
            .neighbours
            .iter()
            // `(ego, id, Relation)` / `[ego, id, "Relation"]` and `, `.
            .map(|&id| ego + digits(id) + longest_relation() + 8)
            .sum();
        let bytes = match constraint {
            Constraint::Off => return None,
            // `Action: X\nRelation: [` … `]`
            Constraint::Grammar => 8 + action + 12 + tuples + 1,
            // `{"Action": "X", "Relation": [` … `]}`
            Constraint::JsonSchema(_) => {
                13 + action + 16 + tuples + 2 * self.neighbours.len() + 2 + 4
            }
        };
        u32::try_from(bytes).ok()
    }
}

fn push_alternatives<'a>(g: &mut String, words: impl Iterator<Item = &'a str>) {
    for (k, w) in words.enumerate() {
        if k > 0 {
            g.push_str(" | ");
        }
        let _ = write!(g, "\"{w}\"");
    }
}

fn digits(id: VehicleId) -> usize {
    id.checked_ilog10().map_or(1, |d| d as usize + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prompt::paper_example;
    use ctrail_core::observation::Scenario;
    use ctrail_core::parse::{ParseConfig, Reply, parse_reply};

    fn parse(shape: &ReplyShape, text: &str) -> Reply {
        parse_reply(
            text.as_bytes(),
            shape.ego,
            &shape.neighbours,
            &ParseConfig::default(),
        )
        .unwrap()
    }

    #[test]
    fn the_grammar_of_the_papers_scene() {
        let shape = ReplyShape::of(&paper_example());
        let golden = r#"root ::= "Action: " action "\nRelation: [" list "]"
action ::= "IDLE" | "Turn-Right" | "Turn-Left" | "Faster" | "Slower"
rel ::= "Ahead" | "Back" | "Left" | "Right" | "LeftAhead" | "RightAhead" | "LeftBack" | "RightBack"
list ::= from-0
from-0 ::= t-0 | from-1
t-0 ::= "(659, 992, " rel ")" (", " from-1)?
from-1 ::= t-1
t-1 ::= "(659, 712, " rel ")"
"#;
        assert_eq!(shape.gbnf(), golden);
    }

    #[test]
    fn an_intersection_offers_three_actions_and_no_neighbour_an_empty_list() {
        let mut o = paper_example();
        o.road.scenario = Scenario::Intersection;
        o.neighbours.clear();
        let shape = ReplyShape::of(&o);
        let g = shape.gbnf();
        assert!(
            g.contains("action ::= \"IDLE\" | \"Faster\" | \"Slower\"\n"),
            "{g}"
        );
        assert!(g.ends_with("list ::= \"\"\n"), "{g}");
        let reply = parse(&shape, "Action: Slower\nRelation: []");
        assert!(reply.is_clean(), "{reply:?}");
        let schema = shape.json_schema();
        assert_eq!(
            schema["properties"]["Action"]["enum"],
            json!(["IDLE", "Faster", "Slower"])
        );
        assert_eq!(schema["properties"]["Relation"]["maxItems"], json!(0));
    }

    #[test]
    fn the_schema_names_this_scenes_vehicles() {
        let shape = ReplyShape::of(&paper_example());
        let s = shape.json_schema();
        let tuple = &s["properties"]["Relation"]["items"]["prefixItems"];
        assert_eq!(tuple[0], json!({"const": 659}));
        assert_eq!(tuple[1], json!({"enum": [992, 712]}));
        assert_eq!(s["properties"]["Relation"]["maxItems"], json!(2));
        assert_eq!(s["required"], json!(["Action", "Relation"]));
    }

    #[test]
    fn the_longest_replies_parse_clean_and_fit_max_tokens() {
        let shape = ReplyShape::of(&paper_example());
        let text = "Action: Turn-Right\nRelation: [(659, 992, RightAhead), (659, 712, RightAhead)]";
        let r = parse(&shape, text);
        assert!(r.is_clean(), "{r:?}");
        let bound = shape.max_tokens(Constraint::Grammar).unwrap() as usize;
        assert!(text.len() <= bound && bound <= text.len() + 2, "{bound}");
        let json = r#"{"Action": "Turn-Right", "Relation": [[659, 992, "RightAhead"], [659, 712, "RightAhead"]]}"#;
        let r = parse(&shape, json);
        assert!(r.is_clean(), "{r:?}");
        let bound = shape
            .max_tokens(Constraint::JsonSchema(SchemaField::JsonObject))
            .unwrap() as usize;
        assert!(json.len() <= bound, "{} > {bound}", json.len());
        assert_eq!(shape.max_tokens(Constraint::Off), None);
    }

    #[test]
    fn both_spellings_of_response_format() {
        let schema = json!({"type": "object"});
        let standard = SchemaField::JsonSchema.response_format(&schema);
        assert_eq!(standard["type"], "json_schema");
        assert_eq!(standard["json_schema"]["schema"], schema);
        let llama = SchemaField::JsonObject.response_format(&schema);
        assert_eq!(llama, json!({"type": "json_object", "schema": schema}));
    }
}
