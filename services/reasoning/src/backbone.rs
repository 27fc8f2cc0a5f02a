//! The `Reasoner` trait, its two implementations (navi-rules and OpenAI-compatible
//! VLMs) and the registry of named backbones.

use crate::config::{BackboneConfig, BackboneKind, RULES_BACKBONE, ReasoningConfig};
use crate::error::ReasoningError;
use crate::model::{
    CallOptions, RankViewsInput, RankedView, RefineInput, Refinement, Reply, Signature,
    Verification, VerifyInput,
};
use crate::openai::{LabelledImage, OpenAiBackbone, VlmRequest};
use crate::prompts::{self, Prompt};
use crate::rules::{self, Evidence, NoEvidence};
use navi_cache::{Cache, CacheOptions};
use navi_domain::{AssociationKind, CallCost, Scan, SubGoal};
use serde_json::json;
use std::collections::BTreeMap;
use std::sync::Arc;
use tokio::time::Instant;

/// What ListBackbones shows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BackboneInfo {
    pub name: String,
    pub model: String,
    /// "rules" or "openai-compatible".
    pub kind: &'static str,
}

/// One reasoning backend.
#[tonic::async_trait]
pub trait Reasoner: Send + Sync {
    fn info(&self) -> BackboneInfo;
    async fn decompose(
        &self,
        instruction: &str,
        opts: CallOptions,
    ) -> Result<Reply<Vec<SubGoal>>, ReasoningError>;
    async fn rank_views(
        &self,
        input: &RankViewsInput,
        opts: CallOptions,
    ) -> Result<Reply<Vec<RankedView>>, ReasoningError>;
    async fn refine_view(
        &self,
        input: &RefineInput,
        opts: CallOptions,
    ) -> Result<Reply<Refinement>, ReasoningError>;
    async fn verify_progress(
        &self,
        input: &VerifyInput,
        opts: CallOptions,
    ) -> Result<Reply<Verification>, ReasoningError>;
    async fn describe(
        &self,
        scan: &Scan,
        opts: CallOptions,
    ) -> Result<Reply<Signature>, ReasoningError>;
}

/// The built-in rule-based backbone.
pub struct RulesBackbone {
    name: String,
    evidence: Arc<dyn Evidence>,
}

impl RulesBackbone {
    pub const MODEL: &'static str = "navi-rules-v1";

    pub fn new(name: &str, evidence: Arc<dyn Evidence>) -> Self {
        RulesBackbone {
            name: name.to_string(),
            evidence,
        }
    }

    fn cost(&self, prompt: Prompt, started: Instant) -> CallCost {
        CallCost {
            backbone: self.name.clone(),
            model: Self::MODEL.into(),
            prompt_version: format!("rules:{}", prompt.version()),
            latency_ms: u32::try_from(started.elapsed().as_millis()).unwrap_or(u32::MAX),
            attempts: 1,
            ..CallCost::default()
        }
    }
}

#[tonic::async_trait]
impl Reasoner for RulesBackbone {
    fn info(&self) -> BackboneInfo {
        BackboneInfo {
            name: self.name.clone(),
            model: Self::MODEL.into(),
            kind: "rules",
        }
    }

    async fn decompose(
        &self,
        instruction: &str,
        _: CallOptions,
    ) -> Result<Reply<Vec<SubGoal>>, ReasoningError> {
        let started = Instant::now();
        let value = rules::decompose(instruction)?;
        Ok(Reply {
            value,
            call: self.cost(Prompt::Decompose, started),
        })
    }

    async fn rank_views(
        &self,
        input: &RankViewsInput,
        _: CallOptions,
    ) -> Result<Reply<Vec<RankedView>>, ReasoningError> {
        let started = Instant::now();
        let ev = self
            .evidence
            .views(&input.sub_goal.visual_query, &input.scan.views)
            .await?;
        let yaws: Vec<f64> = input.scan.views.iter().map(|v| v.yaw_in_scan_deg).collect();
        let value = rules::rank_views(&input.sub_goal, &yaws, &input.excluded_views, &ev);
        Ok(Reply {
            value,
            call: self.cost(Prompt::RankViews, started),
        })
    }

    async fn refine_view(
        &self,
        input: &RefineInput,
        _: CallOptions,
    ) -> Result<Reply<Refinement>, ReasoningError> {
        let started = Instant::now();
        let ev = self
            .evidence
            .views(&input.sub_goal.visual_query, &input.views)
            .await?;
        let views: Vec<(f64, u32, u32)> = input
            .views
            .iter()
            .map(|v| (v.yaw_in_scan_deg, v.image.width, v.image.height))
            .collect();
        Ok(Reply {
            value: rules::refine(&input.sub_goal, &views, &ev),
            call: self.cost(Prompt::RefineView, started),
        })
    }

    async fn verify_progress(
        &self,
        input: &VerifyInput,
        _: CallOptions,
    ) -> Result<Reply<Verification>, ReasoningError> {
        let started = Instant::now();
        let ev = match &input.visit {
            Some(scan) if self.evidence.is_available() => {
                self.evidence
                    .views(&input.sub_goal.visual_query, &scan.views)
                    .await?
            }
            _ => Vec::new(),
        };
        Ok(Reply {
            value: rules::verify(
                &input.sub_goal,
                input.association,
                input.semantics.as_ref(),
                &ev,
            ),
            call: self.cost(Prompt::VerifyProgress, started),
        })
    }

    async fn describe(
        &self,
        scan: &Scan,
        _: CallOptions,
    ) -> Result<Reply<Signature>, ReasoningError> {
        let started = Instant::now();
        let ev = self.evidence.views("", &scan.views).await?;
        Ok(Reply {
            value: rules::describe(&ev),
            call: self.cost(Prompt::Describe, started),
        })
    }
}

/// An OpenAI-compatible VLM.
pub struct VlmBackbone {
    client: OpenAiBackbone,
}

fn view_images(views: &[navi_domain::View]) -> Vec<LabelledImage> {
    views
        .iter()
        .enumerate()
        .map(|(i, v)| LabelledImage {
            label: format!(
                "view {i} (yaw_in_scan_deg={:.0}, {}x{} px):",
                v.yaw_in_scan_deg, v.image.width, v.image.height
            ),
            image: v.image.clone(),
        })
        .collect()
}

fn association_name(a: AssociationKind) -> &'static str {
    match a {
        AssociationKind::Same => "same",
        AssociationKind::New => "new",
        AssociationKind::Ambiguous => "ambiguous",
    }
}

impl VlmBackbone {
    pub fn new(cfg: BackboneConfig, cache: Cache) -> Result<Self, ReasoningError> {
        Ok(VlmBackbone {
            client: OpenAiBackbone::new(cfg, cache)?,
        })
    }
}

#[tonic::async_trait]
impl Reasoner for VlmBackbone {
    fn info(&self) -> BackboneInfo {
        let c = self.client.config();
        BackboneInfo {
            name: c.name.clone(),
            model: c.model.clone(),
            kind: "openai-compatible",
        }
    }

    async fn decompose(
        &self,
        instruction: &str,
        opts: CallOptions,
    ) -> Result<Reply<Vec<SubGoal>>, ReasoningError> {
        let req = VlmRequest {
            prompt: Prompt::Decompose,
            input: json!({"instruction": instruction}),
            images: Vec::new(),
        };
        self.client
            .call(req, opts, prompts::validate_decompose)
            .await
    }

    async fn rank_views(
        &self,
        input: &RankViewsInput,
        opts: CallOptions,
    ) -> Result<Reply<Vec<RankedView>>, ReasoningError> {
        let allowed: Vec<u32> = (0..input.scan.views.len() as u32)
            .filter(|i| !input.excluded_views.contains(i))
            .collect();
        let views: Vec<_> = input
            .scan
            .views
            .iter()
            .enumerate()
            .map(|(i, v)| json!({"index": i, "yaw_in_scan_deg": v.yaw_in_scan_deg}))
            .collect();
        let req = VlmRequest {
            prompt: Prompt::RankViews,
            input: json!({
                "sub_goal": input.sub_goal,
                "memory_summary": input.memory_summary,
                "excluded_views": input.excluded_views,
                "views": views,
            }),
            images: view_images(&input.scan.views),
        };
        self.client
            .call(req, opts, |v| prompts::validate_rank(v, &allowed))
            .await
    }

    async fn refine_view(
        &self,
        input: &RefineInput,
        opts: CallOptions,
    ) -> Result<Reply<Refinement>, ReasoningError> {
        let sizes: Vec<(u32, u32)> = input
            .views
            .iter()
            .map(|v| (v.image.width, v.image.height))
            .collect();
        let views: Vec<_> = input
            .views
            .iter()
            .enumerate()
            .map(|(i, v)| {
                json!({"index": i, "yaw_in_scan_deg": v.yaw_in_scan_deg,
                       "width_px": v.image.width, "height_px": v.image.height})
            })
            .collect();
        let req = VlmRequest {
            prompt: Prompt::RefineView,
            input: json!({"sub_goal": input.sub_goal, "views": views}),
            images: view_images(&input.views),
        };
        self.client
            .call(req, opts, |v| prompts::validate_refine(v, &sizes))
            .await
    }

    async fn verify_progress(
        &self,
        input: &VerifyInput,
        opts: CallOptions,
    ) -> Result<Reply<Verification>, ReasoningError> {
        let ambiguous = input.association == AssociationKind::Ambiguous;
        let req = VlmRequest {
            prompt: Prompt::VerifyProgress,
            input: json!({
                "sub_goal": input.sub_goal,
                "association": association_name(input.association),
                "place": input.semantics,
                "history": input.history,
            }),
            images: input
                .visit
                .as_ref()
                .map(|s| view_images(&s.views))
                .unwrap_or_default(),
        };
        self.client
            .call(req, opts, |v| prompts::validate_verify(v, ambiguous))
            .await
    }

    async fn describe(
        &self,
        scan: &Scan,
        opts: CallOptions,
    ) -> Result<Reply<Signature>, ReasoningError> {
        let views: Vec<_> = scan
            .views
            .iter()
            .enumerate()
            .map(|(i, v)| json!({"index": i, "yaw_in_scan_deg": v.yaw_in_scan_deg}))
            .collect();
        let req = VlmRequest {
            prompt: Prompt::Describe,
            input: json!({"views": views}),
            images: view_images(&scan.views),
        };
        self.client
            .call(req, opts, prompts::validate_describe)
            .await
    }
}

/// Named backbones; `navi-rules` is always present.
pub struct Registry {
    backbones: BTreeMap<String, Arc<dyn Reasoner>>,
    cache: Cache,
}

impl Registry {
    /// Builds every configured backbone over one shared cache.
    pub fn from_config(
        cfg: &ReasoningConfig,
        evidence: Arc<dyn Evidence>,
    ) -> Result<Self, ReasoningError> {
        let cache = match (&cfg.redis_url, cfg.cache_enabled) {
            (Some(url), true) => Cache::new(
                url,
                CacheOptions {
                    prefix: cfg.cache_prefix.clone(),
                    ttl: cfg.cache_ttl,
                    ..CacheOptions::default()
                },
            )
            .map_err(|e| ReasoningError::Config(e.to_string()))?,
            _ => Cache::disabled(),
        };
        let mut backbones: BTreeMap<String, Arc<dyn Reasoner>> = BTreeMap::new();
        backbones.insert(
            RULES_BACKBONE.into(),
            Arc::new(RulesBackbone::new(RULES_BACKBONE, evidence.clone())),
        );
        for b in &cfg.backbones {
            let r: Arc<dyn Reasoner> = match b.kind {
                BackboneKind::Rules => Arc::new(RulesBackbone::new(&b.name, evidence.clone())),
                BackboneKind::Openai => Arc::new(VlmBackbone::new(b.clone(), cache.clone())?),
            };
            backbones.insert(b.name.clone(), r);
        }
        Ok(Registry { backbones, cache })
    }

    /// Only navi-rules, without perception.
    pub fn rules_only() -> Self {
        let mut backbones: BTreeMap<String, Arc<dyn Reasoner>> = BTreeMap::new();
        backbones.insert(
            RULES_BACKBONE.into(),
            Arc::new(RulesBackbone::new(RULES_BACKBONE, Arc::new(NoEvidence))),
        );
        Registry {
            backbones,
            cache: Cache::disabled(),
        }
    }

    pub fn get(&self, name: &str) -> Result<Arc<dyn Reasoner>, ReasoningError> {
        if name.trim().is_empty() {
            return Err(ReasoningError::invalid("backbone", "is empty"));
        }
        self.backbones
            .get(name)
            .cloned()
            .ok_or_else(|| ReasoningError::UnknownBackbone {
                name: navi_service::error::echo(name).into_owned(),
                known: self
                    .backbones
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    pub fn list(&self) -> Vec<BackboneInfo> {
        self.backbones.values().map(|b| b.info()).collect()
    }

    pub fn cache(&self) -> &Cache {
        &self.cache
    }
}
