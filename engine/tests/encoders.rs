//! Parity of the native encoders with HuggingFace's implementation, on the small random models
//! and reference outputs of `engine/tests/data/encoders/` (made by `scripts/encoder_vectors.py`
//! with transformers 4.57.6): the same weights loaded strictly by their HF names, the same inputs,
//! outputs within 1e-4 (float32 on CPU; the script measured its own reimplementation at 1.2e-6).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::path::{Path, PathBuf};

use p2pt_engine::model::dinov2::{Dinov2, Dinov2Config};
use p2pt_engine::model::encoder::t5_load_options;
use p2pt_engine::model::siglip::{SiglipVision, SiglipVisionConfig};
use p2pt_engine::model::store::{LoadOptions, load_strict, read_tensors};
use p2pt_engine::model::t5::{T5Config, T5Encoder, Tokens, load_tokenizer};
use tch::{Device, Tensor, nn};

const TOLERANCE: f64 = 1e-4;

fn dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/encoders")
        .join(name)
}

fn reference(name: &str) -> std::collections::BTreeMap<String, Tensor> {
    read_tensors(&dir(name).join("reference.safetensors")).unwrap().0
}

fn assert_close(what: &str, got: &Tensor, expected: &Tensor) {
    assert_eq!(got.size(), expected.size(), "{what}: shape");
    let diff = (got - expected).abs().max().double_value(&[]);
    assert!(diff < TOLERANCE, "{what}: largest difference {diff:.3e}");
}

#[test]
fn dinov2_matches_huggingface_with_and_without_position_interpolation() {
    let config = Dinov2Config::load(&dir("dinov2").join("config.json")).unwrap();
    let mut vs = nn::VarStore::new(Device::Cpu);
    let model = Dinov2::new(&vs.root(), config);
    load_strict(
        &mut vs,
        &dir("dinov2").join("model.safetensors"),
        &LoadOptions::default(),
    )
    .unwrap();
    let r = reference("dinov2");
    for suffix in ["", "_interp"] {
        let (hidden, pooled) = tch::no_grad(|| model.forward(&r[&format!("input.pixel_values{suffix}")]));
        assert_close(
            &format!("last_hidden_state{suffix}"),
            &hidden,
            &r[&format!("output.last_hidden_state{suffix}")],
        );
        assert_close(
            &format!("pooler_output{suffix}"),
            &pooled,
            &r[&format!("output.pooler_output{suffix}")],
        );
    }
}

#[test]
fn siglip_vision_tower_matches_huggingface() {
    let config = SiglipVisionConfig::load(&dir("siglip").join("config.json")).unwrap();
    let mut vs = nn::VarStore::new(Device::Cpu);
    let model = SiglipVision::new(&(vs.root() / "vision_model"), config);
    load_strict(
        &mut vs,
        &dir("siglip").join("model.safetensors"),
        &LoadOptions::default(),
    )
    .unwrap();
    let r = reference("siglip");
    let (hidden, pooled) = tch::no_grad(|| model.forward(&r["input.pixel_values"]));
    assert_close("last_hidden_state", &hidden, &r["output.last_hidden_state"]);
    assert_close("pooler_output", &pooled, &r["output.pooler_output"]);
}

fn check_t5(name: &str) {
    let d = dir(name);
    let config = T5Config::load(&d.join("config.json")).unwrap();
    let mut vs = nn::VarStore::new(Device::Cpu);
    let model = T5Encoder::new(&vs.root(), config).unwrap();
    load_strict(&mut vs, &d.join("model.safetensors"), &t5_load_options()).unwrap();
    let r = reference(name);
    let tokens = Tokens {
        ids: r["input.input_ids"].shallow_clone(),
        mask: r["input.attention_mask"].shallow_clone(),
    };
    let hidden = tch::no_grad(|| model.forward(&tokens));
    assert_close(
        &format!("{name} last_hidden_state"),
        &hidden,
        &r["output.last_hidden_state"],
    );
    // Relative distances beyond max_distance (the bucket clamp).
    let long = Tokens {
        ids: r["input.input_ids_long"].shallow_clone(),
        mask: r["input.input_ids_long"].ones_like(),
    };
    let hidden = tch::no_grad(|| model.forward(&long));
    assert_close(
        &format!("{name} last_hidden_state_long"),
        &hidden,
        &r["output.last_hidden_state_long"],
    );
}

#[test]
fn t5_encoder_gated_gelu_matches_huggingface() {
    check_t5("t5");
}

#[test]
fn t5_encoder_relu_matches_huggingface() {
    check_t5("t5_relu");
}

#[test]
fn tokenizer_json_gives_the_reference_ids() {
    let d = dir("t5");
    let (r, meta) = read_tensors(&d.join("reference.safetensors")).unwrap();
    let texts: Vec<String> = serde_json::from_str(&meta["texts"]).unwrap();
    let texts: Vec<&str> = texts.iter().map(String::as_str).collect();
    let tokenizer = load_tokenizer(&d.join("tokenizer.json")).unwrap();
    let tokens = Tokens::with_tokenizer(&tokenizer, &texts, &d).unwrap();
    let expected = &r["input.input_ids"];
    assert_eq!(tokens.ids.size(), expected.size());
    assert!(tokens.ids.equal(expected), "token ids differ from HF's");
    assert!(tokens.mask.equal(&r["input.attention_mask"]));
}

#[test]
fn mismatched_or_corrupt_weights_are_refused_naming_the_key_and_file() {
    // DINOv2 weights into a wider model: the first key whose shape differs is named.
    let mut config = Dinov2Config::load(&dir("dinov2").join("config.json")).unwrap();
    config.hidden_size = 48;
    let mut vs = nn::VarStore::new(Device::Cpu);
    let _model = Dinov2::new(&vs.root(), config);
    let err = load_strict(
        &mut vs,
        &dir("dinov2").join("model.safetensors"),
        &LoadOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("model.safetensors") && err.contains("shape"), "{err}");

    // SigLIP weights into DINOv2: missing keys.
    let config = Dinov2Config::load(&dir("dinov2").join("config.json")).unwrap();
    let mut vs = nn::VarStore::new(Device::Cpu);
    let _model = Dinov2::new(&vs.root(), config);
    let err = load_strict(
        &mut vs,
        &dir("siglip").join("model.safetensors"),
        &LoadOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("missing key embeddings."), "{err}");

    // A truncated file.
    let tmp = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(dir("t5").join("model.safetensors")).unwrap();
    let cut = tmp.path().join("model.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let config = T5Config::load(&dir("t5").join("config.json")).unwrap();
    let mut vs = nn::VarStore::new(Device::Cpu);
    let _model = T5Encoder::new(&vs.root(), config).unwrap();
    let err = load_strict(&mut vs, &cut, &t5_load_options()).unwrap_err().to_string();
    assert!(
        err.contains("model.safetensors") && err.contains("not a safetensors"),
        "{err}"
    );
}
