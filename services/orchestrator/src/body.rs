//! Bodies: what the loop can do and see. A simulator session today, a robot link
//! later; the loop cannot tell them apart.

use navi_domain::{Action, BodySpec};
use navi_proto::v1;
use navi_proto::v1::environment_client::EnvironmentClient;
use navi_service::runner::Channel;

#[derive(Debug, thiserror::Error)]
pub enum BodyError {
    #[error("environment: {0}")]
    Rpc(#[from] tonic::Status),
    #[error("environment reply: {0}")]
    Reply(#[from] navi_proto::ConversionError),
}

/// The agent's body: an RGB camera and discrete motion. Nothing else.
#[tonic::async_trait]
pub trait Body: Send {
    fn spec(&self) -> BodySpec;
    fn instruction(&self) -> &str;
    /// The latest frame.
    fn frame(&self) -> &v1::Image;
    fn actions_remaining(&self) -> u32;
    fn episode_over(&self) -> bool;
    /// Executes one action and returns the new frame.
    async fn act(&mut self, action: Action) -> Result<&v1::Image, BodyError>;
}

/// A body in an Environment session (built-in simulator or any adapter).
pub struct EnvironmentBody {
    client: EnvironmentClient<Channel>,
    session_id: String,
    instruction: String,
    spec: BodySpec,
    frame: v1::Image,
    remaining: u32,
    over: bool,
}

impl EnvironmentBody {
    /// Opens a session on `split`/`episode_id`. Returns the body and its session id
    /// (the runner needs the id for the Evaluator; the loop never sees it).
    pub async fn reset(
        mut client: EnvironmentClient<Channel>,
        split: &str,
        episode_id: &str,
    ) -> Result<(EnvironmentBody, String), BodyError> {
        let r = client
            .reset(v1::ResetRequest {
                split: split.into(),
                episode_id: episode_id.into(),
            })
            .await?
            .into_inner();
        let spec: BodySpec = navi_proto::require(r.body, "reset.body")?.try_into()?;
        let obs = navi_proto::require(r.observation, "reset.observation")?;
        let frame = navi_proto::require(obs.rgb, "observation.rgb")?;
        let id = r.session_id.clone();
        Ok((
            EnvironmentBody {
                client,
                session_id: r.session_id,
                instruction: r.instruction,
                spec,
                frame,
                remaining: obs.actions_remaining,
                over: obs.episode_over,
            },
            id,
        ))
    }
}

#[tonic::async_trait]
impl Body for EnvironmentBody {
    fn spec(&self) -> BodySpec {
        self.spec
    }
    fn instruction(&self) -> &str {
        &self.instruction
    }
    fn frame(&self) -> &v1::Image {
        &self.frame
    }
    fn actions_remaining(&self) -> u32 {
        self.remaining
    }
    fn episode_over(&self) -> bool {
        self.over
    }
    async fn act(&mut self, action: Action) -> Result<&v1::Image, BodyError> {
        let r = self
            .client
            .step(v1::StepRequest {
                session_id: self.session_id.clone(),
                action: v1::Action::from(action) as i32,
            })
            .await?
            .into_inner();
        let obs = navi_proto::require(r.observation, "step.observation")?;
        self.frame = navi_proto::require(obs.rgb, "observation.rgb")?;
        self.remaining = obs.actions_remaining;
        self.over = obs.episode_over;
        Ok(&self.frame)
    }
}
