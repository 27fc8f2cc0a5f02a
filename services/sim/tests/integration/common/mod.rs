//! Starts navi-sim in-process on port 0 (the same `run` the binary uses).

#![allow(dead_code)]

use navi_proto::v1::environment_client::EnvironmentClient;
use navi_proto::v1::evaluator_client::EvaluatorClient;
use navi_sim::SimConfig;
use tonic::transport::Channel;

pub struct SimHandle {
    pub env: EnvironmentClient<Channel>,
    pub eval: EvaluatorClient<Channel>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
    }
}

pub async fn spawn_sim(cfg: SimConfig) -> SimHandle {
    let listener = navi_service::runner::bind(&cfg.server).await.expect("bind");
    let addr = format!("http://{}", listener.local_addr().expect("addr"));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        navi_sim::run(cfg, listener, async {
            let _ = rx.await;
        })
        .await
        .expect("sim serves");
    });
    let channel = navi_service::runner::endpoint(&addr)
        .expect("endpoint")
        .connect()
        .await
        .expect("connect");
    SimHandle {
        env: EnvironmentClient::new(channel.clone()).max_decoding_message_size(64 << 20),
        eval: EvaluatorClient::new(channel),
        stop: Some(tx),
    }
}

pub fn real_opennav() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/r2r-ce/OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz")
}
