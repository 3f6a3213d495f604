//! Restoring a crashed recording: every message up to the last completed chunk is copied into a
//! new, valid MCAP (with summary and index). The damaged file is left as it is.

use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::EpisodeError;
use super::reader::{MAX_CHUNK_BYTES, corrupt, read_checked};

/// What [`recover`] restored.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecoverReport {
    /// The damaged input.
    pub input: PathBuf,
    /// The restored file.
    pub output: PathBuf,
    /// Messages restored.
    pub messages: u64,
    /// Complete chunks read.
    pub chunks: u64,
    /// Metadata records restored.
    pub metadata: u64,
    /// Size of the damaged input (bytes).
    pub input_bytes: u64,
    /// Why reading stopped, when it did not reach a valid end.
    pub stopped: Option<String>,
}

/// Copies everything readable from `input` into a new file `output` (which must not exist).
pub fn recover(input: impl AsRef<Path>, output: impl AsRef<Path>) -> Result<RecoverReport, EpisodeError> {
    let input = input.as_ref().to_owned();
    let output = output.as_ref().to_owned();
    let data = read_checked(&input)?;
    let out_err = |message: String| EpisodeError::Writer {
        path: output.clone(),
        message,
    };
    let file = File::options()
        .write(true)
        .create_new(true)
        .open(&output)
        .map_err(|source| EpisodeError::Io {
            path: output.clone(),
            source,
        })?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .library(format!("p2pt {} (recovered)", crate::VERSION))
        .create(BufWriter::new(file))
        .map_err(|e| out_err(e.to_string()))?;

    let mut report = RecoverReport {
        input: input.clone(),
        output: output.clone(),
        messages: 0,
        chunks: 0,
        metadata: 0,
        input_bytes: data.len() as u64,
        stopped: None,
    };
    // Old schema/channel ids → ids in the new file.
    let mut schemas: HashMap<u16, (String, String, Vec<u8>)> = HashMap::new();
    let mut new_schema: HashMap<u16, u16> = HashMap::new();
    let mut new_channel: HashMap<u16, u16> = HashMap::new();
    let mut pending_channels: HashMap<u16, mcap::records::Channel> = HashMap::new();

    let mut handle = |record: mcap::records::Record,
                      writer: &mut mcap::Writer<BufWriter<File>>,
                      report: &mut RecoverReport|
     -> Result<(), EpisodeError> {
        use mcap::records::Record as R;
        match record {
            R::Schema { header, data } => {
                schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            R::Channel(c) => {
                pending_channels.insert(c.id, c);
            }
            R::Message { header, data } => {
                let id = match new_channel.get(&header.channel_id) {
                    Some(&id) => id,
                    None => {
                        let c = pending_channels.get(&header.channel_id).ok_or_else(|| {
                            corrupt(
                                &input,
                                &mcap::McapError::UnknownChannel(header.sequence, header.channel_id),
                            )
                        })?;
                        let schema_id = match new_schema.get(&c.schema_id) {
                            Some(&id) => id,
                            None if c.schema_id == 0 => 0,
                            None => {
                                let (name, encoding, bytes) = schemas.get(&c.schema_id).ok_or_else(|| {
                                    corrupt(&input, &mcap::McapError::UnknownSchema(c.topic.clone(), c.schema_id))
                                })?;
                                let id = writer
                                    .add_schema(name, encoding, bytes)
                                    .map_err(|e| out_err(e.to_string()))?;
                                new_schema.insert(c.schema_id, id);
                                id
                            }
                        };
                        let id = writer
                            .add_channel(schema_id, &c.topic, &c.message_encoding, &c.metadata)
                            .map_err(|e| out_err(e.to_string()))?;
                        new_channel.insert(header.channel_id, id);
                        id
                    }
                };
                let header = mcap::records::MessageHeader {
                    channel_id: id,
                    ..header
                };
                writer
                    .write_to_known_channel(&header, &data)
                    .map_err(|e| out_err(e.to_string()))?;
                report.messages += 1;
            }
            R::Metadata(m) => {
                writer.write_metadata(&m).map_err(|e| out_err(e.to_string()))?;
                report.metadata += 1;
            }
            _ => {}
        }
        Ok(())
    };

    let mut reader = mcap::read::LinearReader::new_with_options(&data, mcap::read::Options::IgnoreEndMagic.into())
        .map_err(|e| corrupt(&input, &e))?;
    loop {
        match reader.next() {
            None => break,
            Some(Err(e)) => {
                report.stopped = Some(e.to_string());
                break;
            }
            Some(Ok(mcap::records::Record::Chunk { header, data: chunk }))
                if header.uncompressed_size > MAX_CHUNK_BYTES || header.compressed_size != chunk.len() as u64 =>
            {
                report.stopped = Some(format!(
                    "damaged chunk header ({} bytes claimed uncompressed, {} compressed of {})",
                    header.uncompressed_size,
                    header.compressed_size,
                    chunk.len()
                ));
                break;
            }
            Some(Ok(mcap::records::Record::Chunk { header, data: chunk })) if !chunk_is_intact(&header, &chunk) => {
                report.stopped = Some("damaged chunk (decompression or CRC check failed)".into());
                break;
            }
            Some(Ok(mcap::records::Record::Chunk { header, data: chunk })) => {
                // A chunk is taken whole or not at all: its records are decoded first.
                let records: Result<Vec<_>, _> =
                    mcap::read::ChunkReader::new(header, &chunk).and_then(|r| r.collect::<Result<Vec<_>, _>>());
                match records {
                    Ok(records) => {
                        for r in records {
                            handle(r.into_owned(), &mut writer, &mut report)?;
                        }
                        report.chunks += 1;
                    }
                    Err(e) => {
                        report.stopped = Some(format!("damaged chunk: {e}"));
                        break;
                    }
                }
            }
            Some(Ok(mcap::records::Record::DataEnd(_))) => break,
            Some(Ok(record)) => handle(record.into_owned(), &mut writer, &mut report)?,
        }
    }
    writer.finish().map_err(|e| out_err(e.to_string()))?;
    Ok(report)
}

/// Decompresses (bounded) and checks the CRC before the mcap crate parses a chunk: it trusts
/// the record sizes inside, which in a damaged chunk could be anything.
fn chunk_is_intact(header: &mcap::records::ChunkHeader, data: &[u8]) -> bool {
    let buffer = match header.compression.as_str() {
        "zstd" => match zstd::bulk::decompress(data, header.uncompressed_size as usize) {
            Ok(b) => b,
            Err(_) => return false,
        },
        "" => data.to_vec(),
        _ => return false,
    };
    buffer.len() as u64 == header.uncompressed_size
        && (header.uncompressed_crc == 0 || crc32fast::hash(&buffer) == header.uncompressed_crc)
}
