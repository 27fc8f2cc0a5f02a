//! The gRPC face of the missions API: the same operations as REST, authenticated by
//! the `authorization` metadata (`Bearer navi_...`).

use crate::api::{Api, SubmitMission};
use crate::store::{Mission, MissionParameters, MissionState};
use navi_proto::v1;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

pub struct MissionsService {
    pub api: Arc<Api>,
}

fn wire_state(s: MissionState) -> v1::MissionState {
    match s {
        MissionState::Queued => v1::MissionState::Queued,
        MissionState::Dispatched => v1::MissionState::Dispatched,
        MissionState::Running => v1::MissionState::Running,
        MissionState::Paused => v1::MissionState::Paused,
        MissionState::Succeeded => v1::MissionState::Succeeded,
        MissionState::Failed => v1::MissionState::Failed,
        MissionState::Cancelled => v1::MissionState::Cancelled,
    }
}

fn state_of_wire(s: i32) -> Result<Option<&'static str>, Status> {
    let s = v1::MissionState::try_from(s)
        .map_err(|_| Status::invalid_argument("unknown mission state"))?;
    Ok(match s {
        v1::MissionState::Unspecified => None,
        v1::MissionState::Queued => Some("queued"),
        v1::MissionState::Dispatched => Some("dispatched"),
        v1::MissionState::Running => Some("running"),
        v1::MissionState::Paused => Some("paused"),
        v1::MissionState::Succeeded => Some("succeeded"),
        v1::MissionState::Failed => Some("failed"),
        v1::MissionState::Cancelled => Some("cancelled"),
    })
}

pub fn wire_mission(m: &Mission) -> v1::Mission {
    v1::Mission {
        mission_id: m.id.to_string(),
        robot_id: m.robot.clone(),
        instruction: m.instruction.clone(),
        state: wire_state(m.state) as i32,
        failure_reason: m.failure_reason.clone(),
        current_sub_goal: m.current_sub_goal,
        anchors: m.anchors,
        actions_used: m.actions_used,
        config: Some(v1::AgentConfig {
            hops: m.parameters.hops,
            max_actions: m.parameters.max_actions,
            use_cache: true,
        }),
    }
}

fn auth<T>(r: &Request<T>) -> Option<String> {
    r.metadata()
        .get("authorization")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
}

type WatchStream = Pin<Box<dyn Stream<Item = Result<v1::MissionEvent, Status>> + Send>>;

#[tonic::async_trait]
impl v1::missions_server::Missions for MissionsService {
    async fn submit_mission(
        &self,
        r: Request<v1::SubmitMissionRequest>,
    ) -> Result<Response<v1::Mission>, Status> {
        let p = self
            .api
            .principal(auth(&r).as_deref())
            .await
            .map_err(|e| e.status())?;
        let r = r.into_inner();
        let mut parameters = MissionParameters::default();
        if let Some(c) = r.config {
            parameters.hops = c.hops;
            if c.max_actions > 0 {
                parameters.max_actions = c.max_actions;
            }
        }
        if !r.backbone.is_empty() {
            parameters.backbone = r.backbone;
        }
        let key = (!r.idempotency_key.is_empty()).then_some(r.idempotency_key.as_str());
        let (m, _) = self
            .api
            .submit(
                &p,
                SubmitMission {
                    robot: r.robot_id,
                    instruction: r.instruction,
                    parameters,
                },
                key,
            )
            .await
            .map_err(|e| e.status())?;
        Ok(Response::new(wire_mission(&m)))
    }

    async fn get_mission(
        &self,
        r: Request<v1::GetMissionRequest>,
    ) -> Result<Response<v1::Mission>, Status> {
        let p = self
            .api
            .principal(auth(&r).as_deref())
            .await
            .map_err(|e| e.status())?;
        let m = self
            .api
            .get(&p, &r.into_inner().mission_id)
            .await
            .map_err(|e| e.status())?;
        Ok(Response::new(wire_mission(&m)))
    }

    async fn cancel_mission(
        &self,
        r: Request<v1::CancelMissionRequest>,
    ) -> Result<Response<v1::Mission>, Status> {
        let p = self
            .api
            .principal(auth(&r).as_deref())
            .await
            .map_err(|e| e.status())?;
        let m = self
            .api
            .cancel(&p, &r.into_inner().mission_id)
            .await
            .map_err(|e| e.status())?;
        Ok(Response::new(wire_mission(&m)))
    }

    async fn list_missions(
        &self,
        r: Request<v1::ListMissionsRequest>,
    ) -> Result<Response<v1::ListMissionsResponse>, Status> {
        let p = self
            .api
            .principal(auth(&r).as_deref())
            .await
            .map_err(|e| e.status())?;
        let r = r.into_inner();
        let state = state_of_wire(r.state)?;
        let size = (r.page_size > 0).then_some(r.page_size);
        let page = self
            .api
            .list(&p, Some(&r.robot_id), state, size, Some(&r.page_token))
            .await
            .map_err(|e| e.status())?;
        Ok(Response::new(v1::ListMissionsResponse {
            missions: page.missions.iter().map(wire_mission).collect(),
            next_page_token: page.next_page_token.unwrap_or_default(),
        }))
    }

    type WatchMissionStream = WatchStream;

    async fn watch_mission(
        &self,
        r: Request<v1::GetMissionRequest>,
    ) -> Result<Response<Self::WatchMissionStream>, Status> {
        let p = self
            .api
            .principal(auth(&r).as_deref())
            .await
            .map_err(|e| e.status())?;
        let m = self
            .api
            .get(&p, &r.into_inner().mission_id)
            .await
            .map_err(|e| e.status())?;
        let (tx, rx) = tokio::sync::mpsc::channel(32);
        let api = self.api.clone();
        tokio::spawn(async move {
            let mut after = 0u64;
            loop {
                let events = match api.events(&p, m.id, after).await {
                    Ok(e) => e,
                    Err(e) => {
                        let _ = tx.send(Err(e.status())).await;
                        return;
                    }
                };
                let current = match api.store.mission(p.tenant, m.id).await {
                    Ok(Some(m)) => m,
                    _ => return,
                };
                let mut terminal = false;
                for e in events {
                    after = e.seq;
                    terminal |= e.state.is_terminal();
                    let ev = v1::MissionEvent {
                        seq: e.seq,
                        mission: Some(wire_mission(&current)),
                        message: e.message,
                    };
                    if tx.send(Ok(ev)).await.is_err() {
                        return;
                    }
                }
                if terminal || *api.stopping.borrow() {
                    return;
                }
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn list_robots(
        &self,
        r: Request<v1::ListRobotsRequest>,
    ) -> Result<Response<v1::ListRobotsResponse>, Status> {
        let p = self
            .api
            .principal(auth(&r).as_deref())
            .await
            .map_err(|e| e.status())?;
        let robots = self.api.robots(&p).await.map_err(|e| e.status())?;
        Ok(Response::new(v1::ListRobotsResponse {
            robots: robots
                .iter()
                .map(|r| v1::Robot {
                    robot_id: r.name.clone(),
                    connection: r.connection.wire() as i32,
                    factsheet: r.factsheet.as_ref().map(|f| v1::Factsheet {
                        hfov_deg: f["hfov_deg"].as_f64().unwrap_or(0.0),
                        image_width: f["image_width"].as_u64().unwrap_or(0) as u32,
                        image_height: f["image_height"].as_u64().unwrap_or(0) as u32,
                        forward_step_m: f["forward_step_m"].as_f64().unwrap_or(0.0),
                        turn_step_deg: f["turn_step_deg"].as_f64().unwrap_or(0.0),
                        camera_height_m: f["camera_height_m"].as_f64().unwrap_or(0.0),
                    }),
                    active_mission_id: r
                        .active_mission_id
                        .map(|i| i.to_string())
                        .unwrap_or_default(),
                })
                .collect(),
        }))
    }
}
