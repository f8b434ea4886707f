//! What an OpenAI-compatible server accepts, found out with a few tiny
//! requests and kept for the rest of the process per endpoint and model
//! (`--constrain auto`, `docs/llm.md`):
//!
//! - a GBNF `grammar` field: the reply must be `ctrail-` and three digits,
//!   which no unconstrained model writes by chance; asked with `n = 2`, so
//!   the answer also says whether the server honours `n`;
//! - a JSON schema in `response_format`, in OpenAI's spelling and then in
//!   llama-cpp-python's: the reply must be `{"ctrail": 4711}`.
//!
//! A server that refuses a field (HTTP 4xx/5xx) or ignores it (the reply
//! is not of the forced shape) does not take it. A server that cannot be
//! reached is not cached: the next back-end asks again.

use super::LlmFault;
use super::constrain::SchemaField;
use super::openai::send_fault;
use reqwest::header::{AUTHORIZATION, CONTENT_TYPE, HeaderValue};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::sync::{Mutex, PoisonError};
use std::time::Duration;

/// The grammar of the probe.
const PROBE_GRAMMAR: &str = "root ::= \"ctrail-\" [0-9] [0-9] [0-9]";
/// The value the JSON probe forces.
const PROBE_VALUE: u64 = 4711;
/// The probe's question (any will do: the constraint decides the answer).
const PROBE_PROMPT: &str = "Write a short greeting.";

/// What a server was found to accept.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Capabilities {
    /// It applies a GBNF `grammar` field.
    pub grammar: bool,
    /// The `response_format` spelling it applies a JSON schema in, if any
    /// was asked about and one works.
    pub schema: Option<SchemaField>,
    /// Whether `n = 2` gave two choices (`None`: not asked).
    pub honours_n: Option<bool>,
}

/// What to find out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Question {
    /// The grammar first; the schema only if the grammar is refused.
    Any,
    /// The schema only (and `n`).
    Schema,
}

type Key = (String, String, Question);

static PROBED: Mutex<BTreeMap<Key, Capabilities>> = Mutex::new(BTreeMap::new());

/// What one endpoint talks to.
pub struct Target<'a> {
    /// The HTTP client.
    pub client: &'a reqwest::Client,
    /// `…/chat/completions`.
    pub endpoint: &'a reqwest::Url,
    /// The bearer token, if any.
    pub auth: Option<&'a HeaderValue>,
    /// The model name.
    pub model: &'a str,
    /// Longest one probe request may take.
    pub timeout: Duration,
}

/// The capabilities of `target`, from the process's cache or probed now.
///
/// # Errors
/// The server could not be reached or timed out (nothing is cached then).
pub async fn capabilities(
    target: &Target<'_>,
    question: Question,
) -> Result<Capabilities, LlmFault> {
    let key: Key = (
        target.endpoint.as_str().to_owned(),
        target.model.to_owned(),
        question,
    );
    if let Some(known) = PROBED
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .get(&key)
    {
        return Ok(*known);
    }
    let mut found = Capabilities::default();
    if question == Question::Any {
        let (grammar, honours_n) = probe_grammar(target).await?;
        found.grammar = grammar;
        found.honours_n = honours_n;
    }
    if !found.grammar {
        for field in [SchemaField::JsonSchema, SchemaField::JsonObject] {
            let (works, honours_n) = probe_schema(target, field).await?;
            found.honours_n = found.honours_n.or(honours_n);
            if works {
                found.schema = Some(field);
                break;
            }
        }
    }
    PROBED
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .insert(key, found);
    Ok(found)
}

async fn probe_grammar(target: &Target<'_>) -> Result<(bool, Option<bool>), LlmFault> {
    let body = probe_body(target.model, "grammar", json!(PROBE_GRAMMAR));
    let Some(texts) = ask(target, &body).await? else {
        return Ok((false, None));
    };
    let forced = |t: &String| {
        let t = t.trim();
        t.len() == 10 && t.starts_with("ctrail-") && t.bytes().skip(7).all(|b| b.is_ascii_digit())
    };
    Ok((
        !texts.is_empty() && texts.iter().all(forced),
        Some(texts.len() >= 2),
    ))
}

async fn probe_schema(
    target: &Target<'_>,
    field: SchemaField,
) -> Result<(bool, Option<bool>), LlmFault> {
    let schema = json!({
        "type": "object",
        "properties": {"ctrail": {"type": "integer", "enum": [PROBE_VALUE]}},
        "required": ["ctrail"],
        "additionalProperties": false,
    });
    let body = probe_body(
        target.model,
        "response_format",
        field.response_format(&schema),
    );
    let Some(texts) = ask(target, &body).await? else {
        return Ok((false, None));
    };
    let forced = |t: &String| {
        serde_json::from_str::<Value>(t.trim())
            .is_ok_and(|v| v.get("ctrail").and_then(Value::as_u64) == Some(PROBE_VALUE))
    };
    Ok((
        !texts.is_empty() && texts.iter().all(forced),
        Some(texts.len() >= 2),
    ))
}

/// A probe request with the constraint `field: value`.
fn probe_body(model: &str, field: &str, value: Value) -> Value {
    let mut body = serde_json::Map::new();
    body.insert("model".into(), json!(model));
    body.insert(
        "messages".into(),
        json!([{"role": "user", "content": PROBE_PROMPT}]),
    );
    body.insert("n".into(), json!(2));
    body.insert("temperature".into(), json!(0.0));
    body.insert("max_tokens".into(), json!(16));
    body.insert(field.into(), value);
    Value::Object(body)
}

/// The choices' texts, or `None` when the server refused the request.
async fn ask(target: &Target<'_>, body: &Value) -> Result<Option<Vec<String>>, LlmFault> {
    let mut request = target
        .client
        .post(target.endpoint.clone())
        .header(CONTENT_TYPE, "application/json")
        .timeout(target.timeout)
        .json(body);
    if let Some(auth) = target.auth {
        request = request.header(AUTHORIZATION, auth.clone());
    }
    let response = request.send().await.map_err(|e| send_fault(&e))?;
    if !response.status().is_success() {
        return Ok(None);
    }
    let bytes = response.bytes().await.map_err(|e| send_fault(&e))?;
    let Ok(reply) = serde_json::from_slice::<Value>(&bytes) else {
        return Ok(None);
    };
    let texts = reply
        .get("choices")
        .and_then(Value::as_array)
        .map(|choices| {
            choices
                .iter()
                .filter_map(|c| {
                    c.pointer("/message/content")
                        .or_else(|| c.get("text"))
                        .and_then(Value::as_str)
                        .map(str::to_owned)
                })
                .collect()
        })
        .unwrap_or_default();
    Ok(Some(texts))
}
