//! Reply styles: how the emulator writes a correct answer the way one real model or
//! another would (fenced, with prose, with a reasoning block, enums in capitals,
//! numbers as strings, JSON5 near misses, a list around the object, two objects, a
//! positional array, a cut, a refusal, nothing). The answer is always navi-rules';
//! only its writing changes, so a sweep over backbones that differ by style alone
//! measures what each style costs.

use serde_json::{Value, json};

/// One way of writing an answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReplyStyle {
    /// Compact JSON, nothing else.
    Clean,
    /// In a ```json fence.
    Fenced,
    /// A sentence before and after the JSON.
    Prose,
    /// A `<think>` block quoting `{...}` before the answer.
    Think,
    /// Keys in reverse order plus keys the schema does not have.
    ExtraKeys,
    /// Enum values in capitals or `Title_Case` (`COMMIT`, `Room_Enter`).
    Case,
    /// Numbers and booleans as strings (`"0.59"`, `"false"`).
    Strings,
    /// A trailing comma after every last member.
    TrailingCommas,
    /// A Python dict repr (single quotes, `True`, `None`).
    Python,
    /// The object inside a one-element list.
    Listed,
    /// The answer's list alone where the answer is one list; otherwise `Listed`.
    BareList,
    /// Content as a list of two text parts.
    Parts,
    /// The answer split into two objects (half a ranking each).
    TwoObjects,
    /// Objects written as positional arrays of their values.
    Positional,
    /// A `<think>` block of about 1,500 tokens before the answer: cut at a
    /// 1,024-token budget, whole at 2,048.
    VerboseThink,
    /// About 1,500 tokens of `reasoning_content` before the answer (which counts
    /// against the budget): `content: null` when the budget runs out first.
    ReasoningContent,
    /// Reasoning that always outruns the budget (`finish_reason: length`).
    Truncated,
    /// A refusal sentence in the content.
    Refusal,
    /// `message.refusal` set and `content: null`.
    RefusalField,
    /// Empty content.
    Empty,
    /// Every other request of the model answered 429 with Retry-After (the others
    /// clean): a provider's rate limit, which retries absorb.
    RateLimited,
}

impl ReplyStyle {
    pub const ALL: [ReplyStyle; 21] = [
        ReplyStyle::Clean,
        ReplyStyle::Fenced,
        ReplyStyle::Prose,
        ReplyStyle::Think,
        ReplyStyle::ExtraKeys,
        ReplyStyle::Case,
        ReplyStyle::Strings,
        ReplyStyle::TrailingCommas,
        ReplyStyle::Python,
        ReplyStyle::Listed,
        ReplyStyle::BareList,
        ReplyStyle::Parts,
        ReplyStyle::TwoObjects,
        ReplyStyle::Positional,
        ReplyStyle::VerboseThink,
        ReplyStyle::ReasoningContent,
        ReplyStyle::Truncated,
        ReplyStyle::Refusal,
        ReplyStyle::RefusalField,
        ReplyStyle::Empty,
        ReplyStyle::RateLimited,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ReplyStyle::Clean => "clean",
            ReplyStyle::Fenced => "fenced",
            ReplyStyle::Prose => "prose",
            ReplyStyle::Think => "think",
            ReplyStyle::ExtraKeys => "extra_keys",
            ReplyStyle::Case => "case",
            ReplyStyle::Strings => "strings",
            ReplyStyle::TrailingCommas => "trailing_commas",
            ReplyStyle::Python => "python",
            ReplyStyle::Listed => "listed",
            ReplyStyle::BareList => "bare_list",
            ReplyStyle::Parts => "parts",
            ReplyStyle::TwoObjects => "two_objects",
            ReplyStyle::Positional => "positional",
            ReplyStyle::VerboseThink => "verbose_think",
            ReplyStyle::ReasoningContent => "reasoning_content",
            ReplyStyle::Truncated => "truncated",
            ReplyStyle::Refusal => "refusal",
            ReplyStyle::RefusalField => "refusal_field",
            ReplyStyle::Empty => "empty",
            ReplyStyle::RateLimited => "rate_limited",
        }
    }
}

impl ReplyStyle {
    /// What the style becomes under a request's `response_format` when the emulator
    /// honours it as a provider does: strict `json_schema` decoding can only write
    /// the schema (reasoning and refusals go to their own fields; a budget still
    /// cuts); `json_object` guarantees one syntactically valid object but not its
    /// contents (case, strings, extra keys, positional lists survive).
    pub fn under_format(self, format: Option<&str>) -> ReplyStyle {
        use ReplyStyle as S;
        match (format, self) {
            (Some("json_schema"), S::VerboseThink | S::ReasoningContent) => S::ReasoningContent,
            (Some("json_schema"), S::Refusal | S::RefusalField) => S::RefusalField,
            (Some("json_schema"), S::Truncated) => S::Truncated,
            (Some("json_schema"), _) => S::Clean,
            (
                Some("json_object"),
                S::Fenced
                | S::Prose
                | S::Think
                | S::TrailingCommas
                | S::Python
                | S::Listed
                | S::BareList
                | S::TwoObjects
                | S::Empty,
            ) => S::Clean,
            (Some("json_object"), S::VerboseThink) => S::ReasoningContent,
            (_, style) => style,
        }
    }
}

/// A style and whether it also holds on repair turns (`name!`); by default a model
/// told what was wrong answers cleanly.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct StyleSpec {
    pub style: ReplyStyle,
    pub persistent: bool,
    /// Only answers to this prompt (a prompt id prefix such as `verify_progress`)
    /// are written in the style (`refusal@verify_progress`); the others are clean.
    pub only: Option<String>,
}

impl Default for StyleSpec {
    fn default() -> Self {
        StyleSpec {
            style: ReplyStyle::Clean,
            persistent: false,
            only: None,
        }
    }
}

impl std::str::FromStr for StyleSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (s, only) = match s.trim().split_once('@') {
            Some((style, prompt)) if !prompt.trim().is_empty() => {
                (style.trim(), Some(prompt.trim().to_string()))
            }
            Some(_) => return Err(format!("{s:?}: a prompt name must follow '@'")),
            None => (s.trim(), None),
        };
        let (name, persistent) = match s.strip_suffix('!') {
            Some(n) => (n, true),
            None => (s, false),
        };
        let style = ReplyStyle::ALL
            .into_iter()
            .find(|st| st.name() == name)
            .ok_or_else(|| {
                let names: Vec<&str> = ReplyStyle::ALL.iter().map(|s| s.name()).collect();
                format!(
                    "unknown reply style {name:?} (known: {}; `!` after a name keeps it on repair turns)",
                    names.join(", ")
                )
            })?;
        Ok(StyleSpec {
            style,
            persistent,
            only,
        })
    }
}

impl std::fmt::Display for StyleSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let bang = if self.persistent { "!" } else { "" };
        write!(f, "{}{bang}", self.style.name())?;
        match &self.only {
            Some(p) => write!(f, "@{p}"),
            None => Ok(()),
        }
    }
}

/// A written answer: the message's content, refusal and reasoning fields.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// A string, a list of parts, or null.
    pub content: Value,
    pub refusal: Option<String>,
    pub reasoning: Option<String>,
}

impl Written {
    fn text(s: String) -> Self {
        Written {
            content: Value::String(s),
            refusal: None,
            reasoning: None,
        }
    }
}

/// Filler reasoning of about `tokens` tokens (4 characters each).
fn filler(tokens: usize) -> String {
    const LINE: &str = "Let me compare each view with the sub-goal once more. ";
    LINE.repeat(tokens * 4 / LINE.len() + 1)
}

/// Tokens of reasoning the verbose styles write.
pub const VERBOSE_TOKENS: usize = 1_500;

/// The answer `answer` (the JSON navi-rules gave) written in `style`. `list_key`
/// names the answer's one list when it has one (`sub_goals`, `ranked`).
pub fn write(
    style: ReplyStyle,
    answer: &Value,
    list_key: Option<&str>,
    max_tokens: u32,
) -> Written {
    let compact = answer.to_string();
    match style {
        ReplyStyle::Clean | ReplyStyle::RateLimited => Written::text(compact),
        ReplyStyle::Fenced => Written::text(format!(
            "```json\n{}\n```",
            serde_json::to_string_pretty(answer).unwrap_or(compact)
        )),
        ReplyStyle::Prose => Written::text(format!(
            "Here is my answer, based on the views I was given.\n\n{compact}\n\nI chose this because it fits the sub-goal best."
        )),
        ReplyStyle::Think => Written::text(format!(
            "<think>\nThe answer has to look like {{\"key\": value}}; the views are {{0, 1, 2}}. I will answer with one object.\n</think>\n{compact}"
        )),
        ReplyStyle::ExtraKeys => {
            let mut out = String::new();
            let with_extra = match answer {
                Value::Object(m) => {
                    let mut m = m.clone();
                    m.insert("confidence".into(), json!("high"));
                    m.insert("notes".into(), json!({"seen": ["views"]}));
                    Value::Object(m)
                }
                other => other.clone(),
            };
            render(&with_extra, Syntax::REVERSED, &mut out);
            Written::text(out)
        }
        ReplyStyle::Case => Written::text(recase(answer).to_string()),
        ReplyStyle::Strings => Written::text(stringify(answer).to_string()),
        ReplyStyle::TrailingCommas => {
            let mut out = String::new();
            render(answer, Syntax::TRAILING, &mut out);
            Written::text(out)
        }
        ReplyStyle::Python => {
            let mut out = String::new();
            render(answer, Syntax::PYTHON, &mut out);
            Written::text(out)
        }
        ReplyStyle::Listed => Written::text(format!("[{compact}]")),
        ReplyStyle::BareList => match list_key.and_then(|k| answer.get(k)) {
            Some(list) => Written::text(list.to_string()),
            None => Written::text(format!("[{compact}]")),
        },
        ReplyStyle::Parts => {
            let mut cut = compact.len() / 2;
            while !compact.is_char_boundary(cut) {
                cut -= 1;
            }
            Written {
                content: json!([{"type": "text", "text": &compact[..cut]},
                                {"type": "text", "text": &compact[cut..]}]),
                refusal: None,
                reasoning: None,
            }
        }
        ReplyStyle::TwoObjects => {
            let (a, b) = split(answer, list_key);
            Written::text(format!("{a}\n{b}"))
        }
        ReplyStyle::Positional => Written::text(positional(answer, list_key).to_string()),
        ReplyStyle::VerboseThink => Written::text(format!(
            "<think>\n{}\n</think>\n{compact}",
            filler(VERBOSE_TOKENS)
        )),
        ReplyStyle::ReasoningContent => Written {
            content: Value::String(compact),
            refusal: None,
            reasoning: Some(filler(VERBOSE_TOKENS)),
        },
        ReplyStyle::Truncated => Written::text(format!(
            "<think>\n{}\n</think>\n{compact}",
            filler(max_tokens as usize * 2 + 64)
        )),
        ReplyStyle::Refusal => Written::text(
            "I'm sorry, but I can't help with identifying places in these images.".into(),
        ),
        ReplyStyle::RefusalField => Written {
            content: Value::Null,
            refusal: Some("I'm sorry, I cannot assist with that request.".into()),
            reasoning: None,
        },
        ReplyStyle::Empty => Written::text(String::new()),
    }
}

/// The text-writing options of [`render`].
#[derive(Clone, Copy)]
struct Syntax {
    trailing_commas: bool,
    python: bool,
    reversed_keys: bool,
}

impl Syntax {
    const TRAILING: Syntax = Syntax {
        trailing_commas: true,
        python: false,
        reversed_keys: false,
    };
    const PYTHON: Syntax = Syntax {
        trailing_commas: false,
        python: true,
        reversed_keys: false,
    };
    const REVERSED: Syntax = Syntax {
        trailing_commas: false,
        python: false,
        reversed_keys: true,
    };
}

fn render_str(s: &str, syn: Syntax, out: &mut String) {
    if syn.python && !s.contains('\'') {
        out.push('\'');
        for c in s.chars() {
            match c {
                '\\' => out.push_str("\\\\"),
                '\n' => out.push_str("\\n"),
                c => out.push(c),
            }
        }
        out.push('\'');
    } else {
        out.push_str(&Value::String(s.to_string()).to_string());
    }
}

fn render(v: &Value, syn: Syntax, out: &mut String) {
    let tail = |out: &mut String, any: bool| {
        if syn.trailing_commas && any {
            out.push(',');
        }
    };
    match v {
        Value::Null if syn.python => out.push_str("None"),
        Value::Bool(true) if syn.python => out.push_str("True"),
        Value::Bool(false) if syn.python => out.push_str("False"),
        Value::String(s) => render_str(s, syn, out),
        Value::Array(items) => {
            out.push('[');
            for (i, x) in items.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                render(x, syn, out);
            }
            tail(out, !items.is_empty());
            out.push(']');
        }
        Value::Object(m) => {
            out.push('{');
            let mut entries: Vec<(&String, &Value)> = m.iter().collect();
            if syn.reversed_keys {
                entries.reverse();
            }
            for (i, (k, x)) in entries.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                render_str(k, syn, out);
                out.push_str(": ");
                render(x, syn, out);
            }
            tail(out, !m.is_empty());
            out.push('}');
        }
        other => out.push_str(&other.to_string()),
    }
}

/// Enum values as some models write them: verdicts and directions in capitals,
/// completion types in `Title_Case`.
fn recase(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .map(|(k, x)| {
                    let x = match (k.as_str(), x) {
                        ("verdict" | "direction", Value::String(s)) => json!(s.to_uppercase()),
                        ("completion", Value::String(s)) => json!(
                            s.split('_')
                                .map(|w| {
                                    let mut c = w.chars();
                                    c.next()
                                        .map(|f| f.to_uppercase().chain(c).collect::<String>())
                                        .unwrap_or_default()
                                })
                                .collect::<Vec<_>>()
                                .join("_")
                        ),
                        _ => recase(x),
                    };
                    (k.clone(), x)
                })
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(recase).collect()),
        other => other.clone(),
    }
}

/// Numbers and booleans as strings.
fn stringify(v: &Value) -> Value {
    match v {
        Value::Number(n) => json!(n.to_string()),
        Value::Bool(b) => json!(b.to_string()),
        Value::Object(m) => {
            Value::Object(m.iter().map(|(k, x)| (k.clone(), stringify(x))).collect())
        }
        Value::Array(a) => Value::Array(a.iter().map(stringify).collect()),
        other => other.clone(),
    }
}

/// The answer in two halves, each a valid-looking object.
fn split(answer: &Value, list_key: Option<&str>) -> (Value, Value) {
    if let Some((k, Value::Array(items))) = list_key.and_then(|k| answer.get(k).map(|l| (k, l))) {
        let half = items.len().div_ceil(2);
        return (json!({ k: items[..half] }), json!({ k: items[half..] }));
    }
    let Value::Object(m) = answer else {
        return (answer.clone(), answer.clone());
    };
    let half = m.len().div_ceil(2);
    let first: serde_json::Map<String, Value> = m
        .iter()
        .take(half)
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let second: serde_json::Map<String, Value> = m
        .iter()
        .skip(half)
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    (Value::Object(first), Value::Object(second))
}

/// Objects as arrays of their values (serde's sequence form of a struct).
fn positional(answer: &Value, list_key: Option<&str>) -> Value {
    let values = |o: &Value| match o {
        Value::Object(m) => Value::Array(m.values().cloned().collect()),
        other => other.clone(),
    };
    match list_key.and_then(|k| answer.get(k).map(|l| (k, l))) {
        Some((k, Value::Array(items))) => {
            json!({ k: items.iter().map(values).collect::<Vec<_>>() })
        }
        _ => values(answer),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_style_has_a_name_that_parses_back() {
        for s in ReplyStyle::ALL {
            let spec: StyleSpec = s.name().parse().expect("parses");
            assert_eq!(spec.style, s);
            assert!(!spec.persistent);
            let strict: StyleSpec = format!("{}!", s.name()).parse().expect("parses");
            assert!(strict.persistent);
            assert_eq!(strict.to_string(), format!("{}!", s.name()));
        }
        assert!("shouting".parse::<StyleSpec>().is_err());
    }

    #[test]
    fn styles_write_what_they_say() {
        let a = json!({"ranked": [{"view_index": 1, "score": 0.5, "reason": "it's left"},
                                  {"view_index": 0, "score": 0.25, "reason": ""}]});
        let text = |s| match write(s, &a, Some("ranked"), 1024).content {
            Value::String(t) => t,
            other => other.to_string(),
        };
        assert_eq!(
            text(ReplyStyle::Python),
            r#"{'ranked': [{'reason': "it's left", 'score': 0.5, 'view_index': 1}, {'reason': '', 'score': 0.25, 'view_index': 0}]}"#
        );
        assert!(
            text(ReplyStyle::TrailingCommas).ends_with("\"view_index\": 0,},],}"),
            "{}",
            text(ReplyStyle::TrailingCommas)
        );
        assert!(text(ReplyStyle::Strings).contains(r#""score":"0.5""#));
        assert!(text(ReplyStyle::BareList).starts_with("[{"));
        assert!(text(ReplyStyle::Positional).contains(r#"[["it's left",0.5,1]"#));
        let two = text(ReplyStyle::TwoObjects);
        assert_eq!(two.lines().count(), 2, "{two}");
        assert!(text(ReplyStyle::Truncated).len() > 1024 * 8);
        let v = json!({"verdict": "commit", "rationale": "x", "completion": "room_enter"});
        assert_eq!(
            write(ReplyStyle::Case, &v, None, 1024)
                .content
                .as_str()
                .map(str::to_string),
            Some(r#"{"completion":"Room_Enter","rationale":"x","verdict":"COMMIT"}"#.into())
        );
    }
}
