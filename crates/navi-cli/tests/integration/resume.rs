//! Crash-resume of one episode: the loop commits a record per cycle; a second run on a
//! fresh session of the same episode, given the first records, replays their actions,
//! rebuilds the graph and carries on from there.

use navi_cli::cluster::{Cluster, ClusterOptions};
use navi_orchestrator::record::{CycleRecord, CycleSink, MemorySink};
use navi_orchestrator::{AgentConfig, EnvironmentBody, run_episode_with};

/// A sink that fails after `n` commits, as a worker that dies mid-episode.
struct DiesAfter {
    n: usize,
    kept: Vec<CycleRecord>,
}

#[tonic::async_trait]
impl CycleSink for DiesAfter {
    async fn commit(&mut self, record: &CycleRecord) -> Result<(), String> {
        if self.kept.len() >= self.n {
            return Err("worker died".into());
        }
        self.kept.push(record.clone());
        Ok(())
    }
}

/// Episodes the test may look through for one long enough to be interrupted.
const EPISODES: usize = 5;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_interrupted_episode_resumes_from_its_committed_cycles() {
    let cluster = Cluster::start(ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: EPISODES,
            max_actions: 240,
            ..navi_sim::SimConfig::default()
        },
        ..Default::default()
    })
    .await
    .expect("cluster");
    let cfg = AgentConfig {
        backbone: "emulator".into(),
        ..Default::default()
    };
    let mut services = cluster.services.clone();

    // First run: dies when it tries to commit its fourth cycle. An episode the agent
    // finishes in fewer cycles (which depends on the shipped perception model) never
    // reaches that commit: the first episode that does is the one resumed.
    let mut dying = DiesAfter {
        n: 3,
        kept: Vec::new(),
    };
    let mut episode = None;
    for id in 0..EPISODES {
        let (mut body, _) =
            EnvironmentBody::reset(cluster.env.clone(), "val_unseen", &id.to_string())
                .await
                .expect("reset");
        dying.kept.clear();
        match run_episode_with(&mut body, &mut services, &cfg, &mut dying, &[]).await {
            Err(err) => {
                assert!(err.to_string().contains("worker died"), "{err}");
                episode = Some(id.to_string());
                break;
            }
            Ok(_) => continue,
        }
    }
    let episode = episode.expect("an episode of four or more cycles among the first five");
    assert_eq!(dying.kept.len(), 3);
    assert_eq!(dying.kept[0].cycle, 0);
    assert!(
        !dying.kept[0].anchors.is_empty(),
        "the start place is recorded"
    );
    assert!(
        !dying.kept[0].anchors[0].descriptor.is_empty()
            && dying.kept[0].anchors[0].views_jpeg.len() == 6
    );
    let committed: usize = dying.kept.iter().map(|r| r.actions.len()).sum();
    assert!(committed > 20, "scans alone take 20 turns: {committed}");

    // Second run on a fresh session: resumes from the three committed cycles.
    let (mut body, _) = EnvironmentBody::reset(cluster.env.clone(), "val_unseen", &episode)
        .await
        .expect("reset");
    let mut sink = MemorySink::default();
    let out = run_episode_with(&mut body, &mut services, &cfg, &mut sink, &dying.kept)
        .await
        .expect("resumed episode");
    assert_eq!(out.resumed, 1);
    let anchors_before: usize = dying.kept.iter().map(|r| r.anchors.len()).sum();
    assert!(out.anchors >= anchors_before, "the graph was rebuilt");
    if let Some(first) = sink.records.first() {
        assert_eq!(
            first.cycle,
            dying.kept.last().map(|r| r.cycle + 1).unwrap_or(0),
            "cycle numbers go on from the last committed one"
        );
        // Anchor ids continue too: no id is created twice.
        let mut ids: Vec<&str> = dying
            .kept
            .iter()
            .chain(sink.records.iter())
            .flat_map(|r| r.anchors.iter().map(|a| a.anchor_id.as_str()))
            .collect();
        let n = ids.len();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), n, "anchor ids are unique across the resume");
    }
    // The replay restored the body: the actions it had were spent already.
    use navi_orchestrator::Body as _;
    assert!(body.actions_remaining() <= 240 - committed as u32);
}
