//! The `rsu_recorder` node: a thin DDS wrapper around the recorder core
//! ([`rsu_pipeline::RecorderCore`]) and the labels writer.
//!
//! ```text
//! /rsu/discovered (rsu_msgs/DiscoveredObjectArray, reliable)
//!   ─► RecorderCore: its own tracker (the tracker node's params) ─► tracklet ended
//!      ─► offline-grade refinement ─► labels of that tracklet's frames
//!   ─► output_dir/labels.json (nuScenes detection results, as `rsu label` writes it):
//!      rewritten atomically every `flush_every_frames` with the frames no open tracklet can
//!      still change; at the input's end (StreamEnd on `input_end_topic`) or SIGINT/SIGTERM the
//!      open tracklets are refined and every frame is written, then the other `formats`
//!      (nuscenes-tracking, openlabel) through the writers `rsu label --format` uses
//! ```
//!
//! Crash safety: every write goes to a temporary file that is then renamed, so `labels.json` is
//! always a complete file (SIGKILL loses only what was not yet settled). A restart resumes: the
//! frames of an existing `labels.json` are kept and not labeled again.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use futures::StreamExt as _;
use rsu_msgs::rsu::{DiscoveredObjectArray, StreamEnd};
use rsu_node::launch::Started;
use rsu_node::{DiagnosticsOutputs, NodeStats, qos};
use rsu_perception::labels::DetectionFile;
use rsu_pipeline::params::RecorderNodeParams;
use rsu_pipeline::{LabelSet, RecorderCore};
use serde_json::json;

/// The node's name (and its params-file section, `/rsu_recorder`).
pub const NODE_NAME: &str = rsu_pipeline::params::RECORDER_NODE;

/// History depth of the input subscription (bursts wait here rather than being overwritten).
const INPUT_DEPTH: usize = 128;
/// How often the status goes out on /diagnostics.
const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);

/// The labels being recorded and the core producing them.
pub struct Recording {
    params: RecorderNodeParams,
    core: RecorderCore,
    labels: LabelSet,
    /// Frames of a resumed file: kept as they are, never labeled again.
    resumed: BTreeSet<String>,
    path: PathBuf,
    since_flush: u32,
    frames: u64,
    site_frame: String,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl Recording {
    /// Starts recording into `params.output_dir` (created), resuming its `labels.json` if any.
    pub fn open(params: &RecorderNodeParams) -> anyhow::Result<Self> {
        let dir = Path::new(&params.output_dir);
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating output_dir {}", dir.display()))?;
        let path = dir.join("labels.json");
        let (labels, resumed) = if path.exists() {
            let file = DetectionFile::read(&path)
                .with_context(|| format!("resuming {}: not a labels file", path.display()))?;
            let resumed: BTreeSet<String> = file.results.keys().cloned().collect();
            tracing::info!(frames = resumed.len(), path = %path.display(), "resuming");
            (LabelSet::from_file(file), resumed)
        } else {
            (LabelSet::new(), BTreeSet::new())
        };
        Ok(Self {
            core: RecorderCore::new(params.tracker, params.refine)?,
            params: params.clone(),
            labels,
            resumed,
            path,
            since_flush: 0,
            frames: 0,
            site_frame: String::new(),
        })
    }

    /// The labels file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frames of the input recorded (resumed frames not included).
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Takes one frame: labels the tracklets it ended, and writes the settled frames every
    /// `flush_every_frames`.
    pub fn push(&mut self, msg: &DiscoveredObjectArray, stats: &mut NodeStats) {
        let stamp_ns = msg.header.stamp.to_nanos();
        if self.resumed.contains(&DetectionFile::token(stamp_ns)) {
            stats.add("frames_resumed_skipped", 1);
            return;
        }
        if self.site_frame.is_empty() {
            self.site_frame.clone_from(&msg.header.frame_id);
        }
        match self.core.push(msg) {
            Ok(boxes) => {
                self.labels.frame(stamp_ns, Vec::new());
                self.add(boxes);
                self.frames += 1;
            }
            Err(e) => {
                // As `rsu label` does: a frame-level error costs that frame, never the run.
                stats.lose("frames_dropped", 1);
                tracing::warn!(stamp_ns, "dropping frame: {e}");
                return;
            }
        }
        self.since_flush += 1;
        if self.since_flush >= self.params.flush_every_frames {
            self.since_flush = 0;
            let before = self.core.settled_before_ns();
            self.set_meta(false);
            match self.labels.write_settled(&self.path, before) {
                Ok(n) => stats.set_count("frames_written", n as u64),
                Err(e) => {
                    stats.lose("writes_failed", 1);
                    tracing::error!("writing {}: {e}", self.path.display());
                }
            }
        }
    }

    fn add(&mut self, boxes: Vec<rsu_perception::labels::DetectionBox>) {
        let resumed = &self.resumed;
        self.labels.add(
            boxes
                .into_iter()
                .filter(|b| !resumed.contains(&b.sample_token))
                .collect(),
        );
    }

    fn set_meta(&mut self, complete: bool) {
        let meta = self.labels.meta_mut();
        meta.insert("method".into(), json!("refined"));
        meta.insert("source".into(), json!(NODE_NAME));
        meta.insert("fixed_frame".into(), json!(self.site_frame));
        meta.insert("use_lidar".into(), json!(true));
        meta.insert("use_camera".into(), json!(false));
        meta.insert("complete".into(), json!(complete));
    }

    /// Ends the input: refines the open tracklets and writes every frame; the recording goes on
    /// with a fresh tracker for the next stream.
    pub fn finish(&mut self, stats: &mut NodeStats) -> anyhow::Result<()> {
        let fresh = RecorderCore::new(self.params.tracker, self.params.refine)?;
        let core = std::mem::replace(&mut self.core, fresh);
        match core.finish() {
            Ok(boxes) => self.add(boxes),
            Err(e) => {
                stats.lose("refinement_failed", 1);
                tracing::error!("offline refinement of the open tracklets failed: {e}");
            }
        }
        self.set_meta(true);
        self.labels
            .write(&self.path)
            .with_context(|| format!("writing {}", self.path.display()))?;
        stats.set_count("frames_written", self.labels.frames() as u64);
        stats.set_count("labels_written", self.labels.boxes() as u64);
        tracing::info!(
            frames = self.labels.frames(),
            labels = self.labels.boxes(),
            path = %self.path.display(),
            "labels written"
        );
        self.write_formats()
    }

    /// Writes `params.formats` beside labels.json, with the writers `rsu label --format` uses.
    fn write_formats(&self) -> anyhow::Result<()> {
        use rsu_perception::export::{frames, nuscenes_tracking, openlabel};
        let dir = Path::new(&self.params.output_dir);
        for format in &self.params.formats {
            match format.as_str() {
                "nuscenes-tracking" => {
                    let sub = dir.join("nuscenes-tracking");
                    std::fs::create_dir_all(&sub)
                        .with_context(|| format!("creating {}", sub.display()))?;
                    let path = sub.join("results.json");
                    let s = nuscenes_tracking::write(self.labels.file(), &path)
                        .with_context(|| format!("writing {}", path.display()))?;
                    tracing::info!(frames = s.frames, boxes = s.boxes, path = %path.display(), "nuScenes tracking results written");
                }
                "openlabel" => {
                    let sequence = frames::sequence_name(dir);
                    let info = openlabel::SequenceInfo {
                        sequence: &sequence,
                        bag: &self.params.input_topic,
                        site_frame: &self.site_frame,
                        method: "refined",
                        // The discovered objects carry no sensor poses: the site frame only.
                        sensors: &[],
                    };
                    let sub = dir.join("openlabel");
                    let path = openlabel::write(&sub, &info, self.labels.file())
                        .with_context(|| format!("writing OpenLABEL into {}", sub.display()))?;
                    tracing::info!(path = %path.display(), "OpenLABEL written");
                }
                _ => {} // nuscenes: labels.json itself
            }
        }
        Ok(())
    }
}

/// Runs the node until SIGINT/SIGTERM (or the input's end, with `exit_on_end`).
pub async fn run(mut s: Started<RecorderNodeParams>) -> anyhow::Result<ExitCode> {
    let p = s.valid.clone().into_inner();
    let node_name = s.node.fully_qualified_name();
    let input_topic = s.topic(&p.input_topic);
    let input_end_topic = s.topic(&p.input_end_topic);
    let mut rec = Recording::open(&p)?;
    let input = s
        .node
        .create_subscription::<DiscoveredObjectArray>(&input_topic, &qos::reliable(INPUT_DEPTH))?;
    let end_sub = s
        .node
        .create_subscription::<StreamEnd>(&input_end_topic, &qos::latched())?;
    let diagnostics = DiagnosticsOutputs::new(&mut s.node)?;
    let mut stats = NodeStats::new(node_name.clone());
    stats.lose("frames_missing_at_end", 0);
    tracing::info!(node = %node_name, labels = %rec.path().display(), "recording");

    let mut stream = input.async_stream().boxed();
    let mut end_stream = end_sub.async_stream().boxed();
    let mut ticker = tokio::time::interval(DIAGNOSTICS_PERIOD);
    let mut end_check = tokio::time::interval(Duration::from_millis(50));
    let end_wait = Duration::from_secs_f64(p.end_wait_ms * 1e-3);
    let mut received = 0_u64;
    let mut pending_end: Option<(u64, Instant)> = None;
    let mut ended = false;
    loop {
        tokio::select! {
            Some(r) = stream.next() => match r {
                Ok((msg, _)) => {
                    received += 1;
                    if let Some((_, deadline)) = &mut pending_end {
                        // Frames are still coming in: the wait counts from the last of them.
                        *deadline = Instant::now() + end_wait;
                    }
                    stats.add("frames_in", 1);
                    let t0 = Instant::now();
                    tokio::task::block_in_place(|| rec.push(&msg, &mut stats));
                    let ms = t0.elapsed().as_secs_f64() * 1e3;
                    stats.stage_ms("recording", ms);
                    diagnostics.frame(ms, rsu_node::diagnostics::latency_ms_since(msg.header.stamp.to_nanos()));
                }
                Err(e) => {
                    stats.lose("frames_unreadable", 1);
                    tracing::debug!("cannot take a frame: {e}");
                }
            },
            Some(r) = end_stream.next() => if let Ok((end, _)) = r {
                let expected = end.count_of(&input_topic).unwrap_or(0);
                tracing::info!(source = %end.source, expected, received, "input ended");
                pending_end = Some((expected, Instant::now() + end_wait));
            },
            _ = end_check.tick() => {}
            _ = ticker.tick() => diagnostics.status(&mut stats),
            _ = s.shutdown.wait() => break,
        }
        if let Some((expected, deadline)) = pending_end
            && (received >= expected || Instant::now() >= deadline)
        {
            let missing = expected.saturating_sub(received);
            if missing > 0 {
                tracing::warn!(missing, "the input ended with frames that never arrived");
            }
            stats.lose("frames_missing_at_end", missing);
            stats.set_count("frames_expected", expected);
            tokio::task::block_in_place(|| rec.finish(&mut stats))?;
            pending_end = None;
            received = 0;
            ended = true;
            if p.exit_on_end {
                break;
            }
        }
    }
    if !ended || !p.exit_on_end {
        // SIGINT / SIGTERM: refine what is open and write everything received.
        tokio::task::block_in_place(|| rec.finish(&mut stats))?;
    }
    tracing::info!("{}", stats.summary());
    drop(stream);
    drop(end_stream);
    drop(input);
    s.node.shutdown().await;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rsu_perception::refine::{PipelineParams, RefineParams, run_sequence};
    use rsu_perception::sim::{
        DEFAULT_SCENARIO, DEFAULT_SEED, Scenario, Simulator, site_sync_frame,
    };
    use rsu_perception::track::TrackerParams;
    use rsu_pipeline::Method;
    use rsu_pipeline::convert::{ObjectFrame, to_discovered_msg};

    /// 3 s of the default crossing as the discovery node publishes it.
    fn discovered() -> Vec<DiscoveredObjectArray> {
        let scenario = Scenario::load(DEFAULT_SCENARIO).expect("shipped scenario");
        let mut sim = Simulator::new(scenario, DEFAULT_SEED).expect("simulator");
        let site = sim.site();
        let params = PipelineParams {
            discovery: Method::Refined.params(60.0, false),
            num_sensors: site.sensors.len() as u32,
            tracker: TrackerParams::default(),
            refine: RefineParams::default(),
        };
        let frames: Vec<_> = (0..30)
            .map(|_| site_sync_frame(&sim.next_frame(), &site))
            .collect();
        let result = run_sequence(frames, &params, &mut || 0.0).expect("pipeline runs");
        let names = vec!["lidar_0".to_owned(), "lidar_1".to_owned()];
        result
            .frames
            .iter()
            .map(|f| {
                let frame = ObjectFrame {
                    stamp_ns: f.stamp_ns,
                    objects: f.objects.clone(),
                };
                to_discovered_msg(&frame, "site", &names)
            })
            .collect()
    }

    #[test]
    fn the_recorder_writes_its_formats_through_the_label_writers() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("rec");
        let params = RecorderNodeParams {
            output_dir: out.display().to_string(),
            formats: vec![
                "nuscenes".into(),
                "nuscenes-tracking".into(),
                "openlabel".into(),
            ],
            ..RecorderNodeParams::default()
        };
        let mut rec = Recording::open(&params).unwrap();
        let mut stats = NodeStats::new(NODE_NAME);
        for m in discovered() {
            rec.push(&m, &mut stats);
        }
        rec.finish(&mut stats).unwrap();
        let labels = DetectionFile::read(&out.join("labels.json")).unwrap();
        assert_eq!(labels.results.len(), 30);
        // The tracking results are what the shared writer makes of labels.json (labels.json read
        // back differs in the last digit of some floats, so ids and counts are compared).
        let again = dir.path().join("again.json");
        rsu_perception::export::nuscenes_tracking::write(&labels, &again).unwrap();
        let ids = |p: &Path| -> Vec<(String, Vec<String>)> {
            let v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
            let results = v["results"].as_object().unwrap();
            results
                .iter()
                .map(|(k, boxes)| {
                    let ids = boxes.as_array().unwrap().iter();
                    (
                        k.clone(),
                        ids.map(|b| b["tracking_id"].to_string()).collect(),
                    )
                })
                .collect()
        };
        let written = ids(&out.join("nuscenes-tracking/results.json"));
        assert_eq!(written, ids(&again));
        assert!(written.iter().map(|(_, v)| v.len()).sum::<usize>() > 30);
        let doc = rsu_perception::openlabel::Document::from_slice(
            &std::fs::read(out.join("openlabel/rec.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(doc.openlabel.frames.len(), 30);
        let tracks: BTreeSet<&str> = labels
            .results
            .values()
            .flatten()
            .filter_map(|b| b.track_id.as_deref())
            .collect();
        assert!(!tracks.is_empty());
        assert_eq!(doc.openlabel.objects.len(), tracks.len());
        assert!(doc.openlabel.coordinate_systems.contains_key("site"));
    }

    #[test]
    fn point_cloud_formats_are_refused_with_the_way_to_get_them() {
        use rsu_pipeline::params::Validate as _;
        let params = RecorderNodeParams {
            formats: vec!["kitti".into()],
            ..RecorderNodeParams::default()
        };
        let e = params.validate().unwrap_err().to_string();
        assert!(
            e.contains("formats") && e.contains("rsu label --format kitti"),
            "{e}"
        );
    }
}
