//! Replies as real VLMs write them, over real HTTP through the emulator: every reply
//! style either decodes to exactly what the clean reply gives (in one request, or
//! with the one repair / larger-budget round it needs), or fails with its own typed
//! code and status, never UNAVAILABLE.

use crate::common;

use common::*;
use navi_proto::v1;
use navi_proto::v1::reasoning_client::ReasoningClient;
use navi_reasoning::emulator::{Emulator, EmulatorConfig, ReplyStyle, StyleSpec};
use std::sync::Arc;
use tonic::transport::Channel;

/// The five calls' answers (their CallInfo taken out) and CallInfos, or the status.
type Outcome = Result<(String, v1::CallInfo), tonic::Status>;

fn split<T: std::fmt::Debug>(
    r: Result<tonic::Response<T>, tonic::Status>,
    call: impl Fn(&mut T) -> Option<v1::CallInfo>,
) -> Outcome {
    let mut v = r?.into_inner();
    let info = call(&mut v).expect("call info");
    Ok((format!("{v:?}"), info))
}

/// Decompose, RankViews, RefineView, VerifyProgress, Describe on `backbone`, each
/// with the upstream requests it made.
async fn five_calls(
    c: &mut ReasoningClient<Channel>,
    emu: &Arc<Emulator>,
    backbone: &str,
) -> Vec<(Outcome, u64)> {
    let mut out = Vec::new();
    let mut before = emu.stats().chat_completions;
    let mut done = |o: Outcome, out: &mut Vec<(Outcome, u64)>| {
        let now = emu.stats().chat_completions;
        out.push((o, now - before));
        before = now;
    };
    let r = c
        .decompose(v1::DecomposeRequest {
            backbone: backbone.into(),
            instruction: INSTRUCTION.into(),
        })
        .await;
    done(split(r, |v| v.call.take()), &mut out);
    let r = c
        .rank_views(v1::RankViewsRequest {
            backbone: backbone.into(),
            sub_goal: Some(left_goal()),
            scan: Some(scan(10)),
            memory_summary: "start".into(),
            excluded_views: vec![2],
        })
        .await;
    done(split(r, |v| v.call.take()), &mut out);
    let r = c
        .refine_view(v1::RefineViewRequest {
            backbone: backbone.into(),
            sub_goal: Some(left_goal()),
            views: refine_views(20),
        })
        .await;
    done(split(r, |v| v.call.take()), &mut out);
    let r = c.verify_progress(verify_request(backbone)).await;
    done(split(r, |v| v.call.take()), &mut out);
    let r = c
        .describe(v1::DescribeRequest {
            backbone: backbone.into(),
            scan: Some(scan(40)),
        })
        .await;
    done(split(r, |v| v.call.take()), &mut out);
    out
}

/// What a style must come to.
enum Want {
    /// The clean answers, each in `requests` upstream requests; the rounds past the
    /// first counted under `cause`.
    Decoded {
        requests: u64,
        cause: Option<&'static str>,
    },
    /// The clean answers after transport retries (not extra rounds).
    Retried { requests: u64 },
    /// A typed failure after `requests` upstream requests, whose message says `says`.
    Fails {
        code: tonic::Code,
        detail: &'static str,
        requests: u64,
        says: &'static str,
    },
}

/// The sum of the samples of `family` whose labels contain every `labels` pair.
fn metric(family: &str, labels: &[(&str, &str)]) -> f64 {
    navi_service::metrics::global()
        .encode()
        .lines()
        .filter(|l| l.starts_with(&format!("{family}{{")))
        .filter(|l| {
            labels
                .iter()
                .all(|(k, v)| l.contains(&format!("{k}=\"{v}\"")))
        })
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

async fn check(spec: &str, want: Want) {
    let spec: StyleSpec = spec.parse().expect("style");
    let emu = spawn_emulator(fast_emulator(vec![])).await;
    // the style's backbone names its model `emulated-vlm+<style>`: a per-request style
    let name = format!("style-{spec}");
    let styled = emu_backbone(&name, &emu.base_url);
    let styled = navi_reasoning::BackboneConfig {
        model: format!("emulated-vlm+{spec}"),
        ..styled
    };
    let clean = emu_backbone(&format!("clean-for-{spec}"), &emu.base_url);
    let mut svc = spawn_reasoning(config(vec![clean.clone(), styled], None, "")).await;
    let reference = five_calls(&mut svc.client, &emu.state, &clean.name).await;
    let got = five_calls(&mut svc.client, &emu.state, &name).await;
    let prompts = [
        "decompose",
        "rank_views",
        "refine_view",
        "verify_progress",
        "describe",
    ];
    for (i, ((r, _), (g, requests))) in reference.into_iter().zip(got).enumerate() {
        let (clean_answer, _) = r.expect("the clean reply decodes");
        let p = prompts[i];
        match &want {
            Want::Decoded { requests: n, cause } => {
                let (answer, info) = g.unwrap_or_else(|e| panic!("{spec} {p}: {e:?}"));
                assert_eq!(answer, clean_answer, "{spec} {p}: decoded exactly");
                assert_eq!((info.attempts, requests), (*n as u32, *n), "{spec} {p}");
                assert_eq!(u64::from(info.extra_rounds), n - 1, "{spec} {p}");
                assert_eq!(
                    info.extra_input_tokens > 0 && info.extra_output_tokens > 0,
                    *n > 1,
                    "{spec} {p}: {info:?}"
                );
                assert!(info.extra_input_tokens < info.input_tokens, "{spec} {p}");
                // the emulator serves a repair turn's unchanged prefix from its "cache"
                assert_eq!(
                    info.cached_input_tokens > 0,
                    *cause == Some("repair"),
                    "{spec} {p}: {info:?}"
                );
                if let Some(cause) = cause {
                    let rounds = metric(
                        "navi_vlm_extra_rounds_total",
                        &[
                            ("backbone", &name),
                            ("prompt", &format!("{p}.v1")),
                            ("cause", cause),
                        ],
                    );
                    assert_eq!(rounds, 1.0, "{spec} {p}: one {cause} round");
                }
            }
            Want::Retried { requests: n } => {
                let (answer, info) = g.unwrap_or_else(|e| panic!("{spec} {p}: {e:?}"));
                assert_eq!(answer, clean_answer, "{spec} {p}: decoded exactly");
                assert_eq!((info.attempts, requests), (*n as u32, *n), "{spec} {p}");
                assert_eq!(info.extra_rounds, 0, "{spec} {p}: retries are not rounds");
            }
            Want::Fails {
                code,
                detail,
                requests: n,
                says,
            } => {
                let err = g.expect_err(&format!("{spec} {p} must fail"));
                assert_eq!(err.code(), *code, "{spec} {p}: {err:?}");
                assert_ne!(err.code(), tonic::Code::Unavailable);
                let d = navi_service::error::detail_of(&err).expect("detail");
                assert_eq!(d.code, *detail, "{spec} {p}: {}", err.message());
                assert!(
                    err.message().contains(says),
                    "{spec} {p}: {}",
                    err.message()
                );
                assert_eq!(requests, *n, "{spec} {p}: upstream requests");
                let failures = metric(
                    "navi_vlm_failures_total",
                    &[
                        ("backbone", &name),
                        ("prompt", &format!("{p}.v1")),
                        ("code", detail),
                    ],
                );
                assert_eq!(failures, 1.0, "{spec} {p}: counted");
            }
        }
    }
}

const fn once() -> Want {
    Want::Decoded {
        requests: 1,
        cause: None,
    }
}

const fn repaired() -> Want {
    Want::Decoded {
        requests: 2,
        cause: Some("repair"),
    }
}

macro_rules! styles {
    ($($test:ident: $spec:literal => $want:expr;)*) => {
        $(
            #[tokio::test]
            async fn $test() {
                check($spec, $want).await;
            }
        )*

        /// Every style of the emulator has its test here.
        #[test]
        fn every_style_is_tested() {
            let tested: Vec<StyleSpec> = [$($spec),*]
                .iter()
                .map(|s| s.parse().expect("style"))
                .collect();
            for s in ReplyStyle::ALL {
                assert!(tested.iter().any(|t| t.style == s), "{} has no test", s.name());
            }
        }
    };
}

styles! {
    clean: "clean" => once();
    fenced: "fenced!" => once();
    prose: "prose!" => once();
    think_block_quoting_braces: "think!" => once();
    extra_and_reordered_keys: "extra_keys!" => once();
    enums_in_another_case: "case!" => once();
    numbers_and_booleans_as_strings: "strings!" => once();
    trailing_commas: "trailing_commas!" => once();
    python_dict_repr: "python!" => once();
    object_in_a_list: "listed!" => once();
    bare_list: "bare_list!" => once();
    content_as_parts: "parts!" => once();
    two_objects_are_repaired: "two_objects" => repaired();
    two_objects_never_give_the_first: "two_objects!" => Want::Fails {
        code: tonic::Code::FailedPrecondition,
        detail: "vlm_invalid_reply",
        requests: 2,
        says: "2 separate JSON values",
    };
    positional_arrays_are_repaired: "positional" => repaired();
    positional_arrays_are_rejected: "positional!" => Want::Fails {
        code: tonic::Code::FailedPrecondition,
        detail: "vlm_invalid_reply",
        requests: 2,
        says: "reply began",
    };
    verbose_think_gets_a_larger_budget: "verbose_think!" => Want::Decoded {
        requests: 2,
        cause: Some("larger_budget"),
    };
    reasoning_content_gets_a_larger_budget: "reasoning_content!" => Want::Decoded {
        requests: 2,
        cause: Some("larger_budget"),
    };
    truncated_names_the_budget: "truncated!" => Want::Fails {
        code: tonic::Code::FailedPrecondition,
        detail: "vlm_truncated",
        requests: 2,
        says: "output budget of 2048 tokens (first try 1024)",
    };
    refusal_sentence: "refusal!" => Want::Fails {
        code: tonic::Code::FailedPrecondition,
        detail: "vlm_refused",
        requests: 1,
        says: "I'm sorry, but I can't help with identifying places",
    };
    refusal_field: "refusal_field!" => Want::Fails {
        code: tonic::Code::FailedPrecondition,
        detail: "vlm_refused",
        requests: 1,
        says: "I cannot assist with that request",
    };
    rate_limits_are_retried: "rate_limited" => Want::Retried { requests: 2 };
    empty_is_repaired: "empty" => repaired();
    empty_twice: "empty!" => Want::Fails {
        code: tonic::Code::FailedPrecondition,
        detail: "vlm_invalid_reply",
        requests: 2,
        says: "the reply is empty",
    };
}

/// The style chosen per backbone (model id) by the emulator's own table, and what
/// each style costs: upstream requests, tokens and failures over the five calls.
#[tokio::test]
async fn styles_per_backbone_and_their_cost() {
    let styles = [
        "clean",
        "fenced",
        "case",
        "python",
        "two_objects",
        "positional",
        "verbose_think",
        "reasoning_content",
        "truncated",
        "refusal",
        "empty",
    ];
    let model_styles = styles
        .iter()
        .map(|s| (format!("model-{s}"), s.parse::<StyleSpec>().expect("style")))
        .collect();
    let emu = spawn_emulator(EmulatorConfig {
        model_styles,
        ..fast_emulator(vec![])
    })
    .await;
    let backbones = styles
        .iter()
        .map(|s| navi_reasoning::BackboneConfig {
            model: format!("model-{s}"),
            ..emu_backbone(&format!("cost-{s}"), &emu.base_url)
        })
        .collect();
    let mut svc = spawn_reasoning(config(backbones, None, "")).await;
    println!("| style | requests | input tokens | output tokens | failures |");
    println!("|---|---|---|---|---|");
    let mut rows = Vec::new();
    for s in styles {
        let got = five_calls(&mut svc.client, &emu.state, &format!("cost-{s}")).await;
        let requests: u64 = got.iter().map(|(_, n)| n).sum();
        // billed tokens, failed calls included (they carry no CallInfo)
        let backbone = format!("cost-{s}");
        let tokens = |kind| {
            metric(
                "navi_vlm_tokens_total",
                &[("backbone", &backbone), ("kind", kind)],
            )
        };
        let (input, output) = (tokens("input") as u32, tokens("output") as u32);
        let mut failures: Vec<String> = Vec::new();
        for (o, _) in &got {
            if let Err(e) = o {
                failures.push(
                    navi_service::error::detail_of(e)
                        .map(|d| d.code)
                        .unwrap_or_default(),
                );
            }
        }
        if failures.is_empty() {
            let from_calls: u32 = got
                .iter()
                .filter_map(|(o, _)| o.as_ref().ok())
                .map(|(_, c)| c.input_tokens)
                .sum();
            assert_eq!(from_calls, input, "{s}: CallInfo and metrics agree");
        }
        println!(
            "| {s} | {requests} | {input} | {output} | {} |",
            if failures.is_empty() {
                "-".into()
            } else {
                failures.join(", ")
            }
        );
        rows.push((s, requests, input, output, failures));
    }
    // each backbone got its style from the emulator's table (repair turns: clean)
    let by_style = emu.state.stats().by_style;
    assert_eq!(by_style.get("fenced"), Some(&5), "{by_style:?}");
    assert_eq!(by_style.get("truncated"), Some(&10), "{by_style:?}");
    assert_eq!(by_style.get("clean"), Some(&(5 + 3 * 5)), "{by_style:?}");
    let row = |name: &str| rows.iter().find(|r| r.0 == name).expect("row");
    let clean = row("clean");
    assert_eq!((clean.1, clean.4.len()), (5, 0));
    // near misses cost nothing extra
    for s in ["fenced", "case", "python"] {
        assert_eq!((row(s).1, row(s).4.len()), (5, 0), "{s}");
    }
    // a repair resends the prefix: more input tokens than the clean calls
    for s in ["two_objects", "positional", "empty"] {
        let r = row(s);
        assert_eq!((r.1, r.4.len()), (10, 0), "{s}");
        assert!(r.2 > clean.2, "{s}: {} vs {}", r.2, clean.2);
    }
    // a larger budget costs the reasoning tokens twice
    assert!(
        row("verbose_think").3 > 2 * 2 * 1_500,
        "{}",
        row("verbose_think").3
    );
    assert_eq!(row("truncated").4, vec!["vlm_truncated"; 5]);
    assert!(
        row("truncated").3 >= 5 * (1_024 + 2_048),
        "a cut reply is billed"
    );
    assert_eq!(row("refusal").4, vec!["vlm_refused"; 5]);
    assert_eq!(row("refusal").1, 5, "a refusal is never repaired");
}

/// Reply-format profiles against an emulator that constrains its styles by
/// `response_format` as providers do: what the profile saves.
#[tokio::test]
async fn response_format_profiles_constrain_what_comes_back() {
    use navi_reasoning::config::ResponseFormat;
    let emu = spawn_emulator(EmulatorConfig {
        honour_response_format: true,
        ..fast_emulator(vec![])
    })
    .await;
    // (style, profile, the error code of each of the five calls, or none)
    let cases: &[(&str, ResponseFormat, Option<&str>, u64)] = &[
        (
            "two_objects!",
            ResponseFormat::None,
            Some("vlm_invalid_reply"),
            10,
        ),
        ("two_objects!", ResponseFormat::JsonObject, None, 5),
        ("two_objects!", ResponseFormat::JsonSchema, None, 5),
        (
            "positional!",
            ResponseFormat::JsonObject,
            Some("vlm_invalid_reply"),
            10,
        ),
        ("positional!", ResponseFormat::JsonSchema, None, 5),
        ("case!", ResponseFormat::JsonObject, None, 5),
        (
            "refusal!",
            ResponseFormat::JsonSchema,
            Some("vlm_refused"),
            5,
        ),
        ("verbose_think!", ResponseFormat::JsonSchema, None, 10),
    ];
    let backbones: Vec<_> = cases
        .iter()
        .enumerate()
        .map(
            |(i, (style, format, _, _))| navi_reasoning::BackboneConfig {
                model: format!("emulated-vlm+{style}"),
                response_format: *format,
                ..emu_backbone(&format!("profile-{i}"), &emu.base_url)
            },
        )
        .collect();
    let mut svc = spawn_reasoning(config(backbones, None, "")).await;
    for (i, (style, format, code, requests)) in cases.iter().enumerate() {
        let got = five_calls(&mut svc.client, &emu.state, &format!("profile-{i}")).await;
        let n: u64 = got.iter().map(|(_, n)| n).sum();
        assert_eq!(n, *requests, "{style} under {format:?}");
        for (o, _) in &got {
            let got_code = o
                .as_ref()
                .err()
                .and_then(navi_service::error::detail_of)
                .map(|d| d.code);
            assert_eq!(got_code.as_deref(), *code, "{style} under {format:?}");
        }
    }
}
