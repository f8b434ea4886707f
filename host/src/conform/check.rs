//! Reading a fixture's fields and comparing results, with failures that
//! name the file and the field.

use serde_json::{Map, Value};
use std::fmt;
use std::path::{Path, PathBuf};

/// Default absolute tolerance of SPEC §10.
pub const DEFAULT_TOLERANCE: f64 = 1e-5;

/// One field of one fixture that did not match (or could not be checked).
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// The fixture file.
    pub file: PathBuf,
    /// The field, as a path (`expected.per_vehicle[2]`), or `-` for the file.
    pub field: String,
    /// What the fixture expected (or the problem found).
    pub expected: String,
    /// What the core computed.
    pub got: String,
}

impl Failure {
    /// A failure of the file as a whole.
    #[must_use]
    pub fn file(file: &Path, problem: String) -> Self {
        Failure {
            file: file.to_owned(),
            field: "-".to_owned(),
            expected: problem,
            got: String::new(),
        }
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.got.is_empty() {
            write!(
                f,
                "FAIL {} {}: {}",
                self.file.display(),
                self.field,
                self.expected
            )
        } else {
            write!(
                f,
                "FAIL {} {}: expected {}, got {}",
                self.file.display(),
                self.field,
                self.expected,
                self.got
            )
        }
    }
}

/// A malformed input: which field, and what is wrong with it.
#[derive(Debug)]
pub struct Malformed {
    pub field: String,
    pub problem: String,
}

pub type Read<T> = Result<T, Malformed>;

pub fn malformed<T>(field: &str, problem: impl Into<String>) -> Read<T> {
    Err(Malformed {
        field: field.to_owned(),
        problem: problem.into(),
    })
}

/// Typed access to an object's fields, with the field path for messages.
pub struct Fields<'a> {
    pub path: String,
    pub map: Option<&'a Map<String, Value>>,
}

impl<'a> Fields<'a> {
    pub fn of(path: &str, value: Option<&'a Value>) -> Self {
        Fields {
            path: path.to_owned(),
            map: value.and_then(Value::as_object),
        }
    }

    pub fn name(&self, key: &str) -> String {
        format!("{}.{key}", self.path)
    }

    pub fn get(&self, key: &str) -> Option<&'a Value> {
        self.map.and_then(|m| m.get(key))
    }

    pub fn required(&self, key: &str) -> Read<&'a Value> {
        match self.get(key) {
            Some(v) => Ok(v),
            None => malformed(&self.name(key), "missing"),
        }
    }

    pub fn f32(&self, key: &str) -> Read<f32> {
        number(&self.name(key), self.required(key)?)
    }

    /// A parameter: its value, or `default` when absent.
    pub fn f32_or(&self, key: &str, default: f32) -> Read<f32> {
        match self.get(key) {
            None | Some(Value::Null) => Ok(default),
            Some(v) => number(&self.name(key), v),
        }
    }

    pub fn i64(&self, key: &str) -> Read<i64> {
        integer(&self.name(key), self.required(key)?)
    }

    pub fn bool(&self, key: &str) -> Read<bool> {
        match self.required(key)? {
            Value::Bool(b) => Ok(*b),
            _ => malformed(&self.name(key), "not a boolean"),
        }
    }

    pub fn str(&self, key: &str) -> Read<&'a str> {
        match self.required(key)? {
            Value::String(s) => Ok(s),
            _ => malformed(&self.name(key), "not a string"),
        }
    }

    pub fn array(&self, key: &str) -> Read<&'a Vec<Value>> {
        match self.required(key)? {
            Value::Array(a) => Ok(a),
            _ => malformed(&self.name(key), "not a list"),
        }
    }

    pub fn object(&self, key: &str) -> Read<Fields<'a>> {
        let v = self.required(key)?;
        if v.is_object() {
            Ok(Fields::of(&self.name(key), Some(v)))
        } else {
            malformed(&self.name(key), "not an object")
        }
    }

    pub fn f32_list(&self, key: &str) -> Read<Vec<f32>> {
        let name = self.name(key);
        self.array(key)?
            .iter()
            .enumerate()
            .map(|(i, v)| number(&format!("{name}[{i}]"), v))
            .collect()
    }
}

pub fn number(field: &str, v: &Value) -> Read<f32> {
    match v.as_f64() {
        Some(x) => Ok(x as f32),
        None => malformed(field, "not a number"),
    }
}

pub fn integer(field: &str, v: &Value) -> Read<i64> {
    if let Some(i) = v.as_i64() {
        return Ok(i);
    }
    match v.as_f64() {
        Some(x) if x.fract() == 0.0 && x.abs() < 9.0e15 => Ok(x as i64),
        _ => malformed(field, "not an integer"),
    }
}

/// Compares computed values with a fixture's `expected`, collecting failures.
pub struct Checker<'a> {
    pub file: &'a Path,
    pub tolerance: f64,
    pub expected: Fields<'a>,
    pub failures: Vec<Failure>,
    checked: Vec<&'static str>,
}

impl<'a> Checker<'a> {
    pub fn new(file: &'a Path, fixture: &'a Value) -> Read<Self> {
        let tolerance = match fixture.get("tolerance") {
            None | Some(Value::Null) => DEFAULT_TOLERANCE,
            Some(v) => match v.as_f64() {
                Some(t) if t >= 0.0 && t.is_finite() => t,
                _ => return malformed("tolerance", "not a non-negative number"),
            },
        };
        let expected = fixture.get("expected");
        if !expected.is_some_and(Value::is_object) {
            return malformed("expected", "missing or not an object");
        }
        Ok(Checker {
            file,
            tolerance,
            expected: Fields::of("expected", expected),
            failures: Vec::new(),
            checked: Vec::new(),
        })
    }

    fn fail(&mut self, field: String, expected: String, got: String) {
        self.failures.push(Failure {
            file: self.file.to_owned(),
            field,
            expected,
            got,
        });
    }

    /// The expected value of `key`, if the fixture gives one; marks it as checked.
    pub fn take(&mut self, key: &'static str) -> Option<&'a Value> {
        self.checked.push(key);
        self.expected.get(key)
    }

    pub fn number(&mut self, key: &'static str, got: Result<f32, String>) {
        let Some(want) = self.take(key) else { return };
        self.number_at(self.expected.name(key), want, got);
    }

    fn number_at(&mut self, field: String, want: &Value, got: Result<f32, String>) {
        let Some(w) = want.as_f64() else {
            return self.fail(
                field,
                format!("a number (fixture has {want})"),
                String::new(),
            );
        };
        match got {
            Ok(g) if (f64::from(g) - w).abs() <= self.tolerance => {}
            Ok(g) => self.fail(
                field,
                format!("{w}"),
                format!(
                    "{g} (|diff| {:.3e} > {:.0e})",
                    (f64::from(g) - w).abs(),
                    self.tolerance
                ),
            ),
            Err(e) => self.fail(field, format!("{w}"), format!("error: {e}")),
        }
    }

    pub fn numbers(&mut self, key: &'static str, got: Result<Vec<f32>, String>) {
        let Some(want) = self.take(key) else { return };
        let field = self.expected.name(key);
        let Some(want) = want.as_array() else {
            return self.fail(field, "a list".to_owned(), String::new());
        };
        match got {
            Err(e) => self.fail(
                field,
                format!("{} values", want.len()),
                format!("error: {e}"),
            ),
            Ok(got) if got.len() != want.len() => self.fail(
                field,
                format!("{} values", want.len()),
                format!("{} values", got.len()),
            ),
            Ok(got) => {
                for (i, (w, g)) in want.iter().zip(got).enumerate() {
                    self.number_at(format!("{field}[{i}]"), w, Ok(g));
                }
            }
        }
    }

    /// Compares exactly (names, booleans, ids, lists of them), as JSON.
    pub fn exact(&mut self, key: &'static str, got: Result<Value, String>) {
        let Some(want) = self.take(key) else { return };
        let field = self.expected.name(key);
        match got {
            Ok(g) if &g == want => {}
            Ok(g) => self.fail(field, want.to_string(), g.to_string()),
            Err(e) => self.fail(field, want.to_string(), format!("error: {e}")),
        }
    }

    /// Compares a name through a parser, so any accepted spelling matches.
    pub fn named<T: PartialEq + fmt::Display>(
        &mut self,
        key: &'static str,
        got: Result<T, String>,
        parse: impl Fn(&str) -> Option<T>,
    ) {
        let Some(want) = self.take(key) else { return };
        let field = self.expected.name(key);
        let Some(w) = want.as_str().and_then(&parse) else {
            return self.fail(
                field,
                format!("a known name (fixture has {want})"),
                String::new(),
            );
        };
        match got {
            Ok(g) if g == w => {}
            Ok(g) => self.fail(field, w.to_string(), g.to_string()),
            Err(e) => self.fail(field, w.to_string(), format!("error: {e}")),
        }
    }

    /// Fails every `expected` key that no check took, then returns the failures.
    pub fn finish(mut self) -> Vec<Failure> {
        let unknown: Vec<String> = self
            .expected
            .map
            .map(|m| {
                m.keys()
                    .filter(|k| !self.checked.contains(&k.as_str()))
                    .cloned()
                    .collect()
            })
            .unwrap_or_default();
        for key in unknown {
            let field = self.expected.name(&key);
            self.fail(
                field,
                "a field this kind defines (the runner cannot check it)".to_owned(),
                String::new(),
            );
        }
        if self.expected.map.is_some_and(|m| m.is_empty()) {
            self.fail(
                "expected".to_owned(),
                "at least one field to check".to_owned(),
                String::new(),
            );
        }
        self.failures
    }
}
