//! The streaming episode writer: records go through a bounded queue to a background thread
//! that writes a chunked, zstd-compressed MCAP.
//!
//! - A slow disk never blocks the control loop: [`EpisodeWriter::try_write`] returns
//!   [`EpisodeError::Backpressure`] when the queue is full instead of waiting, and every such
//!   refusal is counted in [`WriterStats`] — nothing is dropped silently.
//! - Crash safety: the current chunk is closed and flushed to disk every
//!   [`WriterOptions::flush_interval`], so after a crash (even SIGKILL) `p2pt recover` restores
//!   every message up to the last completed chunk.
//! - Finishing costs no post-processing pass: closing writes the last chunk and the summary.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;

use super::messages::{channel_for, encode};
use super::{EpisodeError, EpisodeMeta, Record};

/// MCAP metadata record holding [`EpisodeMeta`] as JSON under the key `json`.
pub const META_RECORD: &str = "p2pt.episode";

/// Writer settings.
#[derive(Debug, Clone, PartialEq)]
pub struct WriterOptions {
    /// Records the queue holds before [`EpisodeWriter::try_write`] refuses (back-pressure).
    pub queue_capacity: usize,
    /// Uncompressed chunk size (bytes) at which a chunk is closed.
    pub chunk_size: u64,
    /// Longest time (wall clock) a written record may sit in an open chunk.
    pub flush_interval: Duration,
    /// zstd level (1 fastest).
    pub compression_level: u32,
    /// Close chunks on recording time instead of wall-clock time: every `flush_interval` of
    /// record time `t` (and at `chunk_size`). The file then depends only on the records written,
    /// byte for byte, which simulated episodes need (same seed, same file). Use it for data
    /// generated faster or slower than real time; live recordings keep the wall clock.
    pub flush_on_record_time: bool,
}

impl WriterOptions {
    /// Options for reproducible files: chunks closed on record time (see
    /// [`WriterOptions::flush_on_record_time`]).
    pub fn deterministic() -> Self {
        Self {
            flush_on_record_time: true,
            ..Self::default()
        }
    }
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            queue_capacity: 256,
            chunk_size: 4 << 20,
            flush_interval: Duration::from_millis(500),
            compression_level: 1,
            flush_on_record_time: false,
        }
    }
}

/// Counters of a writer, readable while it runs.
#[derive(Debug, Default)]
struct Counters {
    queued: AtomicU64,
    written: AtomicU64,
    refused: AtomicU64,
    max_depth: AtomicUsize,
    depth: AtomicUsize,
}

/// What a writer did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WriterStats {
    /// The file.
    pub path: PathBuf,
    /// Records accepted into the queue.
    pub queued: u64,
    /// Records written to the file.
    pub written: u64,
    /// Records refused because the queue was full.
    pub refused: u64,
    /// Deepest the queue got.
    pub max_queue_depth: usize,
    /// File size at the end (bytes).
    pub bytes: u64,
}

enum Command {
    Record(Box<Record>),
    Finish,
}

/// Writes one episode file (see the module docs).
pub struct EpisodeWriter {
    path: PathBuf,
    capacity: usize,
    sender: Option<SyncSender<Command>>,
    thread: Option<JoinHandle<Result<(), EpisodeError>>>,
    counters: Arc<Counters>,
}

impl std::fmt::Debug for EpisodeWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeWriter").field("path", &self.path).finish()
    }
}

impl EpisodeWriter {
    /// Creates `path` (overwriting nothing: an existing file is an error) and starts writing.
    pub fn create(path: impl AsRef<Path>, meta: &EpisodeMeta, options: WriterOptions) -> Result<Self, EpisodeError> {
        let path = path.as_ref().to_owned();
        let io = |source| EpisodeError::Io {
            path: path.clone(),
            source,
        };
        let file = File::options().write(true).create_new(true).open(&path).map_err(io)?;
        let mcap_err = |e: mcap::McapError| EpisodeError::Writer {
            path: path.clone(),
            message: e.to_string(),
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.compression_level)
            .chunk_size(Some(options.chunk_size))
            .profile("")
            .library(format!("p2pt {}", crate::VERSION))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_err)?;
        let json = serde_json::to_string(meta).map_err(|e| EpisodeError::Writer {
            path: path.clone(),
            message: e.to_string(),
        })?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: META_RECORD.into(),
                metadata: [("json".to_owned(), json)].into_iter().collect(),
            })
            .map_err(mcap_err)?;
        writer.flush().map_err(mcap_err)?;
        let capacity = options.queue_capacity;
        let (sender, receiver) = sync_channel(capacity);
        let counters = Arc::new(Counters::default());
        let thread_counters = counters.clone();
        let thread_path = path.clone();
        let start = meta.start_unix_ns;
        let thread = std::thread::Builder::new()
            .name("episode-writer".into())
            .spawn(move || {
                run(
                    writer,
                    receiver,
                    thread_counters,
                    thread_path,
                    start,
                    options.flush_interval,
                    options.flush_on_record_time,
                )
            })
            .map_err(io)?;
        Ok(Self {
            path,
            capacity,
            sender: Some(sender),
            thread: Some(thread),
            counters,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn sender(&self) -> Result<&SyncSender<Command>, EpisodeError> {
        self.sender.as_ref().ok_or_else(|| EpisodeError::Writer {
            path: self.path.clone(),
            message: "already finished".into(),
        })
    }

    fn stopped(&self) -> EpisodeError {
        EpisodeError::Writer {
            path: self.path.clone(),
            message: "the writer thread stopped; finish() reports why".into(),
        }
    }

    /// Counts a record into the queue before it is sent (the writer thread counts it out).
    fn entering(&self) {
        let depth = self.counters.depth.fetch_add(1, Ordering::Relaxed) + 1;
        self.counters.max_depth.fetch_max(depth, Ordering::Relaxed);
    }

    fn outcome(&self, sent: bool) {
        if sent {
            self.counters.queued.fetch_add(1, Ordering::Relaxed);
        } else {
            self.counters.depth.fetch_sub(1, Ordering::Relaxed);
        }
    }

    /// Queues a record without waiting; a full queue is reported as
    /// [`EpisodeError::Backpressure`] (and counted), never dropped silently.
    pub fn try_write(&self, record: Record) -> Result<(), EpisodeError> {
        let sender = self.sender()?;
        self.entering();
        let result = sender.try_send(Command::Record(Box::new(record)));
        self.outcome(result.is_ok());
        match result {
            Ok(()) => Ok(()),
            Err(TrySendError::Full(_)) => {
                self.counters.refused.fetch_add(1, Ordering::Relaxed);
                Err(EpisodeError::Backpressure {
                    path: self.path.clone(),
                    capacity: self.capacity,
                })
            }
            Err(TrySendError::Disconnected(_)) => Err(self.stopped()),
        }
    }

    /// Queues a record, waiting while the queue is full (for offline producers).
    pub fn write(&self, record: Record) -> Result<(), EpisodeError> {
        let sender = self.sender()?;
        self.entering();
        let result = sender.send(Command::Record(Box::new(record)));
        self.outcome(result.is_ok());
        result.map_err(|_| self.stopped())
    }

    /// Counters so far.
    pub fn stats(&self) -> WriterStats {
        WriterStats {
            path: self.path.clone(),
            queued: self.counters.queued.load(Ordering::Relaxed),
            written: self.counters.written.load(Ordering::Relaxed),
            refused: self.counters.refused.load(Ordering::Relaxed),
            max_queue_depth: self.counters.max_depth.load(Ordering::Relaxed),
            bytes: std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0),
        }
    }

    /// Writes everything queued, the summary and the footer, and closes the file.
    pub fn finish(mut self) -> Result<WriterStats, EpisodeError> {
        self.close()?;
        Ok(self.stats())
    }

    fn close(&mut self) -> Result<(), EpisodeError> {
        if let Some(sender) = self.sender.take() {
            let _ = sender.send(Command::Finish);
        }
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(EpisodeError::Writer {
                path: self.path.clone(),
                message: "the writer thread panicked".into(),
            }),
            None => Ok(()),
        }
    }
}

impl Drop for EpisodeWriter {
    fn drop(&mut self) {
        // Finishing on drop keeps a recording valid even when the caller bails out early.
        if let Err(e) = self.close() {
            tracing::error!("{e}");
        }
    }
}

fn run(
    mut writer: mcap::Writer<BufWriter<File>>,
    receiver: Receiver<Command>,
    counters: Arc<Counters>,
    path: PathBuf,
    start_unix_ns: u64,
    flush_interval: Duration,
    flush_on_record_time: bool,
) -> Result<(), EpisodeError> {
    let fail = |message: String| EpisodeError::Writer {
        path: path.clone(),
        message,
    };
    let mut channels: HashMap<String, u16> = HashMap::new();
    let mut schemas: HashMap<String, u16> = HashMap::new();
    let mut sequence: HashMap<u16, u32> = HashMap::new();
    let mut last_flush = Instant::now();
    // Record time (s) up to which chunks have been closed, when flushing on record time.
    let mut flushed_until = 0.0_f64;
    loop {
        let command = match receiver.recv_timeout(flush_interval) {
            Ok(c) => Some(c),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => None,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => Some(Command::Finish),
        };
        match command {
            Some(Command::Record(record)) => {
                counters.depth.fetch_sub(1, Ordering::Relaxed);
                if flush_on_record_time && record.time() >= flushed_until + flush_interval.as_secs_f64() {
                    writer.flush().map_err(|e| fail(e.to_string()))?;
                    flushed_until = record.time();
                }
                let spec = channel_for(&record);
                let channel = match channels.get(&spec.topic) {
                    Some(&id) => id,
                    None => {
                        let schema = match schemas.get(&spec.schema_name) {
                            Some(&id) => id,
                            None => {
                                let id = writer
                                    .add_schema(&spec.schema_name, &spec.schema_encoding, &spec.schema_data)
                                    .map_err(|e| fail(e.to_string()))?;
                                schemas.insert(spec.schema_name.clone(), id);
                                id
                            }
                        };
                        let id = writer
                            .add_channel(schema, &spec.topic, &spec.message_encoding, &Default::default())
                            .map_err(|e| fail(e.to_string()))?;
                        channels.insert(spec.topic.clone(), id);
                        id
                    }
                };
                let (log_time, data) =
                    encode(&record, start_unix_ns).map_err(|m| fail(format!("{}: {m}", spec.topic)))?;
                let seq = sequence.entry(channel).or_insert(0);
                *seq += 1;
                writer
                    .write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: channel,
                            sequence: *seq,
                            log_time,
                            publish_time: log_time,
                        },
                        &data,
                    )
                    .map_err(|e| fail(e.to_string()))?;
                counters.written.fetch_add(1, Ordering::Relaxed);
            }
            Some(Command::Finish) => {
                writer.finish().map_err(|e| fail(e.to_string()))?;
                return Ok(());
            }
            None => {}
        }
        if !flush_on_record_time && last_flush.elapsed() >= flush_interval {
            // Closes the open chunk and flushes it to the OS: a crash loses at most this much.
            writer.flush().map_err(|e| fail(e.to_string()))?;
            last_flush = Instant::now();
        }
    }
}
