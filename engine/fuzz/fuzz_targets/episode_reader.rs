//! Fuzzes the episode reader: any bytes must give a result or an error, never a panic or an
//! unbounded allocation. Run with `cargo +nightly fuzz run episode_reader -- -max_total_time=60`
//! from `engine/`. The test suite runs a bounded, seeded version of this
//! (`engine/tests/episode.rs::mutated_files_never_panic`) on stable Rust.
#![no_main]

use libfuzzer_sys::fuzz_target;
use p2pt_engine::episode::EpisodeReader;

fuzz_target!(|data: &[u8]| {
    if let Ok(reader) = EpisodeReader::from_bytes("fuzz.mcap".into(), data.to_vec()) {
        let _ = reader.info();
        for record in reader.records() {
            let _ = record;
        }
    }
});
