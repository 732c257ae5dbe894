//! The `rsu_discovery` node: a thin DDS wrapper around the discovery core
//! ([`rsu_pipeline::live`]).
//!
//! ```text
//! N x PointCloud2 (sensor_qos) ─┐  receive task: decode, place (/tf_static or site file),
//! /tf_static (latched) ─────────┤  sync by header stamp ─► FrameQueue (bounded; oldest and
//! <sensors_end_topic> StreamEnd ┘                           stale frames dropped, counted)
//!                                                                  │ worker thread
//!       ground warm-up, discovery (or source: detector) ◄──────────┘
//!   ─► /rsu/discovered (rsu_msgs/DiscoveredObjectArray), /rsu/detections (vision_msgs/Detection3DArray)
//!   ─► <end_topic> StreamEnd once the input ended and every frame is out
//!   ─► /diagnostics, ~/debug/processing_time_ms, ~/debug/pipeline_latency_ms (1 Hz / per frame)
//! ```
//!
//! With `source: detector` the objects are a trained checkpoint's boxes (`detector.checkpoint`),
//! each with the frame's non-ground points inside it, on the same topics: the tracker and
//! recorder take them as they take discovery's.
//!
//! Pipeline logic uses header stamps only; the wall clock serves the latency figures.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::ExitCode;
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use futures::StreamExt as _;
use rsu_msgs::rsu::{DiscoveredObjectArray, StreamEnd};
use rsu_msgs::sensor_msgs::PointCloud2;
use rsu_msgs::tf2_msgs::TFMessage;
use rsu_msgs::vision_msgs::Detection3DArray;
use rsu_node::diagnostics::{latency_ms_since, wall_now_ns};
use rsu_node::launch::Started;
use rsu_node::node::publish_reliable as publish;
use rsu_node::ros2_client::Publisher;
use rsu_node::{DiagnosticsOutputs, NodeStats, qos};
use rsu_perception::discovery::SiteMemory;
use rsu_perception::export::write_atomic;
use rsu_perception::ground::GroundModel;
use rsu_pipeline::edge::read_site;
use rsu_pipeline::live::{DiscoveryIntake, DiscoveryWorker, FrameQueue, IntakeFrame};
use rsu_pipeline::outputs::detections_of_discovered;
use rsu_pipeline::params::{DetectorSourceParams, DiscoveryNodeParams, SensorQos, Source, Valid};

/// The node's name (and its params-file section, `/rsu_discovery`).
pub const NODE_NAME: &str = rsu_pipeline::params::DISCOVERY_NODE;

/// History depth of the reliable sensor subscription (`sensor_qos: reliable`).
const RELIABLE_SENSOR_DEPTH: usize = 20;
/// How often the status goes out on /diagnostics.
const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);

/// What the worker thread shares with the receive task.
struct Shared {
    queue: FrameQueue<(IntakeFrame, i64)>,
    /// The input ended: discover what is left, then announce the end.
    end: bool,
    stop: bool,
}

type SharedState = Arc<(Mutex<Shared>, Condvar)>;

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The publishers the worker owns.
struct Outputs {
    discovered: Publisher<DiscoveredObjectArray>,
    detections: Publisher<Detection3DArray>,
    end: Publisher<StreamEnd>,
    diagnostics: Arc<DiagnosticsOutputs>,
    discovered_topic: String,
    node_name: String,
    /// The stage the per-frame time is reported as (`discovery` or `detector`).
    stage: &'static str,
}

/// Runs the node until SIGINT/SIGTERM.
pub async fn run(mut s: Started<DiscoveryNodeParams>) -> anyhow::Result<ExitCode> {
    let p: Valid<DiscoveryNodeParams> = s.valid.clone();
    let node_name = s.node.fully_qualified_name();
    let remapped: std::collections::BTreeMap<String, String> = p
        .sensor_topics
        .iter()
        .chain([
            &p.tf_static_topic,
            &p.sensors_end_topic,
            &p.discovered_topic,
            &p.detections_topic,
            &p.end_topic,
        ])
        .map(|t| (t.clone(), s.topic(t)))
        .collect();
    let topic = |t: &str| remapped.get(t).cloned().unwrap_or_else(|| t.to_owned());
    let site = if p.site_file.is_empty() {
        None
    } else {
        Some(read_site(Path::new(&p.site_file))?)
    };
    let ground = load_ground(&p.ground_model_file)?;
    let max_gap_ns = (p.max_sync_gap_ms * 1e6).round() as i64;
    let fixed_frame = (!p.fixed_frame.is_empty()).then(|| p.fixed_frame.clone());
    let mut intake = DiscoveryIntake::new(
        p.sensor_topics.clone(),
        site.as_ref(),
        fixed_frame,
        max_gap_ns,
    );
    let topics = intake.topics().to_vec();
    let worker = DiscoveryWorker::new(
        p.discovery.clone(),
        topics.clone(),
        max_gap_ns,
        p.ground_warmup_frames as usize,
        ground,
    )
    .context("discovery parameters")?
    .with_warmup_max_age_ns(max_age_ns(&p));
    let worker = match load_site_memory(&p.site_memory_file)? {
        Some(m) => worker.with_site_memory(m),
        None => worker,
    };
    let worker = match p.source {
        Source::Discovery => worker,
        Source::Detector => {
            worker.with_box_source(Box::new(load_detector(&p.detector)?), p.detector.prior())
        }
    };

    let sensor_qos = match p.sensor_qos {
        SensorQos::BestEffort => qos::sensor_input(),
        SensorQos::Reliable => qos::reliable(RELIABLE_SENSOR_DEPTH),
    };
    let mut clouds = Vec::with_capacity(topics.len());
    for t in &topics {
        clouds.push(
            s.node
                .create_subscription::<PointCloud2>(&topic(t), &sensor_qos)?,
        );
    }
    let tf_sub = s
        .node
        .create_subscription::<TFMessage>(&topic(&p.tf_static_topic), &qos::latched())?;
    let end_sub = s
        .node
        .create_subscription::<StreamEnd>(&topic(&p.sensors_end_topic), &qos::latched())?;
    let discovered_topic = topic(&p.discovered_topic);
    let outputs = Outputs {
        discovered: s
            .node
            .create_publisher(&discovered_topic, &qos::reliable_output())?,
        detections: s
            .node
            .create_publisher(&topic(&p.detections_topic), &qos::reliable_output())?,
        end: s
            .node
            .create_publisher(&topic(&p.end_topic), &qos::latched())?,
        diagnostics: Arc::new(DiagnosticsOutputs::new(&mut s.node)?),
        discovered_topic,
        node_name: node_name.clone(),
        stage: p.source.name(),
    };
    let diagnostics = Arc::clone(&outputs.diagnostics);
    let stats = Arc::new(Mutex::new(NodeStats::new(node_name.clone())));
    let shared: SharedState = Arc::new((
        Mutex::new(Shared {
            queue: FrameQueue::new(p.queue_depth_frames as usize, max_age_ns(&p)),
            end: false,
            stop: false,
        }),
        Condvar::new(),
    ));
    let worker_thread = {
        let (shared, stats) = (Arc::clone(&shared), Arc::clone(&stats));
        std::thread::Builder::new()
            .name("discovery".into())
            .spawn(move || work(worker, outputs, &shared, &stats))
            .context("starting the discovery thread")?
    };
    tracing::info!(node = %node_name, sensors = ?topics, source = p.source.name(), "discovering");

    // The receive task.
    let mut cloud_stream = futures::stream::select_all(
        clouds
            .iter()
            .enumerate()
            .map(|(i, sub)| sub.async_stream().map(move |r| (i, r)).boxed()),
    );
    let mut tf_stream = tf_sub.async_stream().boxed();
    let mut end_stream = end_sub.async_stream().boxed();
    let mut ticker = tokio::time::interval(DIAGNOSTICS_PERIOD);
    let mut end_check = tokio::time::interval(Duration::from_millis(50));
    let mut pending_end: Option<(Vec<u64>, Instant)> = None;
    let mut applied = (p.queue_depth_frames, p.max_frame_age_ms);
    let end_wait = Duration::from_secs_f64(p.end_wait_ms * 1e-3);
    loop {
        tokio::select! {
            Some((i, r)) = cloud_stream.next() => match r {
                Ok((cloud, _info)) => {
                    if let Some((_, deadline)) = &mut pending_end {
                        // Clouds are still coming in: the wait counts from the last of them.
                        *deadline = Instant::now() + end_wait;
                    }
                    let t0 = Instant::now();
                    let frames = intake.push(i, cloud);
                    let ms = t0.elapsed().as_secs_f64() * 1e3;
                    enqueue(&shared, &stats, frames);
                    lock(&stats).stage_ms("intake", ms);
                }
                Err(e) => {
                    lock(&stats).lose("clouds_unreadable", 1);
                    tracing::debug!("cannot take a cloud: {e}");
                }
            },
            Some(r) = tf_stream.next() => match r {
                Ok((tf, _)) => match intake.add_tf(&tf) {
                    Ok(frames) => enqueue(&shared, &stats, frames),
                    Err(e) => {
                        lock(&stats).lose("tf_rejected", 1);
                        tracing::warn!("rejected a /tf_static message: {e:#}");
                    }
                },
                Err(e) => tracing::debug!("cannot take /tf_static: {e}"),
            },
            Some(r) = end_stream.next() => if let Ok((end, _)) = r {
                let expected: Vec<u64> = topics
                    .iter()
                    .map(|t| end.count_of(&topic(t)).or_else(|| end.count_of(t)).unwrap_or(0))
                    .collect();
                tracing::info!(source = %end.source, ?expected, "input ended");
                pending_end = Some((expected, Instant::now() + end_wait));
            },
            _ = end_check.tick() => {}
            _ = ticker.tick() => {
                apply_runtime_params(&s.node, &mut applied, &shared);
                let mut st = lock(&stats);
                intake_counts(&intake, &topics, &mut st);
                st.set_count("queue_waiting", lock(&shared.0).queue.len() as u64);
                diagnostics.status(&mut st);
            }
            _ = s.shutdown.wait() => break,
        }
        if let Some((expected, deadline)) = &pending_end {
            let received = &intake.counts().received;
            let all_in = received.iter().zip(expected).all(|(r, e)| r >= e);
            if all_in || Instant::now() >= *deadline {
                let missing: u64 = received
                    .iter()
                    .zip(expected)
                    .map(|(r, e)| e.saturating_sub(*r))
                    .sum();
                if missing > 0 {
                    tracing::warn!(missing, "the input ended with clouds that never arrived");
                }
                lock(&stats).lose("clouds_missing_at_end", missing);
                let frames = intake.finish();
                enqueue(&shared, &stats, frames);
                let (m, cv) = &*shared;
                lock(m).end = true;
                cv.notify_all();
                pending_end = None;
            }
        }
    }

    // Stop: the worker finishes the frame in hand; the ground model is saved.
    {
        let (m, cv) = &*shared;
        lock(m).stop = true;
        cv.notify_all();
    }
    let worker = worker_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the discovery thread panicked"))?;
    if !p.ground_model_file.is_empty()
        && let Some(g) = worker.ground()
    {
        save_json(
            Path::new(&p.ground_model_file),
            &g.to_json().context("serialising the ground model")?,
            "ground model",
        )?;
    }
    if !p.site_memory_file.is_empty()
        && let Some(m) = worker.updated_site_memory()
    {
        save_json(
            Path::new(&p.site_memory_file),
            &m.to_json().context("serialising the site memory")?,
            "site memory",
        )?;
    }
    {
        let mut st = lock(&stats);
        intake_counts(&intake, &topics, &mut st);
        tracing::info!("{}", st.summary());
    }
    drop(cloud_stream);
    drop(tf_stream);
    drop(end_stream);
    drop(clouds);
    s.node.shutdown().await;
    Ok(ExitCode::SUCCESS)
}

/// Applies what a `ros2 param set` can change while running: the queue's depth and age limit
/// (every other parameter is read at start).
fn apply_runtime_params(node: &rsu_node::RosNode, applied: &mut (u32, f64), shared: &SharedState) {
    let Ok(now) = node.current_params::<DiscoveryNodeParams>() else {
        return;
    };
    let wanted = (now.queue_depth_frames, now.max_frame_age_ms);
    if wanted != *applied {
        lock(&shared.0)
            .queue
            .reconfigure(wanted.0 as usize, max_age_ns(&now));
        tracing::info!(
            queue_depth_frames = wanted.0,
            max_frame_age_ms = wanted.1,
            "parameters changed: applied"
        );
        *applied = wanted;
    }
}

fn max_age_ns(p: &DiscoveryNodeParams) -> Option<i64> {
    (p.max_frame_age_ms > 0.0).then(|| (p.max_frame_age_ms * 1e6).round() as i64)
}

/// The checkpoint of `source: detector`, ready to run on every frame.
fn load_detector(p: &DetectorSourceParams) -> anyhow::Result<rsu_detector::FrameDetector> {
    let detector =
        rsu_detector::FrameDetector::load(Path::new(&p.checkpoint), p.score_threshold as f32)
            .with_context(|| format!("detector.checkpoint {}", p.checkpoint))?;
    let m = detector.detector().manifest();
    tracing::info!(
        checkpoint = p.checkpoint,
        grid_cells = m.grid.cells(),
        calibrated = m.calibration.is_some(),
        score_threshold = p.score_threshold,
        "loaded the detector"
    );
    Ok(detector)
}

fn load_ground(path: &str) -> anyhow::Result<Option<GroundModel>> {
    if path.is_empty() || !Path::new(path).exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading ground_model_file {path}"))?;
    let g = GroundModel::from_json(&text)
        .with_context(|| format!("parsing ground_model_file {path}"))?;
    tracing::info!(path, "loaded the site's ground model: no warm-up");
    Ok(Some(g))
}

fn load_site_memory(path: &str) -> anyhow::Result<Option<SiteMemory>> {
    if path.is_empty() || !Path::new(path).exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading site_memory_file {path}"))?;
    let m =
        SiteMemory::from_json(&text).with_context(|| format!("parsing site_memory_file {path}"))?;
    tracing::info!(
        path,
        recordings = m.recordings,
        landmarks = m.landmarks.len(),
        "loaded the site memory"
    );
    Ok(Some(m))
}

/// Writes `text` to `path` atomically (a temporary file renamed over it).
fn save_json(path: &Path, text: &str, what: &str) -> anyhow::Result<()> {
    write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing the {what} {}", path.display()))?;
    tracing::info!(path = %path.display(), "saved the {what}");
    Ok(())
}

/// Copies the intake's counters into the stats.
fn intake_counts(intake: &DiscoveryIntake, topics: &[String], st: &mut NodeStats) {
    let c = intake.counts();
    let sync = intake.sync_stats();
    let malformed = intake.malformed();
    let non_finite = intake.all_non_finite();
    for (i, t) in topics.iter().enumerate() {
        st.set_count(&format!("clouds_in {t}"), c.received[i]);
        st.set_loss(&format!("clouds_malformed {t}"), malformed[i]);
        st.set_loss(&format!("clouds_unplaced {t}"), c.unplaced[i]);
        st.set_count(&format!("clouds_all_nan {t}"), non_finite[i]);
        st.set_count(
            &format!("frames_without {t}"),
            sync.missing.get(i).copied().unwrap_or(0),
        );
    }
    st.set_count("frames_synchronized", sync.groups);
    st.set_loss("clouds_late", sync.late);
    st.set_loss("clouds_duplicate", sync.duplicates);
    st.set_loss("clouds_out_of_step", sync.out_of_step);
    st.set_count("sync_restarts", sync.rebases);
    st.set_count("clouds_waiting_for_tf", intake.pending() as u64);
    if let Some(f) = intake.site_frame() {
        st.set_gauge("site_frame", f);
    }
}

/// Puts frames in the queue (counting any it drops) and wakes the worker.
fn enqueue(shared: &SharedState, stats: &Mutex<NodeStats>, frames: Vec<IntakeFrame>) {
    if frames.is_empty() {
        return;
    }
    let (m, cv) = &**shared;
    let mut dropped = 0;
    {
        let mut sh = lock(m);
        for f in frames {
            let stamp = f.frame.stamp_ns;
            if sh.queue.put(stamp, (f, wall_now_ns())).is_some() {
                dropped += 1;
            }
        }
    }
    cv.notify_all();
    if dropped > 0 {
        lock(stats).lose("frames_dropped_queue_full", dropped);
        tracing::warn!(
            dropped,
            "discovery is behind: dropped the oldest waiting frames"
        );
    }
}

/// The worker thread: takes frames, discovers, publishes; returns the worker (for its ground
/// model) when told to stop.
fn work(
    mut worker: DiscoveryWorker,
    out: Outputs,
    shared: &SharedState,
    stats: &Mutex<NodeStats>,
) -> DiscoveryWorker {
    let (m, cv) = &**shared;
    let mut published = 0_u64;
    let mut warmup_skipped = 0_u64;
    let mut last_stamp_ns = 0_i64;
    loop {
        let (item, stale, end) = {
            let mut sh = lock(m);
            loop {
                if sh.stop {
                    return worker;
                }
                let (item, stale) = sh.queue.take();
                if item.is_some() || stale > 0 {
                    break (item, stale, false);
                }
                if sh.end {
                    sh.end = false;
                    break (None, 0, true);
                }
                sh = cv.wait(sh).unwrap_or_else(PoisonError::into_inner);
            }
        };
        if stale > 0 {
            lock(stats).lose("frames_dropped_stale", stale);
        }
        let frames = match item {
            Some((_, (frame, _received_ns))) => {
                lock(stats).add("frames_in", 1);
                let t0 = Instant::now();
                let r = worker.push(frame);
                (r, t0)
            }
            None if end => (Ok(worker.finish()), Instant::now()),
            None => continue,
        };
        let (frames, t0) = frames;
        let frames = match frames {
            Ok(f) => f,
            Err(e) => {
                lock(stats).lose("frames_failed", 1);
                tracing::warn!("discovery refused a frame: {e}");
                Vec::new()
            }
        };
        let skipped = worker.warmup_skipped();
        if skipped > warmup_skipped {
            lock(stats).add("frames_skipped_warmup", skipped - warmup_skipped);
            warmup_skipped = skipped;
        }
        let n = frames.len().max(1) as f64;
        let per_frame_ms = t0.elapsed().as_secs_f64() * 1e3 / n;
        for f in frames {
            let stamp_ns = f.msg.header.stamp.to_nanos();
            let objects = f.msg.objects.len() as u64;
            let structure = u64::from(f.stats.site_structure);
            let completed = u64::from(f.stats.completed);
            let detections = detections_of_discovered(&f.msg);
            if publish(&out.discovered, f.msg) {
                published += 1;
                last_stamp_ns = stamp_ns;
            } else {
                lock(stats).lose("frames_not_published", 1);
            }
            if out.detections.publish(detections).is_err() {
                lock(stats).lose("detections_not_published", 1);
            }
            let latency_ms = latency_ms_since(stamp_ns);
            out.diagnostics.frame(per_frame_ms, latency_ms);
            let mut st = lock(stats);
            st.add("frames_out", 1);
            st.add("objects_out", objects);
            if structure > 0 {
                st.add("objects_site_structure", structure);
            }
            if completed > 0 {
                st.add("objects_completed", completed);
            }
            st.stage_ms(out.stage, per_frame_ms);
            st.latency_ms(latency_ms);
        }
        if end {
            let msg = StreamEnd {
                header: rsu_pipeline::convert::header(last_stamp_ns, ""),
                source: out.node_name.clone(),
                topics: vec![out.discovered_topic.clone()],
                counts: vec![published],
            };
            if out.end.publish(msg).is_err() {
                tracing::warn!("could not publish the end of the output");
            }
            let clustering: BTreeMap<&str, u64> =
                worker.clustering_errors().cloned().unwrap_or_default();
            tracing::info!(
                frames = published,
                ?clustering,
                "input ended: every frame is out"
            );
        }
    }
}
