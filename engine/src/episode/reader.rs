//! Reading episodes: summary and chunk index for random access by time, streaming iteration by
//! topic, decoding into typed [`Record`]s.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::messages::{decode, expected_schema};
use super::writer::META_RECORD;
use super::{EpisodeError, EpisodeMeta, Record};

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Largest chunk decompressed (1 GiB): a corrupt size field must not drive a huge allocation.
pub(crate) const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// A decompressed chunk and where its messages are: `(channel id, log time, byte range)`.
struct ChunkMessages {
    buffer: Vec<u8>,
    messages: Vec<(u16, u64, std::ops::Range<usize>)>,
}

/// Reads one chunk defensively (the mcap crate trusts the size fields of a file, so a corrupt
/// file could make it allocate without bound): sizes are checked against the file and
/// [`MAX_CHUNK_BYTES`], the CRC is verified, and the records are parsed here.
fn read_chunk(data: &[u8], index: &mcap::records::ChunkIndex) -> Result<ChunkMessages, String> {
    let start = index.chunk_start_offset as usize;
    let end = start
        .checked_add(index.chunk_length as usize)
        .filter(|&e| e <= data.len());
    let Some(end) = end else {
        return Err(format!("chunk at byte {start} runs past the end of the file"));
    };
    let record = &data[start..end];
    let u64_at = |o: usize| {
        record
            .get(o..o + 8)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_le_bytes)
    };
    let u32_at = |o: usize| {
        record
            .get(o..o + 4)
            .and_then(|b| b.try_into().ok())
            .map(u32::from_le_bytes)
    };
    if record.first() != Some(&0x06) || u64_at(1) != Some((end - start - 9) as u64) {
        return Err(format!("no chunk record at byte {start}"));
    }
    let bad = |what: &str| format!("chunk at byte {start}: {what}");
    let short = || bad("header cut short");
    let uncompressed = u64_at(25).ok_or_else(short)?;
    let crc = u32_at(33).ok_or_else(short)?;
    let name_len = u32_at(37).ok_or_else(short)? as usize;
    let name = record.get(41..41usize.saturating_add(name_len)).ok_or_else(short)?;
    let compressed = u64_at(41 + name_len).ok_or_else(short)?;
    let body = record
        .get(49 + name_len..)
        .filter(|b| b.len() as u64 == compressed)
        .ok_or_else(|| bad("wrong compressed size"))?;
    if uncompressed > MAX_CHUNK_BYTES {
        return Err(bad(&format!("claims {uncompressed} uncompressed bytes")));
    }
    let buffer = match name {
        b"zstd" => zstd::bulk::decompress(body, uncompressed as usize).map_err(|e| bad(&format!("zstd: {e}")))?,
        b"" => body.to_vec(),
        other => {
            return Err(bad(&format!(
                "compression '{}' is not supported",
                String::from_utf8_lossy(other)
            )));
        }
    };
    if buffer.len() as u64 != uncompressed {
        return Err(bad(&format!(
            "decompressed to {} bytes, header says {uncompressed}",
            buffer.len()
        )));
    }
    if crc != 0 && crc32fast::hash(&buffer) != crc {
        return Err(bad("CRC mismatch (the chunk is damaged)"));
    }
    let mut messages = Vec::new();
    let mut pos = 0;
    while pos < buffer.len() {
        let opcode = buffer[pos];
        let len = buffer
            .get(pos + 1..pos + 9)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_le_bytes)
            .ok_or_else(|| bad("record cut short"))?;
        let body_start = pos + 9;
        let body_end = usize::try_from(len)
            .ok()
            .and_then(|l| body_start.checked_add(l))
            .filter(|&e| e <= buffer.len())
            .ok_or_else(|| bad("record runs past the chunk"))?;
        if opcode == 0x05 {
            let b = &buffer[body_start..body_end];
            if b.len() < 22 {
                return Err(bad("message record too short"));
            }
            let channel = u16::from_le_bytes([b[0], b[1]]);
            let log_time = u64::from_le_bytes([b[6], b[7], b[8], b[9], b[10], b[11], b[12], b[13]]);
            messages.push((channel, log_time, body_start + 22..body_end));
        }
        pos = body_end;
    }
    Ok(ChunkMessages { buffer, messages })
}

/// One channel of an episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Schema name.
    pub schema: String,
    /// Message encoding.
    pub encoding: String,
    /// Number of messages.
    pub count: u64,
    /// First message (s from the start).
    pub first: f64,
    /// Last message (s from the start).
    pub last: f64,
}

impl ChannelInfo {
    /// Average message rate (Hz).
    pub fn rate_hz(&self) -> f64 {
        if self.count > 1 && self.last > self.first {
            (self.count - 1) as f64 / (self.last - self.first)
        } else {
            0.0
        }
    }
}

/// What an episode holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeInfo {
    /// The file.
    pub path: PathBuf,
    /// File size (bytes).
    pub bytes: u64,
    /// Metadata.
    pub meta: EpisodeMeta,
    /// Channels, by topic.
    pub channels: Vec<ChannelInfo>,
    /// Messages in total.
    pub messages: u64,
    /// Time of the last message (s from the start).
    pub duration: f64,
    /// Chunks in the file.
    pub chunks: usize,
}

/// An open episode (the file is read into memory once).
pub struct EpisodeReader {
    path: PathBuf,
    data: Vec<u8>,
    summary: mcap::Summary,
    meta: EpisodeMeta,
}

impl std::fmt::Debug for EpisodeReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EpisodeReader").field("path", &self.path).finish()
    }
}

pub(crate) fn corrupt(path: &Path, e: &mcap::McapError) -> EpisodeError {
    EpisodeError::Corrupt {
        path: path.to_owned(),
        offset: None,
        message: e.to_string(),
    }
}

/// Reads a file and checks it is a (possibly unfinished) MCAP.
pub(crate) fn read_checked(path: &Path) -> Result<Vec<u8>, EpisodeError> {
    let data = std::fs::read(path).map_err(|source| EpisodeError::Io {
        path: path.to_owned(),
        source,
    })?;
    check_magic(path, data)
}

fn check_magic(path: &Path, data: Vec<u8>) -> Result<Vec<u8>, EpisodeError> {
    if data.is_empty() {
        return Err(EpisodeError::Empty { path: path.to_owned() });
    }
    if !data.starts_with(MAGIC) {
        return Err(EpisodeError::BadMagic { path: path.to_owned() });
    }
    Ok(data)
}

/// Finds the episode metadata among the top-level records (it is written first).
pub(crate) fn find_meta(path: &Path, data: &[u8]) -> Result<EpisodeMeta, EpisodeError> {
    let options = mcap::read::Options::IgnoreEndMagic.into();
    let reader = mcap::read::LinearReader::new_with_options(data, options).map_err(|e| corrupt(path, &e))?;
    for record in reader {
        match record {
            Ok(mcap::records::Record::Metadata(m)) if m.name == META_RECORD => {
                let json = m.metadata.get("json").ok_or_else(|| EpisodeError::Metadata {
                    path: path.to_owned(),
                    message: format!("record '{META_RECORD}' has no 'json' entry"),
                })?;
                return serde_json::from_str(json).map_err(|e| EpisodeError::Metadata {
                    path: path.to_owned(),
                    message: e.to_string(),
                });
            }
            Ok(_) => {}
            Err(e) => return Err(corrupt(path, &e)),
        }
    }
    Err(EpisodeError::Metadata {
        path: path.to_owned(),
        message: format!("no '{META_RECORD}' metadata record"),
    })
}

impl EpisodeReader {
    /// Opens an episode; truncated, empty, foreign or wrongly-typed files are errors naming the
    /// file and what is wrong.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, EpisodeError> {
        let path = path.as_ref().to_owned();
        let data = read_checked(&path)?;
        Self::from_bytes(path, data)
    }

    /// Reads an episode held in memory; `path` is only used to name it in errors (fuzzing,
    /// network transfers).
    pub fn from_bytes(path: PathBuf, data: Vec<u8>) -> Result<Self, EpisodeError> {
        let data = check_magic(&path, data)?;
        let summary = match mcap::Summary::read(&data) {
            Ok(Some(s)) => s,
            Ok(None) => {
                return Err(EpisodeError::Corrupt {
                    path,
                    offset: Some(data.len() as u64),
                    message: "no summary: the recording was not finished (run `p2pt recover`)".into(),
                });
            }
            Err(e) => {
                return Err(EpisodeError::Corrupt {
                    path,
                    offset: Some(data.len() as u64),
                    message: format!("{e}; the file may be truncated (run `p2pt recover`)"),
                });
            }
        };
        for channel in summary.channels.values() {
            let got = channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
            match expected_schema(&channel.topic) {
                Some(expected) if expected != got => {
                    return Err(EpisodeError::WrongSchema {
                        path,
                        topic: channel.topic.clone(),
                        expected: expected.into(),
                        got,
                    });
                }
                _ => {}
            }
        }
        let meta = find_meta(&path, &data)?;
        Ok(Self {
            path,
            data,
            summary,
            meta,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The episode metadata (as recorded; see [`super::dataset`] for later verification).
    pub fn meta(&self) -> &EpisodeMeta {
        &self.meta
    }

    /// Topics in the file.
    pub fn topics(&self) -> Vec<String> {
        let mut topics: Vec<String> = self.summary.channels.values().map(|c| c.topic.clone()).collect();
        topics.sort();
        topics
    }

    fn decode_message(&self, channel: u16, log_time: u64, data: &[u8]) -> Result<Record, EpisodeError> {
        let topic = self
            .summary
            .channels
            .get(&channel)
            .map(|c| c.topic.clone())
            .ok_or_else(|| EpisodeError::Corrupt {
                path: self.path.clone(),
                offset: None,
                message: format!("message at log time {log_time} names unknown channel {channel}"),
            })?;
        decode(&topic, data, log_time, self.meta.start_unix_ns).map_err(|message| EpisodeError::Decode {
            path: self.path.clone(),
            topic,
            log_time,
            message,
        })
    }

    /// Every record in log-time order (streamed chunk by chunk).
    pub fn records(&self) -> impl Iterator<Item = Result<Record, EpisodeError>> + '_ {
        self.records_between(0.0, f64::INFINITY, None)
    }

    /// Records of one topic in time order.
    pub fn records_on<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = Result<Record, EpisodeError>> + 'a {
        self.records_between(0.0, f64::INFINITY, Some(topic))
    }

    /// Records with `from ≤ t < to` (s), optionally of one topic; only the chunks that overlap
    /// the interval are decompressed (random access through the chunk index).
    pub fn records_between<'a>(
        &'a self,
        from: f64,
        to: f64,
        topic: Option<&'a str>,
    ) -> impl Iterator<Item = Result<Record, EpisodeError>> + 'a {
        let start = self.meta.start_unix_ns;
        let ns = |t: f64| {
            if t.is_infinite() {
                u64::MAX
            } else {
                start.saturating_add((t.max(0.0) * 1e9).round() as u64)
            }
        };
        let (lo, hi) = (ns(from), ns(to));
        let mut chunks: Vec<&mcap::records::ChunkIndex> = self
            .summary
            .chunk_indexes
            .iter()
            .filter(|c| c.message_end_time >= lo && c.message_start_time < hi)
            .collect();
        chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
        let wanted = topic.map(|t| {
            self.summary
                .channels
                .values()
                .filter(|c| c.topic == t)
                .map(|c| c.id)
                .collect::<Vec<_>>()
        });
        chunks.into_iter().flat_map(move |index| {
            let messages: Vec<Result<Record, EpisodeError>> = match read_chunk(&self.data, index) {
                Ok(chunk) => chunk
                    .messages
                    .iter()
                    .filter(|(channel, log_time, _)| {
                        *log_time >= lo && *log_time < hi && wanted.as_ref().is_none_or(|ids| ids.contains(channel))
                    })
                    .map(|(channel, log_time, range)| {
                        self.decode_message(*channel, *log_time, &chunk.buffer[range.clone()])
                    })
                    .collect(),
                Err(message) => vec![Err(EpisodeError::Corrupt {
                    path: self.path.clone(),
                    offset: Some(index.chunk_start_offset),
                    message,
                })],
            };
            messages
        })
    }

    /// Channels, counts, times and metadata.
    pub fn info(&self) -> Result<EpisodeInfo, EpisodeError> {
        let start = self.meta.start_unix_ns;
        let mut per_topic: BTreeMap<String, ChannelInfo> = BTreeMap::new();
        for channel in self.summary.channels.values() {
            per_topic.insert(
                channel.topic.clone(),
                ChannelInfo {
                    topic: channel.topic.clone(),
                    schema: channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                    encoding: channel.message_encoding.clone(),
                    count: 0,
                    first: f64::INFINITY,
                    last: 0.0,
                },
            );
        }
        let mut messages = 0;
        let mut duration: f64 = 0.0;
        for index in &self.summary.chunk_indexes {
            let chunk = read_chunk(&self.data, index).map_err(|message| EpisodeError::Corrupt {
                path: self.path.clone(),
                offset: Some(index.chunk_start_offset),
                message,
            })?;
            for (channel, log_time, _) in &chunk.messages {
                let t = log_time.saturating_sub(start) as f64 / 1e9;
                let topic = self
                    .summary
                    .channels
                    .get(channel)
                    .map(|c| c.topic.as_str())
                    .unwrap_or("");
                if let Some(c) = per_topic.get_mut(topic) {
                    c.count += 1;
                    c.first = c.first.min(t);
                    c.last = c.last.max(t);
                }
                messages += 1;
                duration = duration.max(t);
            }
        }
        let channels = per_topic
            .into_values()
            .map(|mut c| {
                if c.count == 0 {
                    c.first = 0.0;
                }
                c
            })
            .collect();
        Ok(EpisodeInfo {
            path: self.path.clone(),
            bytes: self.data.len() as u64,
            meta: self.meta.clone(),
            channels,
            messages,
            duration,
            chunks: self.summary.chunk_indexes.len(),
        })
    }
}
