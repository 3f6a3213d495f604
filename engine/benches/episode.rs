//! Episode recording and reading throughput: 2 cameras at 640×480 JPEG, 30 Hz, with joint
//! state and tool pose (`cargo bench -p p2pt-engine --bench episode`).
//!
//! Throughput is reported in frames/s; divided by 30 it is the writer's capacity as a multiple
//! of real time. The reading figure is in messages/s (4 messages per frame).
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use p2pt_engine::episode::{EpisodeMeta, EpisodeReader, EpisodeWriter, ImageFormat, Record, Source, WriterOptions};
use p2pt_engine::pose::Pose;
use p2pt_engine::tool::ToolCategory;

const FRAMES: usize = 90; // 3 s of recording per iteration

/// A 640×480 JPEG of a high-entropy test pattern: ≈300 kB, several times a real scene's
/// ≈50 kB, so the figure is a conservative bound.
fn jpeg(seed: u32) -> Vec<u8> {
    let img = image::RgbImage::from_fn(640, 480, |x, y| {
        let v = (x.wrapping_mul(31) ^ y.wrapping_mul(17) ^ seed.wrapping_mul(7919)) % 256;
        image::Rgb([v as u8, ((x + y + seed) % 256) as u8, ((x * y / 64) % 256) as u8])
    });
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 85)
        .encode_image(&img)
        .unwrap();
    out
}

fn frame_records(k: usize, images: &[Vec<u8>]) -> [Record; 4] {
    let t = k as f64 / 30.0;
    [
        Record::Image {
            t,
            camera: "front".into(),
            format: ImageFormat::Jpeg,
            data: images[k % images.len()].clone(),
        },
        Record::Image {
            t,
            camera: "side".into(),
            format: ImageFormat::Jpeg,
            data: images[(k + 1) % images.len()].clone(),
        },
        Record::JointState {
            t,
            positions: vec![0.1 * t; 7],
            velocities: vec![0.1; 7],
        },
        Record::ToolPose {
            t,
            frame: "world".into(),
            frame_from_tool: Pose::from_translation(t, 0.0, 0.1),
            ground_truth: false,
        },
    ]
}

fn bench(c: &mut Criterion) {
    let images: Vec<Vec<u8>> = (0..4).map(jpeg).collect();
    eprintln!("JPEG size: {} bytes", images[0].len());
    let dir = tempfile::tempdir().unwrap();
    let meta = EpisodeMeta::new("bench", ToolCategory::Hammer, "bench", Source::Robot, 30.0);
    let mut g = c.benchmark_group("episode");
    g.throughput(Throughput::Elements(FRAMES as u64));
    g.sample_size(10);
    let mut n = 0;
    g.bench_function("write_2x640x480_jpeg_30hz_frames", |b| {
        b.iter(|| {
            n += 1;
            let path = dir.path().join(format!("w{n}.mcap"));
            let w = EpisodeWriter::create(&path, &meta, WriterOptions::default()).unwrap();
            for k in 0..FRAMES {
                for r in frame_records(k, &images) {
                    w.write(r).unwrap();
                }
            }
            black_box(w.finish().unwrap());
            std::fs::remove_file(&path).unwrap();
        })
    });
    let path = dir.path().join("read.mcap");
    let w = EpisodeWriter::create(&path, &meta, WriterOptions::default()).unwrap();
    for k in 0..FRAMES {
        for r in frame_records(k, &images) {
            w.write(r).unwrap();
        }
    }
    w.finish().unwrap();
    g.throughput(Throughput::Elements(4 * FRAMES as u64));
    g.bench_function("read_and_decode_messages", |b| {
        b.iter(|| {
            let reader = EpisodeReader::open(&path).unwrap();
            black_box(reader.records().filter(|r| r.is_ok()).count())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
