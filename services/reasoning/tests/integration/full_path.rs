//! The full path: the reasoning service (in-process gRPC on port 0) calling the VLM
//! emulator (in-process axum on port 0) over real HTTP, with the real Redis
//! (NAVI_TEST_REDIS_URL, default 127.0.0.1:6379) under a key prefix per test.

use crate::common;

use common::*;
use navi_proto::v1;
use navi_proto::v1::reasoning_client::ReasoningClient;
use navi_reasoning::emulator::{EmulatorConfig, Fault};
use std::time::Duration;
use tonic::transport::Channel;

/// One call of every kind; returns their CallInfos.
async fn every_call(c: &mut ReasoningClient<Channel>, backbone: &str) -> Vec<v1::CallInfo> {
    let mut calls = Vec::new();
    let d = c
        .decompose(v1::DecomposeRequest {
            backbone: backbone.into(),
            instruction: INSTRUCTION.into(),
        })
        .await
        .expect("decompose")
        .into_inner();
    assert_eq!(d.sub_goals.len(), 4);
    assert!(d.sub_goals[3].terminal);
    calls.push(d.call.expect("call"));
    let r = c
        .rank_views(v1::RankViewsRequest {
            backbone: backbone.into(),
            sub_goal: Some(left_goal()),
            scan: Some(scan(10)),
            memory_summary: "start".into(),
            excluded_views: vec![2],
        })
        .await
        .expect("rank")
        .into_inner();
    assert_eq!(r.ranked.len(), 5);
    assert_eq!(r.ranked[0].view_index, 1, "{:?}", r.ranked);
    assert!(r.ranked.iter().all(|v| v.view_index != 2));
    calls.push(r.call.expect("call"));
    let f = c
        .refine_view(v1::RefineViewRequest {
            backbone: backbone.into(),
            sub_goal: Some(left_goal()),
            views: refine_views(20),
        })
        .await
        .expect("refine")
        .into_inner();
    assert_eq!(f.best_index, 2);
    assert!(f.target_point.is_some());
    calls.push(f.call.expect("call"));
    let v = c
        .verify_progress(verify_request(backbone))
        .await
        .expect("verify")
        .into_inner();
    assert_eq!(v.verdict, v1::Verdict::Commit as i32, "{}", v.rationale);
    calls.push(v.call.expect("call"));
    let s = c
        .describe(v1::DescribeRequest {
            backbone: backbone.into(),
            scan: Some(scan(40)),
        })
        .await
        .expect("describe")
        .into_inner();
    assert!(s.signature.is_some());
    calls.push(s.call.expect("call"));
    calls
}

#[tokio::test]
async fn rules_backbone_and_request_validation() {
    let mut svc = spawn_reasoning(config(vec![], None, "")).await;
    let calls = every_call(&mut svc.client, "navi-rules").await;
    assert!(
        calls
            .iter()
            .all(|c| c.backbone == "navi-rules" && !c.cache_hit)
    );
    let r = svc
        .client
        .rank_views(v1::RankViewsRequest {
            backbone: "navi-rules".into(),
            sub_goal: Some(left_goal()),
            scan: Some(scan(1)),
            memory_summary: String::new(),
            excluded_views: vec![],
        })
        .await
        .expect("rank")
        .into_inner();
    assert!(
        r.ranked[0].reason.contains("direction-only"),
        "{}",
        r.ranked[0].reason
    );

    let list = svc
        .client
        .list_backbones(v1::ListBackbonesRequest {})
        .await
        .expect("list")
        .into_inner();
    assert_eq!(list.backbones.len(), 1);
    assert_eq!(list.backbones[0].kind, "rules");

    let unknown = svc
        .client
        .decompose(v1::DecomposeRequest {
            backbone: "gpt-9".into(),
            instruction: INSTRUCTION.into(),
        })
        .await
        .expect_err("unknown backbone");
    assert_eq!(unknown.code(), tonic::Code::NotFound);
    assert!(unknown.message().contains("gpt-9") && unknown.message().contains("navi-rules"));
    // A 100 KB backbone name is echoed cut short (issue 18, defect 10).
    let long = svc
        .client
        .decompose(v1::DecomposeRequest {
            backbone: "b".repeat(100_000),
            instruction: INSTRUCTION.into(),
        })
        .await
        .expect_err("unknown long backbone");
    assert_eq!(long.code(), tonic::Code::NotFound);
    assert!(
        long.message().len() < 1024,
        "{} bytes",
        long.message().len()
    );

    let mut five = scan(1);
    five.views.pop();
    let mut bad_image = scan(1);
    if let Some(img) = bad_image.views[0].image.as_mut() {
        img.data.pop();
    }
    let cases: Vec<(&str, Result<(), tonic::Status>)> = vec![
        (
            "empty instruction",
            svc.client
                .decompose(v1::DecomposeRequest {
                    backbone: "navi-rules".into(),
                    instruction: "  ".into(),
                })
                .await
                .map(|_| ()),
        ),
        (
            "five views",
            svc.client
                .rank_views(v1::RankViewsRequest {
                    backbone: "navi-rules".into(),
                    sub_goal: Some(left_goal()),
                    scan: Some(five),
                    ..Default::default()
                })
                .await
                .map(|_| ()),
        ),
        (
            "bad image",
            svc.client
                .describe(v1::DescribeRequest {
                    backbone: "navi-rules".into(),
                    scan: Some(bad_image),
                })
                .await
                .map(|_| ()),
        ),
        (
            "two refine views",
            svc.client
                .refine_view(v1::RefineViewRequest {
                    backbone: "navi-rules".into(),
                    sub_goal: Some(left_goal()),
                    views: scan(1).views[..2].to_vec(),
                })
                .await
                .map(|_| ()),
        ),
        (
            "no sub-goal",
            svc.client
                .verify_progress(v1::VerifyProgressRequest {
                    backbone: "navi-rules".into(),
                    association: v1::AssociationKind::New as i32,
                    ..Default::default()
                })
                .await
                .map(|_| ()),
        ),
        (
            "unspecified association",
            svc.client
                .verify_progress(v1::VerifyProgressRequest {
                    backbone: "navi-rules".into(),
                    sub_goal: Some(left_goal()),
                    ..Default::default()
                })
                .await
                .map(|_| ()),
        ),
        (
            "excluded view out of range",
            svc.client
                .rank_views(v1::RankViewsRequest {
                    backbone: "navi-rules".into(),
                    sub_goal: Some(left_goal()),
                    scan: Some(scan(1)),
                    excluded_views: vec![6],
                    ..Default::default()
                })
                .await
                .map(|_| ()),
        ),
    ];
    for (name, result) in cases {
        let err = result.expect_err(name);
        assert_eq!(err.code(), tonic::Code::InvalidArgument, "{name}: {err:?}");
    }
}

#[tokio::test]
async fn vlm_calls_go_through_the_emulator() {
    let emu = spawn_emulator(fast_emulator(vec![])).await;
    let mut svc = spawn_reasoning(config(vec![emu_backbone("emu", &emu.base_url)], None, "")).await;
    let calls = every_call(&mut svc.client, "emu").await;
    let versions: Vec<&str> = calls.iter().map(|c| c.prompt_version.as_str()).collect();
    assert_eq!(
        versions,
        [
            "decompose.v1",
            "rank_views.v1",
            "refine_view.v1",
            "verify_progress.v1",
            "describe.v1"
        ]
    );
    for c in &calls {
        assert_eq!(
            (c.backbone.as_str(), c.model.as_str()),
            ("emu", "emulated-vlm")
        );
        assert_eq!(c.attempts, 1);
        assert!(c.input_tokens > 0 && c.output_tokens > 0, "{c:?}");
        assert!(c.cost_usd > 0.0);
        assert!(!c.cache_hit);
    }
    // images went as image parts: the image prompts cost more input tokens
    assert!(calls[1].input_tokens > calls[0].input_tokens);
    let s = emu.state.stats();
    assert_eq!(s.chat_completions, 5);
    assert_eq!(s.by_prompt.get("rank_views.v1"), Some(&1));
    let list = svc
        .client
        .list_backbones(v1::ListBackbonesRequest {})
        .await
        .expect("list")
        .into_inner();
    let kinds: Vec<(String, String)> = list
        .backbones
        .into_iter()
        .map(|b| (b.name, b.kind))
        .collect();
    assert!(kinds.contains(&("emu".into(), "openai-compatible".into())));
}

#[tokio::test]
async fn a_storm_of_429s_and_transient_failures_is_absorbed() {
    let script = vec![
        Fault::RateLimited,
        Fault::RateLimited,
        Fault::ServerError,
        Fault::Truncated,
        Fault::RateLimited,
    ];
    let emu = spawn_emulator(fast_emulator(script)).await;
    let mut svc = spawn_reasoning(config(vec![emu_backbone("emu", &emu.base_url)], None, "")).await;
    let d = svc
        .client
        .decompose(v1::DecomposeRequest {
            backbone: "emu".into(),
            instruction: INSTRUCTION.into(),
        })
        .await
        .expect("absorbed")
        .into_inner();
    let call = d.call.expect("call");
    assert_eq!(call.attempts, 6);
    assert_eq!(d.sub_goals.len(), 4);
    let s = emu.state.stats();
    assert_eq!(s.faults.get("ratelimited"), Some(&3));
    assert_eq!(s.faults.get("servererror"), Some(&1));
    assert_eq!(s.faults.get("truncated"), Some(&1));

    // a random storm: a third of all requests are 429s, every call still succeeds
    let storm = spawn_emulator(EmulatorConfig {
        rate_429: 0.33,
        seed: 11,
        ..fast_emulator(vec![])
    })
    .await;
    let mut b = emu_backbone("storm", &storm.base_url);
    b.retry.max_attempts = 12;
    let svc = spawn_reasoning(config(vec![b], None, "")).await;
    let mut calls = Vec::new();
    for i in 0..12 {
        let c = svc.client.clone();
        calls.push(tokio::spawn(async move {
            let mut c = c;
            c.decompose(v1::DecomposeRequest {
                backbone: "storm".into(),
                instruction: format!("Walk into the kitchen number {i} and stop at the sink."),
            })
            .await
        }));
    }
    let mut attempts = 0;
    for h in calls {
        let r = h.await.expect("task").expect("storm absorbed").into_inner();
        attempts += r.call.expect("call").attempts;
    }
    assert!(attempts > 12, "some retries happened: {attempts}");
    assert!(
        storm
            .state
            .stats()
            .faults
            .get("ratelimited")
            .copied()
            .unwrap_or(0)
            > 0
    );
}

#[tokio::test]
async fn timeouts_are_retried() {
    let emu = spawn_emulator(fast_emulator(vec![Fault::Timeout])).await;
    let mut b = emu_backbone("emu", &emu.base_url);
    b.timeout = Duration::from_millis(300);
    let mut svc = spawn_reasoning(config(vec![b], None, "")).await;
    let d = svc
        .client
        .decompose(v1::DecomposeRequest {
            backbone: "emu".into(),
            instruction: INSTRUCTION.into(),
        })
        .await
        .expect("retried after the timeout")
        .into_inner();
    assert_eq!(d.call.expect("call").attempts, 2);
}

#[tokio::test]
async fn malformed_replies_are_repaired_or_reported() {
    // one malformed answer: the repair round fixes it
    let emu = spawn_emulator(fast_emulator(vec![Fault::Malformed])).await;
    let mut svc = spawn_reasoning(config(vec![emu_backbone("emu", &emu.base_url)], None, "")).await;
    let d = svc
        .client
        .decompose(v1::DecomposeRequest {
            backbone: "emu".into(),
            instruction: INSTRUCTION.into(),
        })
        .await
        .expect("repaired")
        .into_inner();
    assert_eq!(d.call.expect("call").attempts, 2);

    // malformed twice: a typed error
    let emu = spawn_emulator(fast_emulator(vec![Fault::Malformed, Fault::Malformed])).await;
    let mut svc = spawn_reasoning(config(vec![emu_backbone("emu", &emu.base_url)], None, "")).await;
    let err = svc
        .client
        .decompose(v1::DecomposeRequest {
            backbone: "emu".into(),
            instruction: INSTRUCTION.into(),
        })
        .await
        .expect_err("invalid after repair");
    // the same request would get the same reply: not UNAVAILABLE
    assert_eq!(err.code(), tonic::Code::FailedPrecondition);
    assert_eq!(
        navi_service::error::detail_of(&err).expect("detail").code,
        "vlm_invalid_reply"
    );

    // more failures than attempts: a typed error naming the attempts
    let emu = spawn_emulator(fast_emulator(vec![Fault::RateLimited; 6])).await;
    let mut svc = spawn_reasoning(config(vec![emu_backbone("emu", &emu.base_url)], None, "")).await;
    let err = svc
        .client
        .decompose(v1::DecomposeRequest {
            backbone: "emu".into(),
            instruction: INSTRUCTION.into(),
        })
        .await
        .expect_err("retries exhausted");
    assert_eq!(
        navi_service::error::detail_of(&err).expect("detail").code,
        "vlm_retries_exhausted"
    );
    assert!(err.message().contains("6 attempts"), "{}", err.message());
    assert_eq!(emu.state.stats().chat_completions, 6);
}

#[tokio::test]
async fn a_cached_rerun_makes_no_upstream_requests() {
    let emu = spawn_emulator(fast_emulator(vec![])).await;
    let prefix = unique("rerun");
    let mut svc = spawn_reasoning(config(
        vec![emu_backbone("emu", &emu.base_url)],
        Some(redis_url()),
        &prefix,
    ))
    .await;
    let first = every_call(&mut svc.client, "emu").await;
    assert!(first.iter().all(|c| !c.cache_hit));
    let upstream = emu.state.stats().chat_completions;
    assert_eq!(upstream, 5);

    let second = every_call(&mut svc.client, "emu").await;
    assert!(second.iter().all(|c| c.cache_hit), "{second:?}");
    assert!(second.iter().all(|c| c.cost_usd == 0.0 && c.attempts == 0));
    assert_eq!(
        emu.state.stats().chat_completions,
        upstream,
        "zero upstream requests"
    );

    // a different image is a different key
    let r = svc
        .client
        .describe(v1::DescribeRequest {
            backbone: "emu".into(),
            scan: Some(scan(99)),
        })
        .await
        .expect("describe")
        .into_inner();
    assert!(!r.call.expect("call").cache_hit);
    assert_eq!(emu.state.stats().chat_completions, upstream + 1);

    // the per-request switch bypasses the cache
    let mut req = tonic::Request::new(v1::DecomposeRequest {
        backbone: "emu".into(),
        instruction: INSTRUCTION.into(),
    });
    req.metadata_mut()
        .insert("x-navi-cache", "off".parse().expect("metadata"));
    let d = svc
        .client
        .decompose(req)
        .await
        .expect("uncached")
        .into_inner();
    assert!(!d.call.expect("call").cache_hit);
    assert_eq!(emu.state.stats().chat_completions, upstream + 2);
}

#[tokio::test]
async fn redis_down_means_uncached_not_failed() {
    let emu = spawn_emulator(fast_emulator(vec![])).await;
    let mut svc = spawn_reasoning(config(
        vec![emu_backbone("emu", &emu.base_url)],
        Some("redis://127.0.0.1:1".into()),
        &unique("down"),
    ))
    .await;
    let first = every_call(&mut svc.client, "emu").await;
    let second = every_call(&mut svc.client, "emu").await;
    assert!(first.iter().chain(&second).all(|c| !c.cache_hit));
    assert_eq!(emu.state.stats().chat_completions, 10);
}

#[tokio::test]
async fn the_emulator_speaks_plain_openai() {
    let emu = spawn_emulator(fast_emulator(vec![])).await;
    navi_reasoning::openai::install_tls_provider();
    let http = reqwest::Client::new();
    let models: serde_json::Value = http
        .get(format!("{}/models", emu.base_url))
        .send()
        .await
        .expect("models")
        .json()
        .await
        .expect("json");
    assert_eq!(
        models["data"][0]["id"],
        navi_reasoning::rules::emulator_model_id()
    );
    let reply: serde_json::Value = http
        .post(format!("{}/chat/completions", emu.base_url))
        .json(&serde_json::json!({"model": "m", "messages": [{"role": "user", "content": "hi"}]}))
        .send()
        .await
        .expect("chat")
        .json()
        .await
        .expect("json");
    assert_eq!(reply["object"], "chat.completion");
    assert!(reply["usage"]["total_tokens"].as_u64().expect("usage") > 0);
    let too_big = http
        .post(format!("{}/chat/completions", emu.base_url))
        .body(vec![b' '; 33 * 1024 * 1024])
        .header("content-type", "application/json")
        .send()
        .await
        .expect("sent");
    assert_eq!(too_big.status().as_u16(), 413);
    let stream = http
        .post(format!("{}/chat/completions", emu.base_url))
        .json(&serde_json::json!({"model": "m", "stream": true, "messages": []}))
        .send()
        .await
        .expect("sent");
    assert_eq!(stream.status().as_u16(), 400);
}

#[tokio::test]
async fn the_emulator_rate_limit_answers_429() {
    let emu = spawn_emulator(EmulatorConfig {
        requests_per_min: 2,
        ..fast_emulator(vec![])
    })
    .await;
    let mut b = emu_backbone("emu", &emu.base_url);
    b.retry.max_attempts = 2;
    let mut svc = spawn_reasoning(config(vec![b], None, "")).await;
    let mut results = Vec::new();
    for i in 0..3 {
        results.push(
            svc.client
                .decompose(v1::DecomposeRequest {
                    backbone: "emu".into(),
                    instruction: format!("Turn left {i} times and stop."),
                })
                .await,
        );
    }
    assert!(results[0].is_ok() && results[1].is_ok());
    let err = results[2].as_ref().expect_err("over the emulated limit");
    assert_eq!(
        navi_service::error::detail_of(err).expect("detail").code,
        "vlm_retries_exhausted"
    );
    assert_eq!(emu.state.stats().faults.get("ratelimited"), Some(&2));
}

/// Images the backbone would have to decode are checked at the edge, from their
/// header: bytes that are no image, or a header that lies about the size, are the
/// caller's INVALID_ARGUMENT, and the backbone is never asked (issue 18, defect 9).
#[tokio::test]
async fn an_undecodable_view_is_refused_before_the_backbone_sees_it() {
    let emu = spawn_emulator(fast_emulator(vec![])).await;
    let mut svc = spawn_reasoning(config(vec![emu_backbone("emu", &emu.base_url)], None, "")).await;
    let mut bad = scan(10);
    bad.views[3].image = Some(v1::Image {
        encoding: v1::ImageEncoding::Jpeg as i32,
        width: 224,
        height: 224,
        data: vec![0x5a; 4096],
    });
    let err = svc
        .client
        .rank_views(v1::RankViewsRequest {
            backbone: "emu".into(),
            sub_goal: Some(left_goal()),
            scan: Some(bad),
            memory_summary: "start".into(),
            excluded_views: vec![],
        })
        .await
        .expect_err("not a JPEG");
    assert_eq!(err.code(), tonic::Code::InvalidArgument, "{err}");
    assert!(
        err.message().contains("views[3].image"),
        "{}",
        err.message()
    );
    assert_eq!(
        emu.state.stats().chat_completions,
        0,
        "the backbone was not asked"
    );
}
