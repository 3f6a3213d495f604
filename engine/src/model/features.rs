//! Frozen features, computed once per frame and cached beside the dataset.
//!
//! `<dataset>/.features/<key>/<episode stem>.<camera>.safetensors` holds `image [T, N, D]` (the image
//! encoders' tokens, concatenated along the token axis when there are several), `text [L, Dt]`
//! and `text_mask [L]`, and in its metadata the cache key and the episode's fingerprint (length
//! and CRC-32 of the file). The key names every encoder and its weights' fingerprint, so a
//! different encoder or new weights get a folder of their own; an episode that changed since
//! (tracked again, re-recorded) no longer matches its fingerprint and is encoded afresh. A stale
//! entry is never read.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor};

use super::ModelError;
use super::encoder::{ImageEncoder, RgbFrame, TextEncoder, file_fingerprint};
use super::store::{read_tensors, write_tensors};
use crate::perception::clip::decode_image;

/// The encoders of a run, and the cache key they make together.
pub struct Encoders {
    /// Image encoders; their tokens are concatenated.
    pub image: Vec<Box<dyn ImageEncoder>>,
    /// Text encoder.
    pub text: Box<dyn TextEncoder>,
}

impl std::fmt::Debug for Encoders {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Encoders").field("key", &self.key()).finish()
    }
}

impl Encoders {
    /// The cache key: every encoder's key.
    pub fn key(&self) -> String {
        let mut parts: Vec<String> = self.image.iter().map(|e| e.key()).collect();
        parts.push(self.text.key());
        parts.join("+").replace(['/', '\\', ':', ' '], "_")
    }

    /// Tokens per frame over all image encoders.
    pub fn image_tokens(&self) -> i64 {
        self.image.iter().map(|e| e.tokens()).sum()
    }

    /// Encodes frames with every image encoder: `[B, N, D]`, encoders of different widths
    /// zero-padded to the widest.
    pub fn encode_images(&self, frames: &[RgbFrame<'_>]) -> Result<Tensor, ModelError> {
        let width = self.image.iter().map(|e| e.width()).max().unwrap_or(0);
        let mut parts = Vec::with_capacity(self.image.len());
        for e in &self.image {
            let t = e.encode(frames)?;
            let pad = width - e.width();
            parts.push(if pad > 0 { t.constant_pad_nd([0, pad]) } else { t });
        }
        Ok(Tensor::cat(&parts, 1))
    }

    /// Widest image-token width (the width the cached features have).
    pub fn feature_width(&self) -> i64 {
        self.image.iter().map(|e| e.width()).max().unwrap_or(0)
    }
}

/// Cached features of one episode.
#[derive(Debug)]
pub struct EpisodeFeatures {
    /// `[T, N, D]` image tokens per frame (frames in time order).
    pub image: Tensor,
    /// `[L, Dt]` instruction tokens.
    pub text: Tensor,
    /// `[L]` 1 for tokens, 0 for padding.
    pub text_mask: Tensor,
    /// Whether they were just computed (false: read from the cache).
    pub computed: bool,
}

/// The cache file of `episode`'s camera `camera` under `key`.
pub fn cache_path(episode: &Path, key: &str, camera: &str) -> PathBuf {
    let dir = episode.parent().unwrap_or(Path::new("."));
    let stem = episode
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.join(".features")
        .join(key)
        .join(format!("{stem}.{camera}.safetensors"))
}

/// The features of `episode` (camera `camera`, instruction `instruction`): read from the cache
/// when it holds this key and this version of the file, else computed (decoding every frame)
/// and cached. `frames` is the number of image frames the caller indexes by; a cache entry with
/// another count is not used.
pub fn episode_features(
    encoders: &Encoders,
    episode: &Path,
    camera: &str,
    instruction: &str,
    frames: usize,
) -> Result<EpisodeFeatures, ModelError> {
    let key = encoders.key();
    let path = cache_path(episode, &key, camera);
    let fingerprint = file_fingerprint(episode)?;
    if path.is_file()
        && let Ok((mut tensors, meta)) = read_tensors(&path)
        && meta.get("key") == Some(&key)
        && meta.get("episode") == Some(&fingerprint)
        && let (Some(image), Some(text), Some(text_mask)) = (
            tensors.remove("image"),
            tensors.remove("text"),
            tensors.remove("text_mask"),
        )
        && image.size().first() == Some(&(frames as i64))
    {
        return Ok(EpisodeFeatures {
            image,
            text,
            text_mask,
            computed: false,
        });
    }
    let features = compute(encoders, episode, camera, instruction, frames)?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(ModelError::io(dir))?;
    }
    let meta = BTreeMap::from([("key".to_owned(), key), ("episode".to_owned(), fingerprint)]);
    write_tensors(
        &path,
        &[
            ("image".into(), features.image.shallow_clone()),
            ("text".into(), features.text.shallow_clone()),
            ("text_mask".into(), features.text_mask.shallow_clone()),
        ],
        &meta,
    )?;
    Ok(features)
}

fn compute(
    encoders: &Encoders,
    episode: &Path,
    camera: &str,
    instruction: &str,
    frames: usize,
) -> Result<EpisodeFeatures, ModelError> {
    use crate::episode::{EpisodeReader, Record};
    let reader = EpisodeReader::open(episode)?;
    let mut images: BTreeMap<u64, Vec<[u8; 3]>> = BTreeMap::new();
    let mut size = None;
    for record in reader.records_on(&format!("/camera/{camera}/calibration")) {
        if let Record::Calibration { intrinsics, .. } = record? {
            size = Some((intrinsics.width, intrinsics.height));
            break;
        }
    }
    let (width, height) = size.ok_or_else(|| ModelError::Data {
        path: episode.to_owned(),
        message: format!("no intrinsics on /camera/{camera}/calibration"),
    })?;
    for record in reader.records_on(&format!("/camera/{camera}/image")) {
        if let Record::Image { t, format, data, .. } = record? {
            let rgb = decode_image(episode, t, format, &data, width, height)?;
            images.insert(t.max(0.0).to_bits(), rgb);
        }
    }
    if images.len() != frames {
        return Err(ModelError::Data {
            path: episode.to_owned(),
            message: format!("{} images on /camera/{camera}/image, expected {frames}", images.len()),
        });
    }
    let all: Vec<Vec<[u8; 3]>> = images.into_values().collect();
    let mut parts = Vec::new();
    for chunk in all.chunks(16) {
        let batch: Vec<RgbFrame<'_>> = chunk
            .iter()
            .map(|p| RgbFrame {
                width: width as usize,
                height: height as usize,
                pixels: p,
            })
            .collect();
        parts.push(encoders.encode_images(&batch)?);
    }
    let image = Tensor::cat(&parts, 0).to_kind(Kind::Float).to_device(Device::Cpu);
    let (text, mask) = encoders.text.encode(&[instruction])?;
    Ok(EpisodeFeatures {
        image,
        text: text.select(0, 0),
        text_mask: mask.select(0, 0),
        computed: true,
    })
}
