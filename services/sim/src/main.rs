//! `navi-sim`: generate, render, benchmark, export and serve the built-in simulator.

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use navi_sim::benchmark::{self, Split};
use navi_sim::{SimConfig, service};
use navi_world::{Pose, RenderConfig, Renderer};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "navi-sim",
    version,
    about = "The built-in indoor simulator of Navi"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct Common {
    /// Base seed of the built-in benchmark.
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Turn step in degrees (15 for R2R-CE; 30 with 0.5 m for the paper's robots).
    #[arg(long, default_value_t = 15.0)]
    turn_step_deg: f32,
    #[arg(long, default_value_t = 0.25)]
    forward_step_m: f32,
    #[arg(long, default_value_t = 500)]
    max_actions: usize,
}

impl Common {
    fn motion(&self) -> navi_world::MotionConfig {
        navi_world::MotionConfig {
            forward_step_m: self.forward_step_m,
            turn_step_deg: self.turn_step_deg,
            actuation_noise: None,
            sliding: true,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Write a split's episodes and ground truth in the R2R-CE format.
    Generate {
        #[arg(long, default_value = "val_unseen")]
        split: String,
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        common: Common,
    },
    /// Render an episode's start view, a six-view contact sheet and a top-down map.
    Render {
        #[arg(long)]
        episode: u64,
        #[arg(long, default_value = "val_unseen")]
        split: String,
        /// The start view (PNG).
        #[arg(long)]
        out: PathBuf,
        /// Six views at 0, 60, ..., 300 degrees, in a 3x2 sheet (PNG).
        #[arg(long)]
        sheet: Option<PathBuf>,
        /// Top-down map with the reference path (PNG).
        #[arg(long)]
        map: Option<PathBuf>,
        #[command(flatten)]
        common: Common,
    },
    /// Measure rendering throughput and step latency on one core.
    Bench {
        #[arg(long)]
        json: bool,
        #[arg(long, default_value_t = 3000)]
        frames: usize,
        #[arg(long, default_value_t = 224)]
        width: usize,
        #[arg(long, default_value_t = 224)]
        height: usize,
        #[command(flatten)]
        common: Common,
    },
    /// Export RGB and per-pixel labels from train scenes for perception training.
    ExportDataset {
        #[arg(long, default_value = "train")]
        split: String,
        #[arg(long, default_value_t = 1000)]
        images: usize,
        #[arg(long)]
        out: PathBuf,
        /// Share of every scene's views rendered with plain surfaces (each surface in
        /// its texture's mean colour), so a model also learns classes without texture.
        #[arg(long, default_value_t = 0.0)]
        plain_fraction: f64,
        #[command(flatten)]
        common: Common,
    },
    /// Serve Environment and Evaluator over gRPC (config from NAVI_SIM_*).
    Serve,
}

fn write_png(path: &Path, w: usize, h: usize, rgb: &[u8]) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let png = service::encode_png(w as u32, h as u32, rgb)?;
    std::fs::write(path, png).with_context(|| format!("writing {}", path.display()))
}

fn write_gray_png(path: &Path, w: usize, h: usize, px: &[u8]) -> anyhow::Result<()> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header()?;
        wr.write_image_data(px)?;
    }
    std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))
}

fn contact_sheet(
    world: &navi_world::World,
    start: &Pose,
    cfg: &RenderConfig,
) -> anyhow::Result<(usize, usize, Vec<u8>)> {
    let mut r = Renderer::new(cfg.clone())?;
    let (w, h) = (cfg.width, cfg.height);
    let gap = 4;
    let (sw, sh) = (3 * w + 2 * gap, 2 * h + gap);
    let mut sheet = vec![255u8; sw * sh * 3];
    for k in 0..6 {
        let mut pose = *start;
        pose.yaw_rad = start.yaw_rad + (k as f32 * 60.0).to_radians();
        let frame = r.render(world, &pose);
        let (ox, oy) = ((k % 3) * (w + gap), (k / 3) * (h + gap));
        for y in 0..h {
            let src = &frame.rgb[y * w * 3..(y + 1) * w * 3];
            let dst = ((oy + y) * sw + ox) * 3;
            sheet[dst..dst + w * 3].copy_from_slice(src);
        }
    }
    Ok((sw, sh, sheet))
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

async fn bench(
    json: bool,
    frames: usize,
    width: usize,
    height: usize,
    common: &Common,
) -> anyhow::Result<()> {
    use rand::SeedableRng;
    let split = Split::ValUnseen;
    let cfg = RenderConfig {
        width,
        height,
        ..RenderConfig::default()
    };
    let mut renderer = Renderer::new(cfg.clone())?;
    let scenes = 3u64;
    let worlds: Vec<navi_world::World> = (0..scenes)
        .map(|i| benchmark::build_world(&benchmark::scene_id(split, common.seed, i)))
        .collect::<Result<_, _>>()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(common.seed);
    let mut poses = Vec::new();
    for (wi, w) in worlds.iter().enumerate() {
        for _ in 0..64 {
            let p = w
                .nav()
                .sample_navigable(&mut rng)
                .context("no navigable cell")?;
            let yaw = rand::Rng::random_range(&mut rng, 0.0..std::f32::consts::TAU);
            poses.push((wi, Pose::new(p[0], p[2], yaw)));
        }
    }
    // Rendering throughput: frames over random views of several scenes.
    for (wi, p) in poses.iter().take(32) {
        renderer.render(&worlds[*wi], p);
    }
    let t = Instant::now();
    let mut checksum = 0u64;
    for i in 0..frames {
        let (wi, p) = &poses[i % poses.len()];
        checksum = checksum.wrapping_add(u64::from(renderer.render(&worlds[*wi], p).rgb[i % 97]));
    }
    let secs = t.elapsed().as_secs_f64();
    let fps = frames as f64 / secs;
    // Step latency: one action (motion with collision) plus the new frame.
    let motion = common.motion();
    let mut pose = poses[0].1;
    let world = &worlds[poses[0].0];
    let mut lat = Vec::with_capacity(frames);
    let actions = [
        navi_world::Action::MoveForward,
        navi_world::Action::MoveForward,
        navi_world::Action::TurnLeft,
    ];
    for i in 0..frames {
        let t = Instant::now();
        pose = navi_world::step(world.nav(), &pose, actions[i % 3], &motion).pose;
        checksum = checksum.wrapping_add(u64::from(renderer.render(world, &pose).rgb[0]));
        lat.push(t.elapsed().as_secs_f64() * 1e3);
    }
    lat.sort_by(f64::total_cmp);
    let grpc = grpc_step_latency(frames.min(2000), common).await?;
    let report = serde_json::json!({
        "grpc_step_p50_ms": percentile(&grpc, 0.5),
        "grpc_step_p99_ms": percentile(&grpc, 0.99),
        "fps": fps,
        "frames": frames,
        "width": width,
        "height": height,
        "threads": 1,
        "step_p50_ms": percentile(&lat, 0.5),
        "step_p99_ms": percentile(&lat, 0.99),
        "scenes": scenes,
        "checksum": checksum,
    });
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{frames} frames at {width}x{height} on one thread: {fps:.0} frames/s; step (motion + render) p50 {:.3} ms, p99 {:.3} ms; over gRPC (loopback, raw RGB) p50 {:.3} ms, p99 {:.3} ms",
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            percentile(&grpc, 0.5),
            percentile(&grpc, 0.99)
        );
    }
    Ok(())
}

/// Step round trips through the real gRPC service on loopback (one client, serial).
async fn grpc_step_latency(n: usize, common: &Common) -> anyhow::Result<Vec<f64>> {
    use navi_proto::v1::{Action, ResetRequest, StepRequest};
    let cfg = SimConfig {
        seed: common.seed,
        episodes_per_split: 1,
        max_actions: (n + 1) as u32,
        ..SimConfig::default()
    };
    let listener = navi_service::runner::bind(&cfg.server).await?;
    let addr = format!("http://{}", listener.local_addr()?);
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(navi_sim::run(cfg, listener, async {
        let _ = rx.await;
    }));
    let channel = navi_service::runner::endpoint(&addr)?.connect().await?;
    let mut env = navi_proto::v1::environment_client::EnvironmentClient::new(channel)
        .max_decoding_message_size(64 << 20);
    let reset = env
        .reset(ResetRequest {
            split: "val_unseen".into(),
            episode_id: "0".into(),
        })
        .await?
        .into_inner();
    let mut lat = Vec::with_capacity(n);
    for i in 0..n {
        let action = if i % 2 == 0 {
            Action::TurnLeft
        } else {
            Action::TurnRight
        };
        let t = Instant::now();
        env.step(StepRequest {
            session_id: reset.session_id.clone(),
            action: action as i32,
        })
        .await?;
        lat.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let _ = tx.send(());
    server.await??;
    lat.sort_by(f64::total_cmp);
    Ok(lat)
}

fn export(
    split: &str,
    images: usize,
    plain_fraction: f64,
    out: &Path,
    common: &Common,
) -> anyhow::Result<()> {
    let split = Split::parse(split)?;
    if !(0.0..=1.0).contains(&plain_fraction) {
        bail!("--plain-fraction must be within [0, 1] (got {plain_fraction})");
    }
    if split != Split::Train {
        bail!(
            "perception training data comes from train scenes only (got --split {})",
            split.name()
        );
    }
    std::fs::create_dir_all(out.join("rgb"))?;
    std::fs::create_dir_all(out.join("labels"))?;
    let cfg = RenderConfig::default();
    let scenes = split.scenes() as usize;
    let per_scene = images.div_ceil(scenes);
    let mut index = String::new();
    let mut n = 0usize;
    for s in 0..scenes {
        if n >= images {
            break;
        }
        let scene = benchmark::scene_id(split, common.seed, s as u64);
        let world = benchmark::build_world(&scene)?;
        let take = per_scene.min(images - n);
        let plain_take = (take as f64 * plain_fraction).round() as usize;
        let mut views = navi_world::sample_labelled_views(
            &world,
            take - plain_take,
            common.seed ^ s as u64,
            &cfg,
        )?
        .into_iter()
        .map(|v| (v, false))
        .collect::<Vec<_>>();
        if plain_take > 0 {
            let mut plain = world;
            plain.plain_surfaces();
            // Other poses than the textured views (another seed), the same scene.
            let seed = (common.seed ^ s as u64).wrapping_add(0x9e37_79b9);
            let more = navi_world::sample_labelled_views(&plain, plain_take, seed, &cfg)?;
            views.extend(more.into_iter().map(|v| (v, true)));
        }
        for (v, plain) in views {
            let name = format!("{n:06}.png");
            write_png(&out.join("rgb").join(&name), v.width, v.height, &v.rgb)?;
            write_gray_png(
                &out.join("labels").join(&name),
                v.width,
                v.height,
                &v.labels,
            )?;
            let room = v.room.map(|r| serde_json::to_value(r).unwrap_or_default());
            index.push_str(&serde_json::to_string(&serde_json::json!({
                "rgb": format!("rgb/{name}"),
                "labels": format!("labels/{name}"),
                "room": room,
                "scene_id": scene,
                "plain_surfaces": plain,
            }))?);
            index.push('\n');
            n += 1;
        }
    }
    std::fs::write(out.join("index.jsonl"), index)?;
    let classes: Vec<serde_json::Value> = (0..=255u8)
        .map(|l| (l, navi_world::label_name(l)))
        .filter(|(_, name)| *name != "unknown")
        .map(|(l, name)| serde_json::json!({"label": l, "name": name}))
        .collect();
    std::fs::write(
        out.join("classes.json"),
        serde_json::to_string_pretty(&classes)?,
    )?;
    println!(
        "wrote {n} images from {} train scenes to {}",
        scenes.min(n.div_ceil(per_scene.max(1))),
        out.display()
    );
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Generate {
            split,
            episodes,
            out,
            common,
        } => {
            let split = Split::parse(&split)?;
            let (file, gt) = tokio::task::spawn_blocking(move || {
                benchmark::generate(
                    split,
                    episodes,
                    common.seed,
                    &common.motion(),
                    common.max_actions,
                )
            })
            .await??;
            std::fs::create_dir_all(&out)?;
            let ep_path = out.join(format!("{}.json.gz", split.name()));
            let gt_path = out.join(format!("{}_gt.json.gz", split.name()));
            navi_episodes::format::write_episodes(&ep_path, &file)?;
            navi_episodes::format::write_ground_truth(&gt_path, &gt)?;
            println!(
                "wrote {} episodes to {} and {}",
                file.episodes.len(),
                ep_path.display(),
                gt_path.display()
            );
        }
        Command::Render {
            episode,
            split,
            out,
            sheet,
            map,
            common,
        } => {
            let split = Split::parse(&split)?;
            let (ep, _gt, world) = benchmark::generate_one(
                split,
                episode,
                common.seed,
                &common.motion(),
                common.max_actions,
            )?;
            let start = Pose::new(ep.start_position[0], ep.start_position[2], ep.start_yaw());
            let cfg = RenderConfig::default();
            let mut r = Renderer::new(cfg.clone())?;
            let f = r.render(&world, &start);
            write_png(&out, f.width, f.height, &f.rgb)?;
            println!(
                "episode {episode} ({}): {}",
                ep.scene_id, ep.instruction.instruction_text
            );
            println!("start view: {}", out.display());
            if let Some(path) = sheet {
                let (w, h, px) = contact_sheet(&world, &start, &cfg)?;
                write_png(&path, w, h, &px)?;
                println!("six-view sheet: {}", path.display());
            }
            if let Some(path) = map {
                let img = service::draw_map(&world, &ep.reference_path, &[start]);
                write_png(&path, img.width, img.height, &img.data)?;
                println!("top-down map: {}", path.display());
            }
        }
        Command::Bench {
            json,
            frames,
            width,
            height,
            common,
        } => bench(json, frames.max(1), width, height, &common).await?,
        Command::ExportDataset {
            split,
            images,
            out,
            plain_fraction,
            common,
        } => export(&split, images, plain_fraction, &out, &common)?,
        Command::Serve => {
            let src = navi_service::EnvSource::from_process()?;
            src.check_known()?;
            let global = navi_service::GlobalConfig::from_source(&src)?;
            let cfg = SimConfig::from_source(&src)?;
            let _guard = navi_service::telemetry::init(&global, "navi-sim")?;
            let listener = navi_service::runner::bind(&cfg.server).await?;
            navi_sim::run(cfg, listener, navi_service::shutdown_signal()).await?;
        }
    }
    Ok(())
}
