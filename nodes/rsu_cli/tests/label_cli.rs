//! End-to-end tests of `rsu label` (and `rsu render`) on bags the simulator writes: labels for
//! every frame, byte-identical reruns, damaged and incomplete bags, the start-up errors, and the
//! queues of heavy vehicles of `config/scenarios/truck_queue.yaml`.

#![allow(clippy::unwrap_used)] // test helpers: a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rsu_bag::{BagReader, BagWriter, ReadFilter, WriterOptions};
use rsu_perception::eval::{EvalConfig, EvalResult, evaluate};
use rsu_perception::labels::DetectionFile;

/// Simulator seed of these tests.
const SEED: &str = "7";

fn rsu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rsu"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap()
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Simulates `duration_s` of the default crossing into `dir` (bag, gt.json, site.yaml).
fn simulate(dir: &Path, duration_s: &str) {
    ok(&rsu(&[
        "simulate",
        "--duration-s",
        duration_s,
        "--seed",
        SEED,
        "--out",
        dir.to_str().unwrap(),
    ]));
}

fn label(bag: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "label",
        "--bag",
        bag.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    rsu(&args)
}

fn sim_once() -> PathBuf {
    // One simulation shared by the tests of this file (tests run in parallel: first one wins).
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        // Under the target directory (reused and overwritten by the next run, not left in /tmp).
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("rsu_label_cli_sim");
        if dir.exists() {
            std::fs::remove_dir_all(&dir).unwrap();
        }
        simulate(&dir, "3");
        dir
    })
    .clone()
}

#[test]
fn labels_every_frame_and_finds_most_vehicles() {
    let sim = sim_once();
    let out = tempfile::tempdir().unwrap();
    ok(&label(&sim.join("bag"), out.path(), &[]));
    let labels = DetectionFile::read(&out.path().join("labels.json")).unwrap();
    let gt = DetectionFile::read(&sim.join("gt.json")).unwrap();
    assert_eq!(
        labels.results.keys().collect::<Vec<_>>(),
        gt.results.keys().collect::<Vec<_>>(),
        "one key per frame"
    );
    let r = evaluate(&gt, &labels, &EvalConfig::default()).unwrap();
    // The demo's 10 s run gives mAP ~0.79 and recall ~0.88; a 3 s run is noisier but not far off.
    assert!(r.map > 0.5, "mAP {}", r.map);
    assert!(r.recall_bev_iou03 > 0.6, "recall {}", r.recall_bev_iou03);
    assert!(
        r.precision_bev_iou03 > 0.6,
        "precision {}",
        r.precision_bev_iou03
    );
}

#[test]
fn the_same_bag_gives_byte_identical_labels_with_one_or_many_threads() {
    let sim = sim_once();
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    ok(&label(
        &sim.join("bag"),
        a.path(),
        &["--method", "multiscale-3f"],
    ));
    let out = Command::new(env!("CARGO_BIN_EXE_rsu"))
        .args([
            "label",
            "--bag",
            sim.join("bag").to_str().unwrap(),
            "--out",
            b.path().to_str().unwrap(),
        ])
        .args(["--quiet", "--method", "multiscale-3f"])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    ok(&out);
    let la = std::fs::read(a.path().join("labels.json")).unwrap();
    let lb = std::fs::read(b.path().join("labels.json")).unwrap();
    assert!(
        la == lb,
        "labels differ between the default pool and RAYON_NUM_THREADS=1"
    );
}

#[test]
fn a_truncated_bag_labels_the_frames_before_the_damage() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let src = sim.join("bag").join("bag_0.mcap");
    let bytes = std::fs::read(&src).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let out = dir.path().join("labels");
    let res = label(&cut, &out, &["--ground-warmup-frames", "5"]);
    let stderr = String::from_utf8_lossy(&res.stderr);
    // A distinct status: labels were written, but only for part of the bag.
    assert_eq!(res.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("damaged"), "{stderr}");
    let labels = DetectionFile::read(&out.join("labels.json")).unwrap();
    let gt = DetectionFile::read(&sim.join("gt.json")).unwrap();
    let n = labels.results.len();
    assert!(
        n >= 10 && n < gt.results.len(),
        "{n} of {} frames",
        gt.results.len()
    );
    assert!(labels.meta.contains_key("bag_error"));
    // The frames it has are the first ones of the sequence.
    assert!(labels.results.keys().all(|k| gt.results.contains_key(k)));
}

/// Copies a bag message by message: `edit(topic, index_on_topic, data)` may change a message's
/// bytes and returns how many times to write it (0 drops it). A topic is added with its first
/// written message, so a topic whose every message is dropped is not in the copy.
fn rewrite_bag(src: &Path, dst: &Path, mut edit: impl FnMut(&str, usize, &mut Vec<u8>) -> usize) {
    let reader = BagReader::open(src).unwrap();
    let mut w = BagWriter::create(dst, &WriterOptions::default()).unwrap();
    let mut added = std::collections::BTreeSet::new();
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for m in reader.messages(&ReadFilter::all()) {
        let mut m = m.unwrap();
        let k = counts.entry(m.topic.clone()).or_default();
        let copies = edit(&m.topic, *k, &mut m.data);
        *k += 1;
        if copies == 0 {
            continue;
        }
        if added.insert(m.topic.clone()) {
            let t = reader.topic(&m.topic).unwrap();
            let def = t
                .message_definition
                .as_ref()
                .map(|d| d.text.clone())
                .unwrap_or_default();
            w.add_topic(&t.name, &t.type_name, &def, &t.offered_qos_profiles)
                .unwrap();
        }
        for _ in 0..copies {
            w.write(&m.topic, m.log_time_ns, &m.data).unwrap();
        }
    }
    w.finish().unwrap();
}

/// Copies the simulated bag, keeping only `keep(topic, index_on_topic)` messages.
fn filtered_copy(src: &Path, dst: &Path, keep: impl Fn(&str, usize) -> bool) {
    rewrite_bag(src, dst, |t, i, _| usize::from(keep(t, i)));
}

#[test]
fn a_sensor_that_stops_mid_bag_leaves_frames_of_the_other_and_is_reported() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    let topics: Vec<String> = BagReader::open(&sim.join("bag"))
        .unwrap()
        .topics()
        .iter()
        .filter(|t| t.type_name == "sensor_msgs/msg/PointCloud2")
        .map(|t| t.name.clone())
        .collect();
    assert_eq!(topics.len(), 2);
    let dying = topics[1].clone();
    filtered_copy(&sim.join("bag"), &bag, |t, i| t != dying || i < 10);
    let out = dir.path().join("labels");
    let res = label(&bag, &out, &[]);
    ok(&res);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(
        stderr.contains("frames labeled without this sensor") && stderr.contains(&dying),
        "{stderr}"
    );
    let labels = DetectionFile::read(&out.join("labels.json")).unwrap();
    assert_eq!(labels.results.len(), 30, "every frame is labeled");
}

#[test]
fn a_bag_without_tf_static_or_site_config_stops_naming_the_sensors() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    filtered_copy(&sim.join("bag"), &bag, |t, _| t != "/tf_static");
    let res = label(&bag, &dir.path().join("labels"), &[]);
    assert!(!res.status.success());
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(
        stderr.contains("no /tf_static") && stderr.contains("/points"),
        "{stderr}"
    );
    // With the site config the same bag labels.
    let site = sim.join("site.yaml");
    ok(&label(
        &bag,
        &dir.path().join("labels2"),
        &["--site", site.to_str().unwrap()],
    ));
}

#[test]
fn a_bag_without_pointcloud2_topics_stops_at_once() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    filtered_copy(&sim.join("bag"), &bag, |t, _| t == "/tf_static");
    let res = label(&bag, &dir.path().join("labels"), &[]);
    assert!(!res.status.success());
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(
        stderr.contains("has no sensor_msgs/msg/PointCloud2 topic"),
        "{stderr}"
    );
    assert!(!dir.path().join("labels").join("labels.json").exists());
}

#[test]
fn unknown_topic_and_format_are_rejected_by_name() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let res = label(&sim.join("bag"), dir.path(), &["--topics", "/nope"]);
    assert!(String::from_utf8_lossy(&res.stderr).contains("--topics /nope"));
    let res = label(&sim.join("bag"), dir.path(), &["--format", "kitti9"]);
    assert!(String::from_utf8_lossy(&res.stderr).contains("--format kitti9"));
}

#[test]
fn render_writes_a_png_of_the_requested_frame() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("f.png");
    let gt = sim.join("gt.json");
    ok(&rsu(&[
        "render",
        "--bag",
        sim.join("bag").to_str().unwrap(),
        "--frame",
        "3",
        "--gt",
        gt.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--size-px",
        "400",
    ]));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let res = rsu(&[
        "render",
        "--bag",
        sim.join("bag").to_str().unwrap(),
        "--frame",
        "999",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&res.stderr)
            .contains("has no frame 999: it has 30 synchronized frames")
    );
}

/// Pixels of `colour` in the PNG at `path` below its first `skip_rows` rows (the title lines).
fn pixels_of(path: &Path, colour: [u8; 3], skip_rows: usize) -> usize {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    let row_bytes = info.line_size;
    buf[..info.buffer_size()]
        .chunks(row_bytes)
        .skip(skip_rows)
        .flat_map(|row| row.chunks(channels))
        .filter(|px| px[..3] == colour)
        .count()
}

#[test]
fn rendered_frames_of_refined_labels_show_the_refined_boxes() {
    // Offline refinement labels a frame only when the tracks through it end; the rendered
    // frames must be drawn with those labels, not the (empty) ones of the moment.
    let sim = sim_once();
    let out = tempfile::tempdir().unwrap();
    let pngs = out.path().join("render");
    let gt = sim.join("gt.json");
    ok(&label(
        &sim.join("bag"),
        out.path(),
        &[
            "--method",
            "refined",
            "--render",
            pngs.to_str().unwrap(),
            "--render-every",
            "10",
            "--gt",
            gt.to_str().unwrap(),
        ],
    ));
    let labels = DetectionFile::read(&out.path().join("labels.json")).unwrap();
    let token = labels.results.keys().nth(10).unwrap().clone();
    assert!(!labels.results[&token].is_empty(), "frame 10 has labels");
    let png = pngs.join(format!("{token}.png"));
    // Red (rsu_perception::render::PRED_COLOUR) box outlines below the title's lines.
    let red = pixels_of(&png, [255, 70, 60], 80);
    assert!(red > 200, "{red} red pixels in {}", png.display());
}

/// Copies the simulated bag, writing each message `copies(topic, index_on_topic)` times.
fn copy_with_repeats(src: &Path, dst: &Path, copies: impl Fn(&str, usize) -> usize) {
    rewrite_bag(src, dst, |t, i, _| copies(t, i));
}

#[test]
fn a_message_recorded_twice_is_dropped_and_counted_not_fatal() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    copy_with_repeats(&sim.join("bag"), &bag, |t, i| {
        if t.ends_with("points") && i == 12 {
            2
        } else {
            1
        }
    });
    let plain = dir.path().join("plain");
    ok(&label(&sim.join("bag"), &plain, &["--method", "tracked"]));
    for method in ["refined", "tracked"] {
        let out = dir.path().join(method);
        let res = label(&bag, &out, &["--method", method]);
        ok(&res);
        let stderr = String::from_utf8_lossy(&res.stderr);
        assert!(stderr.contains("duplicate"), "{stderr}");
        let labels = DetectionFile::read(&out.join("labels.json")).unwrap();
        let gt = DetectionFile::read(&sim.join("gt.json")).unwrap();
        assert_eq!(
            labels.results.len(),
            gt.results.len(),
            "{method}: every frame"
        );
    }
    // The duplicates change nothing: the same labels as the clean bag.
    let a = std::fs::read_to_string(plain.join("labels.json")).unwrap();
    let b = std::fs::read_to_string(dir.path().join("tracked").join("labels.json")).unwrap();
    let strip = |s: &str| {
        s.lines()
            .filter(|l| !l.contains("\"bag\""))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&a), strip(&b));
}

#[test]
fn a_zero_or_nan_roi_range_is_rejected_naming_the_option() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    for v in ["0", "NaN", "-5", "inf"] {
        let arg = format!("--roi-range-m={v}");
        let res = label(&sim.join("bag"), &dir.path().join("out"), &[arg.as_str()]);
        assert!(!res.status.success(), "--roi-range-m {v} accepted");
        let stderr = String::from_utf8_lossy(&res.stderr);
        assert!(stderr.contains("--roi-range-m"), "{stderr}");
    }
}

#[test]
fn an_output_that_cannot_be_written_fails_before_labeling() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir_all(out.join("labels.json")).unwrap();
    let start = std::time::Instant::now();
    let res = label(&sim.join("bag"), &out, &[]);
    assert!(!res.status.success());
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(stderr.contains("is a directory"), "{stderr}");
    assert!(
        !stderr.contains("ground model warmed up"),
        "checked only after work: {stderr}"
    );
    assert!(start.elapsed().as_secs() < 30);
    // A file where the output directory should be.
    let file = dir.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    let res = label(&sim.join("bag"), &file, &[]);
    assert!(!res.status.success());
    assert!(String::from_utf8_lossy(&res.stderr).contains("creating"));
}

#[test]
fn a_flipped_byte_in_a_chunk_labels_the_rest_and_exits_with_the_partial_status() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let src = sim.join("bag").join("bag_0.mcap");
    let mut bytes = std::fs::read(&src).unwrap();
    // A byte in the middle of the file: inside one chunk's compressed records.
    let at = bytes.len() / 2;
    bytes[at] ^= 0xff;
    let bag = dir.path().join("flipped.mcap");
    std::fs::write(&bag, &bytes).unwrap();
    let out = dir.path().join("labels");
    let res = label(&bag, &out, &["--method", "multiscale"]);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert_eq!(res.status.code(), Some(3), "{stderr}");
    let labels = DetectionFile::read(&out.join("labels.json")).unwrap();
    let gt = DetectionFile::read(&sim.join("gt.json")).unwrap();
    let n = labels.results.len();
    // Frames after the damaged chunk are labeled too: more than the half before it.
    assert!(
        n > gt.results.len() * 6 / 10 && n <= gt.results.len(),
        "{n} of {}",
        gt.results.len()
    );
    assert!(labels.meta.contains_key("bag_damage"), "{:?}", labels.meta);
}

#[test]
fn a_sensor_whose_stamps_jump_an_hour_ahead_costs_only_its_own_messages() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    let clouds: Vec<String> = BagReader::open(&sim.join("bag"))
        .unwrap()
        .topics()
        .iter()
        .filter(|t| t.type_name == "sensor_msgs/msg/PointCloud2")
        .map(|t| t.name.clone())
        .collect();
    let bag = dir.path().join("jump.mcap");
    rewrite_bag(&sim.join("bag"), &bag, |t, i, data| {
        if t == clouds[1] && (10..20).contains(&i) {
            // header.stamp.sec follows the 4-byte CDR encapsulation header.
            let sec = i32::from_le_bytes(data[4..8].try_into().unwrap()) + 3600;
            data[4..8].copy_from_slice(&sec.to_le_bytes());
        }
        1
    });
    let out = dir.path().join("labels");
    let res = label(&bag, &out, &["--method", "multiscale"]);
    ok(&res);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(stderr.contains("out of step"), "{stderr}");
    let labels = DetectionFile::read(&out.join("labels.json")).unwrap();
    let gt = DetectionFile::read(&sim.join("gt.json")).unwrap();
    // Every frame of the first sensor is labeled; the jumped messages are the only loss.
    assert_eq!(labels.results.len(), gt.results.len());
}

/// A shipped params file of the nodes, `config/NAME`.
fn config_file(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(name)
        .to_str()
        .unwrap()
        .to_owned()
}

#[test]
fn shipped_params_files_give_byte_identical_labels_to_no_params_file() {
    let sim = sim_once();
    let plain = tempfile::tempdir().unwrap();
    ok(&label(&sim.join("bag"), plain.path(), &[]));
    let with_files = tempfile::tempdir().unwrap();
    let discovery = config_file("rsu_discovery.params.yaml");
    let recorder = config_file("rsu_recorder.params.yaml");
    ok(&label(
        &sim.join("bag"),
        with_files.path(),
        &["--params-file", &discovery, "--params-file", &recorder],
    ));
    let a = std::fs::read(plain.path().join("labels.json")).unwrap();
    let b = std::fs::read(with_files.path().join("labels.json")).unwrap();
    assert!(a == b, "labels differ with the shipped params files");
    // The tracker's file drives `--method online` the same way.
    let plain = tempfile::tempdir().unwrap();
    ok(&label(
        &sim.join("bag"),
        plain.path(),
        &["--method", "online"],
    ));
    let with_files = tempfile::tempdir().unwrap();
    let tracker = config_file("rsu_tracker.params.yaml");
    ok(&label(
        &sim.join("bag"),
        with_files.path(),
        &[
            "--method",
            "online",
            "--params-file",
            &discovery,
            "--params-file",
            &tracker,
        ],
    ));
    let a = std::fs::read(plain.path().join("labels.json")).unwrap();
    let b = std::fs::read(with_files.path().join("labels.json")).unwrap();
    assert!(a == b, "online labels differ with the shipped params files");
}

#[test]
fn params_file_with_a_misspelled_key_or_a_bad_value_stops_naming_the_key() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    for (yaml, key) in [
        (
            "discovery:\n      multi_scale:\n        eps: 1.0\n",
            "discovery.multi_scale.eps",
        ),
        (
            "discovery:\n      ground:\n        cell_m: -1.0\n",
            "discovery.ground.cell_m",
        ),
        (
            "refine:\n      online_refit_every: 0\n",
            "refine.online_refit_every",
        ),
    ] {
        let file = dir.path().join("bad.params.yaml");
        std::fs::write(&file, format!("/**:\n  ros__parameters:\n    {yaml}")).unwrap();
        let out = tempfile::tempdir().unwrap();
        let run = label(
            &sim.join("bag"),
            out.path(),
            &["--params-file", file.to_str().unwrap()],
        );
        assert!(!run.status.success(), "{yaml}: accepted");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(stderr.contains(key), "{yaml}: {stderr}");
        assert!(!out.path().join("labels.json").exists());
    }
}

#[test]
fn a_site_memory_is_written_loaded_and_a_bad_one_is_named() {
    let sim = sim_once();
    let dir = tempfile::tempdir().unwrap();
    // The 3 s bag is shorter than a recording that votes by default: lower the bars.
    let params = dir.path().join("memory.params.yaml");
    std::fs::write(
        &params,
        "/**:\n  ros__parameters:\n    discovery:\n      site_memory:\n        min_frames: 10\n        min_recordings: 1\n",
    )
    .unwrap();
    let p = ["--params-file", params.to_str().unwrap()];
    let first = dir.path().join("first");
    ok(&label(&sim.join("bag"), &first, &p));
    let read = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d).unwrap()).unwrap()
    };
    let memory = read(&first.join("site_memory.json"));
    assert_eq!(memory["recordings"], 1, "{memory}");
    assert!(
        !memory["landmarks"].as_array().unwrap().is_empty(),
        "{memory}"
    );

    // The same recording again: everything that stood still in it is, to the memory, structure
    // (the same box in every recording it holds) and is dropped; moving traffic is kept.
    let second = dir.path().join("second");
    let mut args = p.to_vec();
    let mem = first.join("site_memory.json");
    args.extend(["--site-memory", mem.to_str().unwrap()]);
    ok(&label(&sim.join("bag"), &second, &args));
    let meta = &read(&second.join("labels.json"))["meta"]["site_memory"];
    assert!(meta["structure_dropped"].as_u64().unwrap() > 0, "{meta}");
    assert_eq!(read(&second.join("site_memory.json"))["recordings"], 2);
    let boxes = |d: &Path| {
        DetectionFile::read(&d.join("labels.json"))
            .unwrap()
            .results
            .values()
            .map(Vec::len)
            .sum::<usize>()
    };
    let (a, b) = (boxes(&first), boxes(&second));
    assert!(b < a && b > 0, "boxes {a} -> {b}");

    // A file that is not a site memory stops the run, naming the option; nothing is written.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"version\": 1}").unwrap();
    let out = dir.path().join("third");
    let run = label(
        &sim.join("bag"),
        &out,
        &["--site-memory", bad.to_str().unwrap()],
    );
    assert!(!run.status.success());
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("--site-memory"), "{stderr}");
    assert!(!out.join("labels.json").exists());
}

/// `rsu label` (default method) of `sim`'s bag into `out`, evaluated against its ground truth.
fn label_and_evaluate(sim: &Path, out: &Path, extra: &[&str]) -> EvalResult {
    ok(&label(&sim.join("bag"), out, extra));
    let labels = DetectionFile::read(&out.join("labels.json")).unwrap();
    let gt = DetectionFile::read(&sim.join("gt.json")).unwrap();
    evaluate(&gt, &labels, &EvalConfig::default()).unwrap()
}

/// Recall over the GT with at least 50 points: all of it, and the buses'.
fn dense_recall(r: &EvalResult) -> (f64, f64) {
    let dense: Vec<_> = r
        .recall_bev_iou03_by_points
        .iter()
        .filter(|(k, _)| k.as_str() == "50<=pts<150" || k.as_str() == "pts>=150")
        .map(|(_, b)| *b)
        .collect();
    let matched: usize = dense.iter().map(|b| b.n_matched).sum();
    let total: usize = dense.iter().map(|b| b.n_gt).sum();
    let bus = r.recall_bev_iou03_by_category_min50pts["bus"];
    assert!(
        total > 500 && bus.n_gt > 100,
        "{total} GT, {} buses",
        bus.n_gt
    );
    (matched as f64 / total as f64, bus.recall)
}

#[test]
fn queued_buses_and_trucks_are_found_where_the_road_beneath_them_is_never_seen() {
    // config/scenarios/truck_queue.yaml (issue 16, dense queues): buses, trucks and semis queued
    // 1.5 m apart beside each other, a tilted sensor that never sees the side arm's road.
    let dir = tempfile::tempdir().unwrap();
    let sim = dir.path().join("sim");
    let scenario =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/truck_queue.yaml");
    ok(&rsu(&[
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--duration-s",
        "20",
        "--seed",
        SEED,
        "--out",
        sim.to_str().unwrap(),
    ]));
    let on = label_and_evaluate(&sim, &dir.path().join("on"), &[]);
    let (all_on, bus_on) = dense_recall(&on);
    // Measured: 95.2 % of the vehicles with >= 50 points, 98.6 % of the buses (README, wide
    // smoothness check); the floors leave room for noise, not for the roofs taken for ground.
    assert!(
        all_on >= 0.93,
        "recall of vehicles with >= 50 points {all_on}"
    );
    assert!(bus_on >= 0.95, "recall of buses with >= 50 points {bus_on}");
    // The ground model's wide smoothness check is what finds them: without it the side arm's
    // ground is learned on the roofs (measured 91.1 % / 93.0 %).
    let params = dir.path().join("narrow.params.yaml");
    std::fs::write(
        &params,
        "/**:\n  ros__parameters:\n    discovery:\n      ground: {smooth_wide_radius_cells: 0}\n",
    )
    .unwrap();
    let off = label_and_evaluate(
        &sim,
        &dir.path().join("off"),
        &["--params-file", params.to_str().unwrap()],
    );
    let (all_off, bus_off) = dense_recall(&off);
    assert!(
        all_off < all_on && bus_off < bus_on,
        "narrow check only: {all_off} / {bus_off}, with the wide one: {all_on} / {bus_on}"
    );
}
