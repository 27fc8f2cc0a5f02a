//! Reading a model's reply as real VLMs write it: reasoning blocks stripped, the one
//! balanced JSON value found (never sliced from the first `{` to the last `}`, never
//! "the first of two objects"), JSON5-style near misses read (trailing commas, single
//! quotes, Python literals, bare keys), and the value conformed to the prompt's
//! schema by lossless coercions only (enum case and separators, numeric and boolean
//! strings, integral floats, `[obj]` unwrapped, a bare list where the answer is one
//! list). A positional array in place of an object is rejected, as serde would
//! otherwise accept it.
//!
//! Everything here is pure (no I/O) and every failure is a sentence that tells the
//! model exactly what to fix.

use serde_json::{Map, Value};

/// Longest excerpt of a reply kept in an error.
pub const MAX_SNIPPET_CHARS: usize = 240;

/// Tags whose content is the model's reasoning, not its answer.
const REASONING_TAGS: [&str; 3] = ["think", "thinking", "reasoning"];

/// The reply decoded and conformed to `schema` (the prompt's answer schema).
pub fn decode(content: &str, schema: &Value) -> Result<Value, String> {
    let v = extract(content)?;
    let v = shape(v, schema)?;
    conform(v, schema, "")
}

/// An excerpt of `content` for error messages: the first characters, escaped.
pub fn snippet(content: &str) -> String {
    let t = content.trim();
    let mut s: String = t.chars().take(MAX_SNIPPET_CHARS).collect();
    if t.chars().nth(MAX_SNIPPET_CHARS).is_some() {
        s.push_str("...");
    }
    s
}

/// The model's words when the reply is a refusal sentence with no JSON in it
/// ("I'm sorry, but I can't help with that").
pub fn refusal_words(content: &str) -> Option<String> {
    let t = strip_reasoning(content);
    let t = t.trim();
    if t.is_empty() || t.contains('{') || t.contains('[') {
        return None;
    }
    let head: String = t
        .chars()
        .take(200)
        .collect::<String>()
        .to_lowercase()
        .replace('\u{2019}', "'");
    const OPENINGS: [&str; 12] = [
        "i'm sorry",
        "i am sorry",
        "sorry,",
        "i apologize",
        "i can't",
        "i cannot",
        "i can not",
        "i'm unable",
        "i am unable",
        "i won't",
        "i will not",
        "as an ai",
    ];
    OPENINGS
        .iter()
        .any(|o| head.contains(o))
        .then(|| snippet(t))
}

/// `content` without reasoning blocks (`<think>...</think>` and the like). A closing
/// tag with no opening drops everything before it (servers that eat the opening tag);
/// an opening tag never closed drops everything after it.
pub fn strip_reasoning(content: &str) -> String {
    let mut t = content.to_string();
    for tag in REASONING_TAGS {
        let open = format!("<{tag}>");
        let close = format!("</{tag}>");
        loop {
            let lower = t.to_ascii_lowercase();
            let o = lower.find(&open);
            let c = lower.find(&close);
            match (o, c) {
                (Some(o), Some(c)) if o < c => {
                    t.replace_range(o..c + close.len(), "");
                }
                (_, Some(c)) => {
                    t.replace_range(..c + close.len(), "");
                }
                (Some(o), None) => {
                    t.truncate(o);
                }
                (None, None) => break,
            }
        }
    }
    t
}

/// The one JSON value in a reply (an object, or a list of objects).
pub fn extract(content: &str) -> Result<Value, String> {
    let t = strip_reasoning(content);
    if t.trim().is_empty() {
        return Err(if content.trim().is_empty() {
            "the reply is empty".into()
        } else {
            "the reply holds only a reasoning block and no answer".into()
        });
    }
    let mut found: Vec<Value> = Vec::new();
    let mut first_error: Option<String> = None;
    for (a, b) in spans(&t)? {
        let text = &t[a..b];
        let parsed = serde_json::from_str::<Value>(text).or_else(|strict| {
            relaxed(text)
                .and_then(|r| serde_json::from_str::<Value>(&r).ok())
                .ok_or(strict)
        });
        match parsed {
            Ok(v) if is_answer_like(&v) => {
                if !found.contains(&v) {
                    found.push(v);
                }
            }
            Ok(_) => {}
            Err(e) => {
                first_error.get_or_insert_with(|| e.to_string());
            }
        }
    }
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(match first_error {
            Some(e) => format!("the JSON in the reply does not parse: {e}"),
            None => "the reply holds no JSON object".into(),
        }),
        n => Err(format!(
            "the reply holds {n} separate JSON values; answer with exactly one JSON object"
        )),
    }
}

/// An object, or a non-empty list of objects: what an answer can be. Lists of
/// scalars (`[2]` in a sentence) are prose, not answers.
fn is_answer_like(v: &Value) -> bool {
    match v {
        Value::Object(_) => true,
        Value::Array(items) => !items.is_empty() && items.iter().all(Value::is_object),
        _ => false,
    }
}

/// The byte ranges of the top-level balanced `{...}` / `[...]` spans of `t`.
fn spans(t: &str) -> Result<Vec<(usize, usize)>, String> {
    let b = t.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'{' | b'[' => match balanced_end(b, i) {
                Some(end) => {
                    out.push((i, end));
                    i = end;
                }
                None => {
                    let opens_object = b[i] == b'{'
                        || b[i + 1..]
                            .iter()
                            .find(|c| !c.is_ascii_whitespace())
                            .is_some_and(|c| *c == b'{');
                    if opens_object {
                        return Err("the JSON value in the reply is never closed (cut off?)".into());
                    }
                    i += 1;
                }
            },
            _ => i += 1,
        }
    }
    Ok(out)
}

/// The end (exclusive) of the balanced value opening at `start`, strings (double,
/// or single-quoted where a value may start) skipped.
fn balanced_end(b: &[u8], start: usize) -> Option<usize> {
    let mut stack: Vec<u8> = Vec::new();
    let mut quote: Option<u8> = None;
    let mut escaped = false;
    let mut prev_token = b' ';
    for (j, &c) in b.iter().enumerate().skip(start) {
        if let Some(q) = quote {
            if escaped {
                escaped = false;
            } else if c == b'\\' {
                escaped = true;
            } else if c == q {
                quote = None;
                prev_token = b'"';
            }
            continue;
        }
        match c {
            b'"' => quote = Some(b'"'),
            b'\'' if matches!(prev_token, b'{' | b'[' | b',' | b':') => quote = Some(b'\''),
            b'{' => stack.push(b'}'),
            b'[' => stack.push(b']'),
            b'}' | b']' => {
                if stack.pop() != Some(c) {
                    return None;
                }
                if stack.is_empty() {
                    return Some(j + 1);
                }
            }
            _ => {}
        }
        if !c.is_ascii_whitespace() {
            prev_token = c;
        }
    }
    None
}

/// A JSON5-ish text rewritten as JSON: single-quoted strings, `True` / `False` /
/// `None`, bare identifier keys and trailing commas. `None` when something else is
/// wrong with it.
pub fn relaxed(text: &str) -> Option<String> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len() + 8);
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        match c {
            '"' => {
                out.push('"');
                i += 1;
                while i < chars.len() {
                    let d = chars[i];
                    out.push(d);
                    i += 1;
                    if d == '\\' {
                        out.push(*chars.get(i)?);
                        i += 1;
                    } else if d == '"' {
                        break;
                    }
                }
            }
            '\'' => {
                out.push('"');
                i += 1;
                loop {
                    let d = *chars.get(i)?;
                    i += 1;
                    match d {
                        '\\' => {
                            let e = *chars.get(i)?;
                            i += 1;
                            if e == '\'' {
                                out.push('\'');
                            } else {
                                out.push('\\');
                                out.push(e);
                            }
                        }
                        '"' => out.push_str("\\\""),
                        '\'' => break,
                        _ => out.push(d),
                    }
                }
                out.push('"');
            }
            ',' => {
                let next = chars[i + 1..].iter().find(|c| !c.is_whitespace());
                if !matches!(next, Some('}') | Some(']')) {
                    out.push(',');
                }
                i += 1;
            }
            c if c.is_alphabetic() || c == '_' => {
                let in_number = out
                    .chars()
                    .last()
                    .is_some_and(|p| p.is_ascii_digit() || p == '.');
                let start = i;
                while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                    i += 1;
                }
                let word: String = chars[start..i].iter().collect();
                if in_number {
                    out.push_str(&word);
                    continue;
                }
                match word.as_str() {
                    "true" | "True" => out.push_str("true"),
                    "false" | "False" => out.push_str("false"),
                    "null" | "None" => out.push_str("null"),
                    _ => {
                        let next = chars[i..].iter().find(|c| !c.is_whitespace());
                        if next != Some(&':') {
                            return None;
                        }
                        out.push('"');
                        out.push_str(&word);
                        out.push('"');
                    }
                }
            }
            _ => {
                out.push(c);
                i += 1;
            }
        }
    }
    Some(out)
}

/// The answer's top level as the schema wants it: `[obj]` unwrapped; a bare list
/// wrapped when the answer is one list (`{"ranked": [...]}`).
pub fn shape(v: Value, schema: &Value) -> Result<Value, String> {
    let list_key = single_list_key(schema);
    match v {
        Value::Array(mut items) => {
            let holds_answer = |o: &Value| match &list_key {
                Some(k) => o.get(k).is_some(),
                None => true,
            };
            if items.len() == 1 && items[0].is_object() && holds_answer(&items[0]) {
                return Ok(items.remove(0));
            }
            match list_key {
                Some(k) => {
                    let mut m = Map::new();
                    m.insert(k, Value::Array(items));
                    Ok(Value::Object(m))
                }
                None => Err(format!(
                    "the answer must be one JSON object, not a list of {} values",
                    items.len()
                )),
            }
        }
        other => Ok(other),
    }
}

/// The key of an answer that is one list (`sub_goals`, `ranked`).
fn single_list_key(schema: &Value) -> Option<String> {
    let required = schema.get("required")?.as_array()?;
    let [key] = required.as_slice() else {
        return None;
    };
    let key = key.as_str()?;
    let prop = schema.get("properties")?.get(key)?;
    (prop.get("type")?.as_str()? == "array").then(|| key.to_string())
}

fn kind_of(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

fn at(path: &str) -> &str {
    if path.is_empty() { "the answer" } else { path }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// Letters and digits only, lower-cased: `Room_Enter`, `ROOM-ENTER` and `roomEnter`
/// all become `roomenter`.
fn enum_key(s: &str) -> String {
    s.chars()
        .filter(|c| c.is_alphanumeric())
        .flat_map(char::to_lowercase)
        .collect()
}

/// `v` conformed to `schema` by lossless coercions; keys the schema does not name
/// are dropped. Bounds are left to the validators.
pub fn conform(v: Value, schema: &Value, path: &str) -> Result<Value, String> {
    if let Some(branches) = schema.get("anyOf").and_then(Value::as_array) {
        let nullable = branches
            .iter()
            .any(|b| b.get("type").and_then(Value::as_str) == Some("null"));
        if nullable && is_null_like(&v) {
            return Ok(Value::Null);
        }
        let mut last = format!("`{}` has the wrong shape", at(path));
        for b in branches
            .iter()
            .filter(|b| b.get("type").and_then(Value::as_str) != Some("null"))
        {
            match conform(v.clone(), b, path) {
                Ok(x) => return Ok(x),
                Err(e) => last = e,
            }
        }
        return Err(last);
    }
    let types: Vec<&str> = match schema.get("type") {
        Some(Value::String(s)) => vec![s.as_str()],
        Some(Value::Array(a)) => a.iter().filter_map(Value::as_str).collect(),
        _ => return Ok(v),
    };
    if types.contains(&"null") && is_null_like(&v) {
        return Ok(Value::Null);
    }
    let main = types
        .iter()
        .copied()
        .find(|t| *t != "null")
        .unwrap_or("null");
    let wrong = |want: &str, v: &Value| {
        format!(
            "`{}` must be {want}, not {} ({})",
            at(path),
            kind_of(v),
            snippet(&v.to_string())
        )
    };
    match main {
        "object" => {
            let Value::Object(mut m) = v else {
                return Err(wrong("a JSON object with named keys", &v));
            };
            let mut out = Map::new();
            if let Some(props) = schema.get("properties").and_then(Value::as_object) {
                for (k, sub) in props {
                    if let Some(x) = m.remove(k) {
                        out.insert(k.clone(), conform(x, sub, &join(path, k))?);
                    }
                }
            }
            Ok(Value::Object(out))
        }
        "array" => {
            let Value::Array(items) = v else {
                return Err(wrong("a list", &v));
            };
            let item_schema = schema.get("items").cloned().unwrap_or(Value::Null);
            items
                .into_iter()
                .enumerate()
                .map(|(i, x)| conform(x, &item_schema, &format!("{path}[{i}]")))
                .collect::<Result<Vec<_>, _>>()
                .map(Value::Array)
        }
        "string" => {
            let Value::String(s) = &v else {
                return Err(wrong("a string", &v));
            };
            let Some(allowed) = schema.get("enum").and_then(Value::as_array) else {
                return Ok(v);
            };
            let key = enum_key(s);
            allowed
                .iter()
                .find(|a| a.as_str().is_some_and(|a| enum_key(a) == key))
                .cloned()
                .ok_or_else(|| {
                    let names: Vec<&str> = allowed.iter().filter_map(Value::as_str).collect();
                    format!(
                        "`{}` is {s:?}, which is not one of {}",
                        at(path),
                        names.join(", ")
                    )
                })
        }
        "number" => match &v {
            Value::Number(_) => Ok(v),
            Value::String(s) => s
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .and_then(serde_json::Number::from_f64)
                .map(Value::Number)
                .ok_or_else(|| wrong("a number", &v)),
            _ => Err(wrong("a number", &v)),
        },
        "integer" => {
            let as_int = |x: f64| {
                (x.is_finite() && x.fract() == 0.0 && x.abs() < 9.0e15).then_some(x as i64)
            };
            let n = match &v {
                Value::Number(n) => n.as_i64().or_else(|| n.as_f64().and_then(as_int)),
                Value::String(s) => {
                    let s = s.trim();
                    s.parse::<i64>()
                        .ok()
                        .or_else(|| s.parse::<f64>().ok().and_then(as_int))
                }
                _ => None,
            };
            n.map(Value::from).ok_or_else(|| wrong("an integer", &v))
        }
        "boolean" => match &v {
            Value::Bool(_) => Ok(v),
            Value::String(s) if s.trim().eq_ignore_ascii_case("true") => Ok(Value::Bool(true)),
            Value::String(s) if s.trim().eq_ignore_ascii_case("false") => Ok(Value::Bool(false)),
            _ => Err(wrong("true or false", &v)),
        },
        "null" => match is_null_like(&v) {
            true => Ok(Value::Null),
            false => Err(wrong("null", &v)),
        },
        _ => Ok(v),
    }
}

fn is_null_like(v: &Value) -> bool {
    match v {
        Value::Null => true,
        Value::String(s) => matches!(s.trim().to_ascii_lowercase().as_str(), "" | "null" | "none"),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prompts::Prompt;
    use serde_json::json;

    fn verify(content: &str) -> Result<Value, String> {
        decode(content, &Prompt::VerifyProgress.schema())
    }

    fn rank(content: &str) -> Result<Value, String> {
        decode(content, &Prompt::RankViews.schema())
    }

    #[test]
    fn near_misses_decode_exactly() {
        let want = json!({"verdict": "commit", "rationale": "a sink {x}"});
        let cases = [
            r#"{"verdict": "commit", "rationale": "a sink {x}"}"#,
            "```json\n{\"verdict\": \"commit\", \"rationale\": \"a sink {x}\"}\n```",
            "Sure! Here it is:\n{\"rationale\": \"a sink {x}\", \"verdict\": \"commit\", \"confidence\": 0.9}\nHope this helps.",
            "<think>the format is {\"verdict\": ...} so {maybe}</think>\n{\"verdict\": \"commit\", \"rationale\": \"a sink {x}\"}",
            "reasoning without an opening tag {x}</think>{\"verdict\": \"commit\", \"rationale\": \"a sink {x}\"}",
            r#"{"verdict": "COMMIT", "rationale": "a sink {x}",}"#,
            r#"{'verdict': 'Commit', 'rationale': 'a sink {x}'}"#,
            r#"{verdict: "commit", rationale: "a sink {x}"}"#,
            r#"[{"verdict": "commit", "rationale": "a sink {x}"}]"#,
            "I looked at view [2] first.\n{\"verdict\": \"commit\", \"rationale\": \"a sink {x}\"}",
            "{\"verdict\": \"commit\", \"rationale\": \"a sink {x}\"}\n\n{\"verdict\": \"commit\", \"rationale\": \"a sink {x}\"}",
        ];
        for c in cases {
            assert_eq!(verify(c).as_ref(), Ok(&want), "{c}");
        }
    }

    #[test]
    fn coercions_are_lossless_and_follow_the_schema() {
        let got = decode(
            r#"{'sub_goals': [{'text': 'go', 'completion': 'Room_Enter', 'entities': [],
                'direction': 'SLIGHT-LEFT', 'relation': '', 'ordinal': 'None',
                'visual_query': 'kitchen', 'terminal': 'True'}]}"#,
            &Prompt::Decompose.schema(),
        )
        .expect("decodes");
        assert_eq!(got["sub_goals"][0]["completion"], "room_enter");
        assert_eq!(got["sub_goals"][0]["direction"], "slight_left");
        assert_eq!(got["sub_goals"][0]["ordinal"], Value::Null);
        assert_eq!(got["sub_goals"][0]["terminal"], true);
        let r = rank(r#"[{"view_index": "1", "score": "0.59", "reason": "x"}, {"view_index": 2.0, "score": 0.1, "reason": "y"}]"#)
            .expect("bare list");
        assert_eq!(
            r,
            json!({"ranked": [{"view_index": 1, "score": 0.59, "reason": "x"},
                              {"view_index": 2, "score": 0.1, "reason": "y"}]})
        );
        let p = decode(
            r#"{"best_index": "2", "target_point": {"x_px": "3.5", "y_px": 4}, "reason": ""}"#,
            &Prompt::RefineView.schema(),
        )
        .expect("refine");
        assert_eq!(p["target_point"], json!({"x_px": 3.5, "y_px": 4}));
    }

    #[test]
    fn what_cannot_be_read_losslessly_is_refused_with_the_reason() {
        let cases: &[(&str, &str)] = &[
            ("", "empty"),
            ("<think>hmm", "only a reasoning block"),
            ("no json here", "no JSON object"),
            (r#"{"verdict": "comm"#, "never closed"),
            (
                r#"{"verdict": "commit"} {"rationale": "x"}"#,
                "2 separate JSON values",
            ),
            (
                r#"{"verdict": "maybe", "rationale": "x"}"#,
                "not one of commit",
            ),
            (
                r#"{"verdict": "commit", "rationale": 5}"#,
                "`rationale` must be a string",
            ),
            (
                r#"[{"verdict": "commit"}, {"verdict": "wrong"}]"#,
                "not a list of 2",
            ),
            (
                r#"{"verdict": "commit", "rationale": x y}"#,
                "does not parse",
            ),
        ];
        for (c, want) in cases {
            let err = verify(c).expect_err(c);
            assert!(err.contains(want), "{c}: {err}");
        }
        // half a ranking in each of two objects: never the first one
        let err = rank(
            r#"{"ranked": [{"view_index": 1, "score": 0.9, "reason": ""}]}
{"ranked": [{"view_index": 0, "score": 0.5, "reason": ""}]}"#,
        )
        .expect_err("split");
        assert!(err.contains("2 separate"), "{err}");
        // the positional (sequence) form of a struct
        let err = rank(r#"{"ranked": [[1, 0.9, "left"]]}"#).expect_err("positional");
        assert!(err.contains("`ranked[0]` must be a JSON object"), "{err}");
        let err = decode(
            r#"{"sub_goals": [["go", "room_enter", [], "left", "", null, "", true]]}"#,
            &Prompt::Decompose.schema(),
        )
        .expect_err("positional");
        assert!(err.contains("sub_goals[0]"), "{err}");
        assert!(rank(r#"{"ranked": [{"view_index": 1.5, "score": 1, "reason": ""}]}"#).is_err());
    }

    #[test]
    fn refusals_are_told_apart_from_prose() {
        assert_eq!(
            refusal_words("I'm sorry, but I can\u{2019}t help with that."),
            Some("I'm sorry, but I can\u{2019}t help with that.".into())
        );
        assert!(refusal_words("Sorry, {\"verdict\": \"commit\"}").is_none());
        assert!(refusal_words("The kitchen is on the left.").is_none());
    }

    #[test]
    fn relaxed_keeps_strings_and_numbers_intact() {
        assert_eq!(
            relaxed(r#"{'a': "it's", 'b': 'say "hi"', c: 1e5, d: [True, None,],}"#).as_deref(),
            Some(r#"{"a": "it's", "b": "say \"hi\"", "c": 1e5, "d": [true, null]}"#)
        );
        assert_eq!(relaxed("{a: NaN}"), None);
    }
}
