//! Episodes: round trip of every record type, random access, back-pressure, crash recovery
//! after SIGKILL, bad files, datasets and verification.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use p2pt_engine::episode::dataset::{Dataset, Filter, set_verification};
use p2pt_engine::episode::recover::recover;
use p2pt_engine::episode::{
    EpisodeError, EpisodeMeta, EpisodeReader, EpisodeWriter, ImageFormat, Intrinsics, Record, Source, Verification,
    WriterOptions,
};
use p2pt_engine::pose::Pose;
use p2pt_engine::tool::ToolCategory;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn meta() -> EpisodeMeta {
    let mut m = EpisodeMeta::new("hammer", ToolCategory::Hammer, "hit the nail", Source::Robot, 30.0);
    m.seed = Some(7);
    m
}

fn random_pose(rng: &mut ChaCha8Rng) -> Pose {
    Pose::from_xyz_rpy(
        [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(0.0..1.0),
        ],
        [
            rng.random_range(-3.0..3.0),
            rng.random_range(-1.5..1.5),
            rng.random_range(-3.0..3.0),
        ],
    )
}

/// One of every record kind at time `t`.
fn frame(rng: &mut ChaCha8Rng, t: f64) -> Vec<Record> {
    let bytes = |rng: &mut ChaCha8Rng, n: usize| (0..n).map(|_| rng.random::<u8>()).collect::<Vec<u8>>();
    vec![
        Record::Image {
            t,
            camera: "front".into(),
            format: ImageFormat::Jpeg,
            data: bytes(rng, 3000),
        },
        Record::Image {
            t,
            camera: "side".into(),
            format: ImageFormat::Png,
            data: bytes(rng, 2000),
        },
        Record::Depth {
            t,
            camera: "front".into(),
            width: 8,
            height: 6,
            millimetres: (0..48).map(|_| rng.random()).collect(),
        },
        Record::Calibration {
            t,
            camera: "front".into(),
            intrinsics: Intrinsics::d435(640, 480),
        },
        Record::Transform {
            t,
            parent: "world".into(),
            child: "camera_front".into(),
            parent_from_child: random_pose(rng),
        },
        Record::ToolPose {
            t,
            frame: "world".into(),
            frame_from_tool: random_pose(rng),
            ground_truth: false,
        },
        Record::ToolPose {
            t,
            frame: "world".into(),
            frame_from_tool: random_pose(rng),
            ground_truth: true,
        },
        Record::JointState {
            t,
            positions: (0..6).map(|_| rng.random_range(-3.0..3.0)).collect(),
            velocities: vec![0.1; 6],
        },
        Record::Gripper {
            t,
            width: 0.05,
            angle: 0.3,
        },
        Record::Action {
            t,
            joint_targets: (0..6).map(|_| rng.random_range(-3.0..3.0)).collect(),
            gripper: 0.02,
        },
        Record::ActionChunk {
            t,
            dt: 1.0 / 30.0,
            actions: (0..4).map(|_| (0..7).map(|_| rng.random()).collect()).collect(),
        },
        Record::PredictedPoses {
            t,
            frame: "world".into(),
            poses: (0..5).map(|_| random_pose(rng)).collect(),
        },
        Record::Mask {
            t,
            camera: "front".into(),
            png: bytes(rng, 500),
        },
        Record::Quality {
            t,
            values: vec![("mask_iou".into(), 0.93), ("depth_residual_m".into(), 0.004)],
        },
    ]
}

fn assert_pose_eq(a: &Pose, b: &Pose) {
    let (va, vb) = (a.to_vec16(), b.to_vec16());
    for (x, y) in va.iter().zip(&vb) {
        assert!((x - y).abs() <= 1e-12, "{va:?} vs {vb:?}");
    }
}

/// Equal up to 1 ns in time and 1e-12 in poses; everything else exact.
fn assert_record_eq(a: &Record, b: &Record) {
    assert!((a.time() - b.time()).abs() < 1e-9, "time {} vs {}", a.time(), b.time());
    match (a, b) {
        (
            Record::Transform {
                parent: p1,
                child: c1,
                parent_from_child: x,
                ..
            },
            Record::Transform {
                parent: p2,
                child: c2,
                parent_from_child: y,
                ..
            },
        ) => {
            assert_eq!((p1, c1), (p2, c2));
            assert_pose_eq(x, y);
        }
        (
            Record::ToolPose {
                frame: f1,
                frame_from_tool: x,
                ground_truth: g1,
                ..
            },
            Record::ToolPose {
                frame: f2,
                frame_from_tool: y,
                ground_truth: g2,
                ..
            },
        ) => {
            assert_eq!((f1, g1), (f2, g2));
            assert_pose_eq(x, y);
        }
        (
            Record::PredictedPoses {
                frame: f1, poses: x, ..
            },
            Record::PredictedPoses {
                frame: f2, poses: y, ..
            },
        ) => {
            assert_eq!(f1, f2);
            assert_eq!(x.len(), y.len());
            x.iter().zip(y).for_each(|(p, q)| assert_pose_eq(p, q));
        }
        _ => {
            // Same record with b's time: everything else must be bit-identical.
            let mut a = a.clone();
            set_time(&mut a, b.time());
            assert_eq!(&a, b);
        }
    }
}

fn set_time(r: &mut Record, time: f64) {
    match r {
        Record::Image { t, .. }
        | Record::Depth { t, .. }
        | Record::Calibration { t, .. }
        | Record::Transform { t, .. }
        | Record::ToolPose { t, .. }
        | Record::JointState { t, .. }
        | Record::Gripper { t, .. }
        | Record::Action { t, .. }
        | Record::ActionChunk { t, .. }
        | Record::PredictedPoses { t, .. }
        | Record::Mask { t, .. }
        | Record::Quality { t, .. } => *t = time,
    }
}

fn write_episode(path: &Path, frames: usize, seed: u64) -> Vec<Record> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let writer = EpisodeWriter::create(
        path,
        &meta(),
        WriterOptions {
            chunk_size: 64 << 10,
            ..Default::default()
        },
    )
    .unwrap();
    let mut all = Vec::new();
    for k in 0..frames {
        for r in frame(&mut rng, k as f64 / 30.0) {
            writer.write(r.clone()).unwrap();
            all.push(r);
        }
    }
    let stats = writer.finish().unwrap();
    assert_eq!(stats.written, all.len() as u64);
    assert_eq!(stats.refused, 0);
    all
}

#[test]
fn everything_written_is_read_back_equal() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ep.mcap");
    let written = write_episode(&path, 90, 1);
    let reader = EpisodeReader::open(&path).unwrap();
    assert_eq!(reader.meta(), &{
        let mut m = meta();
        m.start_unix_ns = reader.meta().start_unix_ns;
        m
    });
    let read: Vec<Record> = reader.records().collect::<Result<_, _>>().unwrap();
    assert_eq!(read.len(), written.len());
    // Within one timestamp the order of topics may differ; compare per topic.
    for topic in reader.topics() {
        let a: Vec<&Record> = written.iter().filter(|r| r.topic() == topic).collect();
        let b: Vec<Record> = reader.records_on(&topic).collect::<Result<_, _>>().unwrap();
        assert_eq!(a.len(), b.len(), "{topic}");
        a.iter().zip(&b).for_each(|(x, y)| assert_record_eq(x, y));
    }
    // Info: counts, duration, rates.
    let info = reader.info().unwrap();
    assert_eq!(info.messages, written.len() as u64);
    assert!((info.duration - 89.0 / 30.0).abs() < 1e-6);
    let images = info.channels.iter().find(|c| c.topic == "/camera/front/image").unwrap();
    assert_eq!(images.count, 90);
    assert_eq!(images.schema, "foxglove.CompressedImage");
    assert!((images.rate_hz() - 30.0).abs() < 1e-3);
    assert!(info.chunks > 1, "chunked: {}", info.chunks);
    // Ground truth has its own channel.
    assert!(reader.topics().contains(&"/tool/pose_ground_truth".to_owned()));
}

#[test]
fn random_access_by_time() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ep.mcap");
    write_episode(&path, 120, 2);
    let reader = EpisodeReader::open(&path).unwrap();
    let window: Vec<Record> = reader
        .records_between(2.0, 3.0, Some("/tool/pose"))
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(window.len(), 30);
    assert!(window.iter().all(|r| r.time() >= 2.0 - 1e-9 && r.time() < 3.0));
}

#[test]
fn existing_files_are_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ep.mcap");
    write_episode(&path, 2, 3);
    let before = std::fs::read(&path).unwrap();
    let e = EpisodeWriter::create(&path, &meta(), WriterOptions::default()).unwrap_err();
    assert!(e.to_string().contains("ep.mcap"), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), before);
}

#[test]
fn a_full_queue_is_reported_not_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ep.mcap");
    let writer = EpisodeWriter::create(
        &path,
        &meta(),
        WriterOptions {
            queue_capacity: 2,
            ..Default::default()
        },
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let (mut accepted, mut refused) = (0u64, 0u64);
    for k in 0..2000 {
        let big = Record::Image {
            t: k as f64 / 30.0,
            camera: "front".into(),
            format: ImageFormat::Jpeg,
            data: (0..20_000).map(|_| rng.random()).collect(),
        };
        match writer.try_write(big) {
            Ok(()) => accepted += 1,
            Err(EpisodeError::Backpressure { capacity, .. }) => {
                assert_eq!(capacity, 2);
                refused += 1;
            }
            Err(e) => panic!("{e}"),
        }
    }
    let stats = writer.finish().unwrap();
    assert!(refused > 0, "a 2-slot queue never filled");
    assert_eq!(stats.refused, refused);
    assert_eq!(stats.written, accepted);
    let reader = EpisodeReader::open(&path).unwrap();
    assert_eq!(reader.records().count() as u64, accepted);
}

/// Child side of the kill test: writes until killed, printing how many records it queued.
#[test]
fn child_writer_process() {
    let Some(path) = std::env::var_os("P2PT_EPISODE_CHILD") else {
        return;
    };
    // A short queue keeps the writer thread close behind the producer, whatever the load.
    let options = WriterOptions {
        flush_interval: Duration::from_millis(50),
        queue_capacity: 8,
        ..Default::default()
    };
    let writer = EpisodeWriter::create(PathBuf::from(path), &meta(), options).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut n = 0u64;
    for k in 0.. {
        for r in frame(&mut rng, k as f64 / 30.0) {
            writer.write(r).unwrap();
            n += 1;
        }
        println!("queued {n}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[cfg(unix)]
#[test]
fn killed_writer_is_recovered() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crash.mcap");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_writer_process", "--nocapture", "--test-threads", "1"])
        .env("P2PT_EPISODE_CHILD", &path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut queued_before_wait = 0;
    let mut latest = 0;
    for line in lines.by_ref() {
        let Some(n) = line
            .unwrap()
            .strip_prefix("queued ")
            .and_then(|n| n.parse::<u64>().ok())
        else {
            continue;
        };
        latest = n;
        if queued_before_wait == 0 && n >= 1000 {
            queued_before_wait = n;
        }
        // 100 more frames (at least 0.5 s of the child's sleeps, ten flush intervals) after the
        // mark: with the short queue, everything up to the mark has been written and flushed.
        if queued_before_wait > 0 && n >= queued_before_wait + 1400 {
            break;
        }
    }
    assert!(queued_before_wait > 0, "the child stopped early (last: {latest})");
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let queued_total: u64 = lines
        .map_while(Result::ok)
        .filter_map(|l| l.strip_prefix("queued ").and_then(|n| n.parse().ok()))
        .last()
        .unwrap_or(latest)
        .max(latest);

    // The killed file has no summary: opening says so and points at `recover`.
    let bytes = std::fs::read(&path).unwrap();
    match EpisodeReader::open(&path) {
        Ok(r) => panic!(
            "killed file opened: {} bytes, tail {:?}, {:?}",
            bytes.len(),
            &bytes[bytes.len() - 40..],
            r.info().map(|i| i.messages)
        ),
        Err(e) => assert!(e.to_string().contains("recover"), "{e}"),
    }
    let out = dir.path().join("crash.recovered.mcap");
    let report = recover(&path, &out).unwrap();
    assert!(
        report.messages >= queued_before_wait,
        "recovered {} < {queued_before_wait} flushed",
        report.messages
    );
    assert!(
        report.messages <= queued_total + 14,
        "{} > {queued_total} queued",
        report.messages
    );
    assert_eq!(report.metadata, 1);
    let reader = EpisodeReader::open(&out).unwrap();
    assert_eq!(reader.meta().task, "hammer");
    let records: Vec<Record> = reader.records().collect::<Result<_, _>>().unwrap();
    assert_eq!(records.len() as u64, report.messages);
    // Nothing missing in the middle: the images are one every 1/30 s from the start.
    let images: Vec<f64> = reader
        .records_on("/camera/front/image")
        .map(|r| r.unwrap().time())
        .collect();
    for (k, t) in images.iter().enumerate() {
        assert!((t - k as f64 / 30.0).abs() < 1e-6, "gap at {k}");
    }
}

#[test]
fn bad_files_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    write_episode(&good, 30, 6);
    let bytes = std::fs::read(&good).unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty.mcap", Vec::new(), "empty"),
        (
            "random.mcap",
            (0..5000).map(|i| (i * 7919 % 251) as u8).collect(),
            "not an MCAP",
        ),
        (
            "magic.mcap",
            [b"\x89MCAX0\r\n".as_slice(), &bytes[8..]].concat(),
            "not an MCAP",
        ),
        ("truncated.mcap", bytes[..bytes.len() / 2].to_vec(), "truncated"),
        ("tail.mcap", bytes[..bytes.len() - 10].to_vec(), "recover"),
    ];
    for (name, data, needle) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, data).unwrap();
        let e = EpisodeReader::open(&path).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(name) && msg.contains(needle), "{name}: {msg}");
    }
    assert!(
        EpisodeReader::open(dir.path().join("missing.mcap"))
            .unwrap_err()
            .to_string()
            .contains("missing.mcap")
    );
    // A truncated file still gives back its complete chunks.
    let truncated = dir.path().join("truncated.mcap");
    let report = recover(&truncated, dir.path().join("truncated.fixed.mcap")).unwrap();
    assert!(report.messages > 0 && report.stopped.is_some(), "{report:?}");

    // A file whose /tool/pose channel has the wrong schema.
    let wrong = dir.path().join("schema.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&wrong).unwrap())).unwrap();
        let schema = w.add_schema("foo.Bar", "jsonschema", b"{}").unwrap();
        let channel = w
            .add_channel(schema, "/tool/pose", "json", &Default::default())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: 1,
                log_time: 1,
                publish_time: 1,
            },
            b"{}",
        )
        .unwrap();
        w.finish().unwrap();
    }
    let e = EpisodeReader::open(&wrong).unwrap_err();
    assert!(
        matches!(e, EpisodeError::WrongSchema { .. })
            && e.to_string().contains("/tool/pose")
            && e.to_string().contains("foo.Bar"),
        "{e}"
    );
}

#[test]
fn datasets_index_filter_and_verify_without_touching_media() {
    let dir = tempfile::tempdir().unwrap();
    for (i, tool) in [
        ToolCategory::Hammer,
        ToolCategory::Screwdriver,
        ToolCategory::Screwdriver,
    ]
    .into_iter()
    .enumerate()
    {
        let mut m = EpisodeMeta::new(
            tool.to_string(),
            tool,
            "use the tool",
            if i == 0 { Source::Robot } else { Source::Human },
            30.0,
        );
        m.seed = Some(i as u64);
        let w = EpisodeWriter::create(dir.path().join(format!("ep{i}.mcap")), &m, WriterOptions::default()).unwrap();
        for k in 0..10 {
            w.write(Record::ToolPose {
                t: k as f64 / 30.0,
                frame: "world".into(),
                frame_from_tool: Pose::identity(),
                ground_truth: false,
            })
            .unwrap();
        }
        w.finish().unwrap();
    }
    std::fs::write(dir.path().join("broken.mcap"), b"nope").unwrap();
    let before = std::fs::read(dir.path().join("ep1.mcap")).unwrap();
    set_verification(dir.path(), "ep1.mcap", Verification::Rejected, "spins about its axis").unwrap();
    set_verification(dir.path(), "ep2.mcap", Verification::Accepted, "").unwrap();
    assert!(set_verification(dir.path(), "nope.mcap", Verification::Accepted, "").is_err());
    assert_eq!(
        std::fs::read(dir.path().join("ep1.mcap")).unwrap(),
        before,
        "media untouched"
    );

    let ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.entries.len(), 3);
    assert_eq!(ds.bad.len(), 1);
    assert!(ds.bad[0].error.contains("broken.mcap"));
    let screwdrivers = Filter {
        tool: Some(ToolCategory::Screwdriver),
        ..Default::default()
    };
    assert_eq!(ds.filter(&screwdrivers).count(), 2);
    let rejected = Filter {
        verification: Some(Verification::Rejected),
        ..Default::default()
    };
    let r: Vec<_> = ds.filter(&rejected).collect();
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].note, "spins about its axis");
    let stats = ds.stats();
    assert_eq!(stats.per_tool["screwdriver"], 2);
    assert_eq!(stats.per_source["human"], 2);
    assert_eq!(stats.discard_per_tool["screwdriver"], (1, 2));
    assert_eq!(stats.per_verification["needs_review"], 1);
    assert!((stats.total_duration_s - 3.0 * 9.0 / 30.0).abs() < 1e-6);
}

/// Bounded fuzzing: truncations and byte flips of a valid episode never panic the reader or
/// the recovery (each gives a result or an error naming the file).
#[test]
fn mutated_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    write_episode(&good, 20, 8);
    let bytes = std::fs::read(&good).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for case in 0..300 {
        let mut data = bytes.clone();
        match case % 3 {
            0 => data.truncate(rng.random_range(0..bytes.len())),
            1 => {
                for _ in 0..rng.random_range(1..20) {
                    let i = rng.random_range(0..data.len());
                    data[i] ^= 1 << rng.random_range(0..8);
                }
            }
            _ => {
                let i = rng.random_range(8..data.len());
                let n = rng.random_range(1..64).min(data.len() - i);
                rng.fill(&mut data[i..i + n]);
            }
        }
        let path = dir.path().join(format!("m{case}.mcap"));
        std::fs::write(&path, &data).unwrap();
        match EpisodeReader::open(&path) {
            Ok(reader) => {
                let _ = reader.info();
                for r in reader.records() {
                    if let Err(e) = r {
                        assert!(e.to_string().contains(&format!("m{case}.mcap")), "{e}");
                    }
                }
            }
            Err(e) => assert!(e.to_string().contains(&format!("m{case}.mcap")), "{e}"),
        }
        let _ = recover(&path, dir.path().join(format!("m{case}.fixed.mcap")));
    }
}
