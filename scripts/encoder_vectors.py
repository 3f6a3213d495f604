#!/usr/bin/env python3
"""Write small parity test vectors for the frozen HuggingFace encoders (DINOv2, SigLIP vision, T5).

The Rust engine reimplements these encoders natively (tch). This script builds a *tiny*,
randomly initialised model of each real architecture with transformers' own classes (so the
parameter names and the forward pass are HuggingFace's), saves it with `save_pretrained`, and
records fixed inputs and HuggingFace's outputs, so that a Rust test can load the same
`model.safetensors`, run the same inputs and compare.

It is run once by hand, NOT in CI; its outputs are committed under engine/tests/data/encoders/.
Rerunning it gives the same files (fixed seeds, single thread, deterministic algorithms) as long
as the pinned versions below are used. How to run it (from the repository root; the venv lives
outside the repo):

    python3 -m venv /tmp/venv-enc
    /tmp/venv-enc/bin/pip install torch==2.13.0 transformers==4.57.6 tokenizers==0.22.2 \
        safetensors==0.8.0 numpy==2.4.6
    /tmp/venv-enc/bin/python scripts/encoder_vectors.py --out engine/tests/data/encoders

Only CPU is used (a CUDA build of torch works too; no GPU is needed).

transformers is pinned to 4.57.6 on purpose: in 4.x the in-memory parameter names ARE the names
stored in the checkpoints on the Hub (facebook/dinov2-*, google/siglip-*, t5-*/google/flan-t5-*),
so `save_pretrained` writes them verbatim. transformers 5.x renames modules internally and maps
names on load/save; its SiglipVisionModel.save_pretrained drops the `vision_model.` prefix that
the Hub checkpoints have. The forward math is the same in 5.x (checked by loading these files
with transformers 5.27.1 when they were made).

requirements (pinned, the versions these files were made with):
    torch==2.13.0
    transformers==4.57.6
    tokenizers==0.22.2
    safetensors==0.8.0
    numpy==2.4.6
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import shutil
import sys
from pathlib import Path

os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_NO_ADVISORY_WARNINGS", "1")

import torch  # noqa: E402
from safetensors import safe_open  # noqa: E402
from torch import nn  # noqa: E402

import tokenizers  # noqa: E402
import transformers  # noqa: E402
from tokenizers import Regex, decoders, models, normalizers, pre_tokenizers, processors, trainers  # noqa: E402
from transformers import (  # noqa: E402
    Dinov2Config,
    Dinov2Model,
    SiglipVisionConfig,
    SiglipVisionModel,
    T5Config,
    T5EncoderModel,
)
from transformers.models.dinov2 import modeling_dinov2  # noqa: E402
from transformers.models.siglip import modeling_siglip  # noqa: E402
from transformers.models.t5 import modeling_t5  # noqa: E402

PINNED = {"transformers": "4.57.6", "torch": "2.13.0", "tokenizers": "0.22.2"}
HF_FILES = {"config.json", "model.safetensors"}

# ----------------------------------------------------------------------------- helpers


def randomize_(model: nn.Module, seed: int) -> None:
    """Re-initialise every parameter with O(1)-scale random values.

    HF's own init leaves LayerNorm/RMSNorm weights at 1 and biases at 0, layer-scale lambdas at a
    constant and uses std 0.02 everywhere, which would hide bugs (a missing bias, a swapped norm,
    wrong attention scaling). Linear/conv weights get std 1/sqrt(fan_in) so activations stay O(1).
    """
    g = torch.Generator().manual_seed(seed)

    def normal(p, std):
        p.copy_(torch.randn(p.shape, generator=g) * std)

    def uniform(p, lo, hi):
        p.copy_(lo + (hi - lo) * torch.rand(p.shape, generator=g))

    done = set()
    with torch.no_grad():
        for _, mod in model.named_modules():
            params = dict(mod.named_parameters(recurse=False))
            if not params:
                continue
            if isinstance(mod, (nn.LayerNorm, modeling_t5.T5LayerNorm)):
                uniform(params["weight"], 0.5, 1.5)
                if "bias" in params:
                    normal(params["bias"], 0.1)
            elif isinstance(mod, (nn.Linear, nn.Conv2d)):
                w = params["weight"]
                normal(w, w[0].numel() ** -0.5)
                if params.get("bias") is not None:
                    normal(params["bias"], 0.1)
            elif isinstance(mod, nn.Embedding):
                normal(params["weight"], 1.0)
            elif isinstance(mod, nn.MultiheadAttention):
                normal(params["in_proj_weight"], params["in_proj_weight"].shape[1] ** -0.5)
                normal(params["in_proj_bias"], 0.1)
            elif isinstance(mod, modeling_dinov2.Dinov2LayerScale):
                uniform(params["lambda1"], 0.5, 1.5)
            elif isinstance(mod, modeling_dinov2.Dinov2Embeddings):
                normal(params["cls_token"], 1.0)
                normal(params["position_embeddings"], 1.0)
                # mask_token stays zero: it is only used with bool_masked_pos (pre-training).
            elif isinstance(mod, modeling_siglip.SiglipMultiheadAttentionPoolingHead):
                normal(params["probe"], 1.0)
            else:
                raise RuntimeError(f"randomize_: unhandled module {type(mod).__name__}")
            done.update(id(p) for p in params.values())
    missed = [n for n, p in model.named_parameters() if id(p) not in done]
    missed = [n for n in missed if not n.endswith("mask_token")]
    if missed:
        raise RuntimeError(f"randomize_: parameters left at HF init: {missed}")


def reset_dir(d: Path) -> None:
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)


def save_hf(model: nn.Module, d: Path) -> None:
    model.save_pretrained(d, safe_serialization=True)
    for f in d.iterdir():
        if f.name not in HF_FILES:
            f.unlink()  # e.g. generation_config.json
    missing = HF_FILES - {f.name for f in d.iterdir()}
    if missing:
        raise RuntimeError(f"save_pretrained did not write {missing} in {d}")


def reload(cls, d: Path) -> nn.Module:
    """Load the files just written, so the reference outputs come from what is on disk."""
    m = cls.from_pretrained(d, attn_implementation="eager", torch_dtype=torch.float32)
    return m.eval()


def write_reference(d: Path, tensors: dict[str, torch.Tensor], meta: dict[str, str]) -> None:
    for k, t in tensors.items():
        if t.dtype not in (torch.float32, torch.int64):
            raise RuntimeError(f"{k}: unexpected dtype {t.dtype}")
    meta = {"generator": "scripts/encoder_vectors.py", **versions(), **meta}
    path = d / "reference.safetensors"
    save_safetensors_sorted(path, tensors, meta)
    with safe_open(str(path), "pt") as f:  # round trip through the real reader
        assert f.metadata() == meta and set(f.keys()) == set(tensors)
        for k, t in tensors.items():
            assert torch.equal(f.get_tensor(k), t), k


def save_safetensors_sorted(path: Path, tensors: dict[str, torch.Tensor], meta: dict[str, str]) -> None:
    """Write a safetensors file byte-for-byte reproducibly.

    `safetensors.torch.save_file` stores `__metadata__` through a hash map, so the key order in
    the header (and the file's bytes) changes from run to run. Same format, written by hand:
    u64-LE header length, JSON header (metadata and tensors in sorted order, padded with spaces
    to a multiple of 8), then the little-endian tensor data back to back.
    """
    dtypes = {torch.float32: "F32", torch.int64: "I64"}
    header: dict = {"__metadata__": dict(sorted(meta.items()))}
    blobs, off = [], 0
    for k in sorted(tensors):
        t = tensors[k].detach().contiguous().cpu()
        b = t.numpy().astype(t.numpy().dtype.newbyteorder("<"), copy=False).tobytes()
        header[k] = {"dtype": dtypes[t.dtype], "shape": list(t.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode()
    h += b" " * (-len(h) % 8)
    path.write_bytes(len(h).to_bytes(8, "little") + h + b"".join(blobs))


def versions() -> dict[str, str]:
    return {
        "transformers_version": transformers.__version__,
        "torch_version": torch.__version__.split("+")[0],
        "tokenizers_version": tokenizers.__version__,
    }


def param_listing(d: Path) -> list[tuple[str, list[int], str]]:
    with safe_open(str(d / "model.safetensors"), "pt") as f:
        return [(k, list(f.get_slice(k).get_shape()), f.get_slice(k).get_dtype()) for k in sorted(f.keys())]


def source_lines(obj, needle: str, after: int) -> str:
    lines = inspect.getsource(obj).splitlines()
    for i, line in enumerate(lines):
        if needle in line:
            return "\n".join(lines[i : i + after + 1])
    raise RuntimeError(f"{needle!r} not found in source of {obj}")


def check_close(name: str, a: torch.Tensor, b: torch.Tensor, tol: float = 1e-5) -> None:
    err = (a - b).abs().max().item()
    if err > tol:
        raise RuntimeError(f"{name}: max abs diff {err} > {tol}")


# ----------------------------------------------------------------------------- DINOv2


def make_dinov2(out: Path) -> dict:
    d = out / "dinov2"
    reset_dir(d)
    torch.manual_seed(0)
    cfg = Dinov2Config(
        hidden_size=32,
        num_hidden_layers=2,
        num_attention_heads=4,
        mlp_ratio=4,
        hidden_act="gelu",
        layer_norm_eps=1e-6,
        image_size=56,
        patch_size=14,
        num_channels=3,
        qkv_bias=True,
        layerscale_value=1.0,
        drop_path_rate=0.0,
        use_swiglu_ffn=False,
    )
    model = Dinov2Model(cfg).eval()
    randomize_(model, seed=1)
    save_hf(model, d)
    model = reload(Dinov2Model, d)

    g = torch.Generator().manual_seed(2)
    px = torch.randn(2, 3, 56, 56, generator=g)
    px_i = torch.randn(1, 3, 70, 42, generator=g)  # 5x3 patches: non-square -> interpolated pos-emb
    with torch.no_grad():
        o = model(pixel_values=px)
        oi = model(pixel_values=px_i)
        # cross-check eager vs. sdpa attention
        sdpa = Dinov2Model.from_pretrained(d, attn_implementation="sdpa").eval()
        check_close("dinov2 sdpa", sdpa(pixel_values=px).last_hidden_state, o.last_hidden_state)
        check_close("dinov2 sdpa interp", sdpa(pixel_values=px_i).last_hidden_state, oi.last_hidden_state)
    write_reference(
        d,
        {
            "input.pixel_values": px,
            "output.last_hidden_state": o.last_hidden_state,
            "output.pooler_output": o.pooler_output,
            "input.pixel_values_interp": px_i,
            "output.last_hidden_state_interp": oi.last_hidden_state,
            "output.pooler_output_interp": oi.pooler_output,
        },
        {"model": "dinov2", "class": "Dinov2Model"},
    )
    return {"dir": d, "interp_src": source_lines(modeling_dinov2.Dinov2Embeddings, "nn.functional.interpolate(", 5)}


# ----------------------------------------------------------------------------- SigLIP


def make_siglip(out: Path) -> dict:
    d = out / "siglip"
    reset_dir(d)
    torch.manual_seed(0)
    cfg = SiglipVisionConfig(
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=2,
        num_attention_heads=4,
        num_channels=3,
        image_size=32,
        patch_size=8,
        hidden_act="gelu_pytorch_tanh",
        layer_norm_eps=1e-6,
        vision_use_head=True,
    )
    model = SiglipVisionModel(cfg).eval()
    if not hasattr(model.vision_model, "head"):
        raise RuntimeError("expected the attention-pooling head")
    randomize_(model, seed=1)
    save_hf(model, d)
    model = reload(SiglipVisionModel, d)

    g = torch.Generator().manual_seed(2)
    px = torch.randn(2, 3, 32, 32, generator=g)
    with torch.no_grad():
        o = model(pixel_values=px)
        sdpa = SiglipVisionModel.from_pretrained(d, attn_implementation="sdpa").eval()
        check_close("siglip sdpa", sdpa(pixel_values=px).pooler_output, o.pooler_output)
    write_reference(
        d,
        {
            "input.pixel_values": px,
            "output.last_hidden_state": o.last_hidden_state,
            "output.pooler_output": o.pooler_output,
        },
        {"model": "siglip", "class": "SiglipVisionModel"},
    )
    return {"dir": d}


# ----------------------------------------------------------------------------- T5

CORPUS = [
    "hammer the nail",
    "hammer the nail into the board",
    "pour water from the cup into the bowl",
    "pour the milk into the glass",
    "brush the table",
    "brush the crumbs off the plate",
    "turn the screw with the screwdriver",
    "tighten the bolt with the wrench",
    "loosen the nut with the wrench",
    "slice the cucumber with the knife",
    "cut the bread with the knife",
    "chop the onion on the cutting board",
    "peel the potato with the peeler",
    "stir with the spoon",
    "stir the soup in the pot with the ladle",
    "scoop the rice with the spoon",
    "wipe the table with the sponge",
    "wipe the spill with the towel",
    "sweep the floor with the broom",
    "open the drawer and take out the fork",
    "close the lid of the pot",
    "pick up the red cup",
    "put the green bowl on the shelf",
    "place the mug next to the kettle",
    "move the pan to the left burner",
    "push the button on the toaster",
    "pull the handle of the door",
    "lift the bottle and pour the oil",
    "hang the towel on the hook",
    "fold the cloth on the counter",
    "dig a hole with the shovel",
    "rake the leaves in the garden",
    "water the plant with the watering can",
    "paint the wall with the roller",
    "draw a line with the pencil and the ruler",
    "write on the paper with the pen",
    "erase the board with the eraser",
    "sharpen the pencil",
    "staple the papers together",
    "tape the two sheets together",
    "saw the plank in half",
    "drill a hole in the wall",
    "sand the edge of the board",
    "clamp the board to the bench",
    "measure the table with the tape",
    "use the tongs to turn the steak",
    "flip the pancake with the spatula",
    "whisk the eggs in the bowl",
    "grate the cheese over the pasta",
    "spread the butter on the toast with the knife",
    "unscrew the cap of the bottle",
    "screw the lid back onto the tin",
    "knead the dough on the floured counter",
    "roll the dough with the rolling pin",
    "mash the potatoes with the masher",
    "crack the egg on the rim of the bowl",
    "press the lemon over the salad",
    "season the soup with salt and pepper",
    "rinse the glass under the faucet",
    "dry the dishes with a clean towel",
    "load the plates into the dishwasher",
    "empty the trash can into the bin",
    "hammer the wooden peg into the hole",
    "pry the nail out with the claw of the hammer",
    "file the rough edge of the metal bar",
    "solder the wire onto the circuit board",
    "strip the insulation from the cable",
    "coil the rope and hang it on the peg",
    "tie the string around the package",
    "cut the ribbon with the scissors",
    "glue the handle back onto the mug",
    "scrub the pan with the steel wool",
    "polish the silver spoon with the cloth",
    "iron the shirt on the ironing board",
    "button the coat and close the bag",
    "water the flowers in the pot",
    "trim the hedge with the shears",
    "mow the lawn near the fence",
    "plant the seeds in the soil",
    "carry the basket of apples to the kitchen",
    "stack the blocks into a tall tower",
    "sort the screws by length into the tray",
    "insert the plug into the socket",
    "switch off the lamp on the desk",
    "press the lever to lower the arm",
    "rotate the valve a half turn clockwise",
    "align the peg with the hole and push it in",
    "grasp the handle firmly and lift slowly",
    "release the gripper above the container",
    "stack the cups upside down on the rack",
    "hand the wrench to the person on the left",
    "bring the yellow sponge from the sink",
    "grab the blue marker and draw a circle",
    "spray the window and wipe it dry",
    "fill the kettle with cold water",
    "boil the water and make some tea",
    "cover the tray with the foil",
    "fasten the buckle of the strap",
    "thread the needle and sew the button",
    "hold the funnel over the bottle opening",
    "tilt the pitcher slowly until it pours",
    "shake the box gently to hear the contents",
    "level the shelf using the spirit level",
    "tap the chisel lightly with the mallet",
    "carve a notch in the stick with the blade",
    "light the candle with the match",
    "feed the paper into the printer tray",
    "type the word on the keyboard",
    "turn the knob of the oven to the right",
    "hang the picture frame on the nail",
    "Pick up the hammer.",
    "Hand me the screwdriver, please.",
    "Then put the spoon in the cup!",
    "Is the bowl on the table?",
]

TEXTS = [
    # in-corpus words only
    "pour water from the cup into the bowl",
    # upper case and punctuation (N, A, L never occur in the corpus: <unk>, adjacent unknowns fuse)
    "Hammer the NAIL, then stir!",
    # long sentence (relative distances >= 8 reach the logarithmic buckets) with unseen words:
    # the letters z, q and j never occur in the corpus, so they become <unk>
    "slice the zucchini with the knife and then wipe the quartz table with the sponge, next to the jar",
]


def make_tokenizer() -> tokenizers.Tokenizer:
    """A Unigram tokenizer in the layout transformers' T5Converter gives t5's spiece.model.

    The real T5 normalizer starts with `Precompiled(charsmap of sentencepiece's nmt_nfkc)`; a
    charsmap can only be produced by sentencepiece, so NFKC stands in for it here.
    """
    tok = tokenizers.Tokenizer(models.Unigram())
    tok.normalizer = normalizers.Sequence(
        [
            normalizers.NFKC(),
            normalizers.Strip(left=False, right=True),
            normalizers.Replace(Regex(" {2,}"), "▁"),
        ]
    )
    tok.pre_tokenizer = pre_tokenizers.Metaspace(replacement="▁", prepend_scheme="always", split=True)
    tok.decoder = decoders.Metaspace(replacement="▁", prepend_scheme="always", split=True)
    trainer = trainers.UnigramTrainer(
        vocab_size=300,
        special_tokens=["<pad>", "</s>", "<unk>"],
        unk_token="<unk>",
        show_progress=False,
    )
    tok.train_from_iterator(CORPUS, trainer=trainer)
    # The trainer's piece set is stable, but its scores differ in the last bits and equal-score
    # pieces come out in a different order from run to run (hash-map order). Rebuild the model
    # in a canonical order, as sentencepiece orders a vocabulary: specials, then by descending
    # score (rounded to 8 decimals), then by piece.
    vocab = json.loads(tok.to_str())["model"]["vocab"]
    specials, pieces = vocab[:3], vocab[3:]
    assert [p for p, _ in specials] == ["<pad>", "</s>", "<unk>"], specials
    pieces = sorted(((p, round(sc, 8)) for p, sc in pieces), key=lambda ps: (-ps[1], ps[0]))
    tok.model = models.Unigram([(p, 0.0) for p, _ in specials] + pieces, unk_id=2, byte_fallback=False)
    assert tok.token_to_id("<pad>") == 0 and tok.token_to_id("</s>") == 1 and tok.token_to_id("<unk>") == 2
    tok.post_processor = processors.TemplateProcessing(
        single=["$A", "</s>"], pair=["$A", "</s>", "$B", "</s>"], special_tokens=[("</s>", 1)]
    )
    return tok


def encode(tok: tokenizers.Tokenizer) -> tuple[torch.Tensor, torch.Tensor, list[list[str]]]:
    encs = [tok.encode(t) for t in TEXTS]
    L = max(len(e.ids) for e in encs)
    ids = torch.zeros(len(encs), L, dtype=torch.int64)  # right-padded with <pad> = 0
    mask = torch.zeros(len(encs), L, dtype=torch.int64)
    for i, e in enumerate(encs):
        ids[i, : len(e.ids)] = torch.tensor(e.ids)
        mask[i, : len(e.ids)] = 1
        assert e.ids[-1] == 1, "post-processor must append </s>"
    seen = set("".join(CORPUS))
    assert not seen & set("qzjNAL"), "the test texts rely on q, z, j, N, A, L never occurring in the corpus"
    assert 2 in encs[1].ids and 2 in encs[2].ids, "unseen characters must produce <unk>"
    assert L >= 9, "need relative distances >= 8 to exercise the log buckets"
    # tokenizers reports an unknown piece by its text; mark it so the listing shows the <unk> id
    tokens = [[t if i != 2 else f"<unk>({t})" for t, i in zip(e.tokens, e.ids)] for e in encs]
    return ids, mask, tokens


def make_t5(out: Path, name: str, ffp: str, tok: tokenizers.Tokenizer) -> dict:
    d = out / name
    reset_dir(d)
    torch.manual_seed(0)
    cfg = T5Config(
        vocab_size=tok.get_vocab_size(),
        d_model=32,
        d_kv=8,
        num_heads=4,
        d_ff=64,
        num_layers=2,
        num_decoder_layers=2,
        feed_forward_proj=ffp,
        relative_attention_num_buckets=32,
        relative_attention_max_distance=128,
        layer_norm_epsilon=1e-6,
        dropout_rate=0.1,
        pad_token_id=0,
        eos_token_id=1,
        decoder_start_token_id=0,
        # as in the real checkpoints: t5-v1_1 / flan-t5 untie the LM head, original t5 ties it
        tie_word_embeddings=(ffp == "relu"),
    )
    model = T5EncoderModel(cfg).eval()
    randomize_(model, seed=1)
    save_hf(model, d)
    tok.save(str(d / "tokenizer.json"))
    model = reload(T5EncoderModel, d)

    ids, mask, tokens = encode(tok)
    g = torch.Generator().manual_seed(2)
    ids_long = torch.randint(3, cfg.vocab_size, (1, 160), generator=g, dtype=torch.int64)
    with torch.no_grad():
        h = model(input_ids=ids, attention_mask=mask).last_hidden_state
        h_long = model(input_ids=ids_long).last_hidden_state
        # the padded rows must not depend on what sits in the padding
        h2 = model(input_ids=torch.where(mask.bool(), ids, 5), attention_mask=mask).last_hidden_state
        check_close(f"{name} pad independence", h2 * mask[..., None], h * mask[..., None], 1e-6)
    write_reference(
        d,
        {
            "input.input_ids": ids,
            "input.attention_mask": mask,
            "output.last_hidden_state": h,
            "input.input_ids_long": ids_long,
            "output.last_hidden_state_long": h_long,
        },
        {"model": name, "class": "T5EncoderModel", "texts": json.dumps(TEXTS, ensure_ascii=False),
         "tokens": json.dumps(tokens, ensure_ascii=False)},
    )
    return {"dir": d, "ids": ids, "mask": mask, "tokens": tokens}


# ----------------------------------------------------------------------------- README


def fmt_table(d: Path) -> str:
    with safe_open(str(d / "reference.safetensors"), "pt") as f:
        rows = [(k, list(f.get_slice(k).get_shape()), f.get_slice(k).get_dtype()) for k in f.keys()]
    return "\n".join(f"| `{k}` | {s} | {t} |" for k, s, t in rows)


def fmt_params(d: Path) -> str:
    return "\n".join(f"    {k} {s} {t}" for k, s, t in param_listing(d))


def cfg_line(d: Path) -> str:
    cfg = json.loads((d / "config.json").read_text())
    drop = {"architectures", "transformers_version", "torch_dtype", "dtype", "model_type"}
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in sorted(cfg.items()) if k not in drop)


def write_readme(out: Path, dino: dict, t5: dict) -> None:
    v = versions()
    ids = t5["ids"].tolist()
    mask_rows = t5["mask"].sum(1).tolist()
    texts = "\n".join(
        f"{i}. `{json.dumps(t, ensure_ascii=False)}` -> {n} tokens: `{' '.join(tok)}`"
        for i, (t, n, tok) in enumerate(zip(TEXTS, mask_rows, t5["tokens"]))
    )
    idlines = "\n".join(f"    {r}" for r in ids)
    text = f"""# Encoder parity vectors

Tiny, randomly initialised HuggingFace encoders with the real architectures and real parameter
names, plus fixed inputs and HuggingFace's outputs, for checking the native (tch) encoders.
Generated by `scripts/encoder_vectors.py` (run once by hand, not in CI) with
transformers {v['transformers_version']}, torch {v['torch_version']} (CPU, float32, eval mode,
eager attention), tokenizers {v['tokenizers_version']}. Do not edit by hand: rerun the script.

Each directory holds `config.json` and `model.safetensors` exactly as `save_pretrained` wrote
them, and `reference.safetensors` with the inputs (`input.*`) and outputs (`output.*`).
All floats are float32, token ids and masks int64. Every weight was re-randomised (LayerNorm /
RMSNorm weights in U(0.5, 1.5), biases N(0, 0.1), DINOv2 layer-scale lambdas in U(0.5, 1.5),
linear / conv weights N(0, 1/fan_in), embeddings, position embeddings, CLS token and SigLIP probe
N(0, 1)), so none sits at the 1 / 0 / constant values that would hide bugs. Expect agreement to
about 1e-5 (absolute) on CPU in float32.

## dinov2 (`Dinov2Model`)

Config: {cfg_line(dino['dir'])}

| key | shape | dtype |
| --- | --- | --- |
{fmt_table(dino['dir'])}

- `input.pixel_values` is 56x56 = the config's image_size: 4x4 patches, the position embeddings
  are used as they are (no interpolation). Sequence = 1 CLS + 16 patches.
- `input.pixel_values_interp` is 70 (H) x 42 (W): 5x3 patches, so the 4x4 patch position grid is
  resized to 5x3 (`interpolate_pos_encoding`). HF skips the interpolation only when the number of
  patches equals the number of positions AND height == width. The exact call in
  `Dinov2Embeddings.interpolate_pos_encoding` of this transformers version is

  ```python
{dino['interp_src']}
  ```

  i.e. bicubic, `align_corners=False`, output `size=(H // patch, W // patch)` given directly
  (no `scale_factor`, no +0.1 offset, no antialias), done in float32 on the (1, dim, 4, 4) grid of
  the patch position embeddings; the CLS position embedding is not interpolated. In tch:
  `upsample_bicubic2d(&grid, [h, w], false, None, None)`.
- `output.pooler_output` is the CLS row of `output.last_hidden_state` (after the final
  `layernorm`).

## siglip (`SiglipVisionModel`, vision tower with the attention-pooling head)

Config: {cfg_line(out / 'siglip')}

| key | shape | dtype |
| --- | --- | --- |
{fmt_table(out / 'siglip')}

- `input.pixel_values` is 32x32 = image_size: 4x4 patches, no CLS token, position embeddings not
  interpolated (SigLIP only interpolates when `interpolate_pos_encoding=True` is passed).
- `output.pooler_output` is the head: `probe` (1,1,D) attends over `post_layernorm(last hidden)`
  with `torch.nn.MultiheadAttention` (packed `in_proj_weight` [3D, D] = q;k;v, `in_proj_bias`
  [3D], `out_proj`), then `x = x + mlp(layernorm(x))`, row 0.

## t5 and t5_relu (`T5EncoderModel`)

`t5` has `feed_forward_proj="gated-gelu"` (t5-v1_1 / flan-t5: `wi_0`, `wi_1`, `wo`, gelu_new),
`t5_relu` has `feed_forward_proj="relu"` (original t5: `wi`, `wo`). Same tokenizer, inputs and
seeds in both.

t5 config: {cfg_line(out / 't5')}

t5_relu config: {cfg_line(out / 't5_relu')}

| key | shape | dtype |
| --- | --- | --- |
{fmt_table(out / 't5')}

`tokenizer.json` (the same file in both directories) is a Unigram tokenizer trained with the
`tokenizers` library on the robot-instruction corpus in the script, in the layout transformers'
T5 converter produces: normalizer `NFKC` (standing in for T5's sentencepiece `Precompiled`
nmt_nfkc charsmap) + `Strip(right)` + `Replace(" {{2,}}", "▁")`, pre-tokenizer
`Metaspace("▁", prepend_scheme="always")`, Unigram model, special tokens `<pad>`=0, `</s>`=1,
`<unk>`=2, post-processor `$A </s>`. Vocabulary size {json.loads((out / 't5' / 'config.json').read_text())['vocab_size']}
(= the models' `vocab_size`; no `<extra_id_*>` tokens).

The texts (also in the `texts` / `tokens` metadata of `reference.safetensors`):

{texts}

`input.input_ids` (right-padded with `<pad>` = 0; `input.attention_mask` is 1 on real tokens):

{idlines}

`output.last_hidden_state` was computed with that attention mask. Rows at padded positions are
real numbers too (the mask only removes padded *keys*), and they are compared as well.
`input.input_ids_long` is 160 random ids (3..vocab) with no mask, so relative distances reach the
clamp at `relative_attention_max_distance` = 128 (bucket 15 / 31); its output is
`output.last_hidden_state_long`.

## Notes for the native implementation

- Parameter names are those of the Hub checkpoints (transformers 4.x writes its module names
  verbatim). transformers 5.x uses other names in memory (e.g. DINOv2 `attention.q_proj`) and
  maps them on load and save; these files load there unchanged (checked with 5.27.1 when they
  were made: identical outputs). Real SigLIP checkpoints are whole `SiglipModel`s: the vision
  tower is the `vision_model.*` subset shown below, next to `text_model.*`, `logit_scale`,
  `logit_bias`. Real T5 checkpoints are `T5ForConditionalGeneration`: the encoder is `shared.weight`
  plus `encoder.*`; the token table may also (or instead) be stored as `encoder.embed_tokens.weight`.
- LayerNorm eps: 1e-6 in DINOv2 and SigLIP (not PyTorch's 1e-5); T5's RMSNorm eps 1e-6 with
  `x * rsqrt(mean(x^2) + eps) * weight`: no mean subtraction, no bias.
- Activations: DINOv2 `gelu` (exact, erf); SigLIP `gelu_pytorch_tanh` (tanh approximation);
  T5 gated-gelu uses `gelu_new` (tanh approximation) on `wi_0`, times `wi_1`; T5 relu: `relu(wi)`.
- Attention scaling: DINOv2 and SigLIP divide scores by sqrt(head_dim); T5 does NOT scale.
- DINOv2 block: `x += ls1 * attn(norm1(x)); x += ls2 * mlp(norm2(x))`, then final `layernorm`.
  SigLIP block: pre-norm, no layer scale, then `post_layernorm`; no CLS token.
- T5: only block 0 has `relative_attention_bias` [num_buckets, num_heads]; the bias it gives is
  reused by every later block. relative position = key index - query index; bidirectional
  buckets: half (16) for each sign, positive distances get +16, |d| < 8 exact, else
  `8 + floor(log(|d| / 8) / log(128 / 8) * 8)` clamped to 15 (so |d| >= 128 all share one
  bucket, and bucket 16 never occurs). The padding mask is `(1 - mask) * finfo(f32).min` added
  to the scores together with the bias; the token embedding is not scaled by sqrt(d_model).

## model.safetensors parameter names

dinov2:

{fmt_params(dino['dir'])}

siglip:

{fmt_params(out / 'siglip')}

t5:

{fmt_params(out / 't5')}

t5_relu:

{fmt_params(out / 't5_relu')}
"""
    (out / "README.md").write_text(text)


# ----------------------------------------------------------------------------- main


def main() -> None:
    repo = Path(__file__).resolve().parent.parent
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=repo / "engine/tests/data/encoders")
    args = ap.parse_args()

    have = {"transformers": transformers.__version__, "torch": torch.__version__.split("+")[0],
            "tokenizers": tokenizers.__version__}
    for k, want in PINNED.items():
        if have[k] != want:
            print(f"warning: {k} {have[k]} is not the pinned {want}; outputs may differ", file=sys.stderr)

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    transformers.logging.set_verbosity_error()

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    dino = make_dinov2(out)
    make_siglip(out)
    tok = make_tokenizer()
    t5 = make_t5(out, "t5", "gated-gelu", tok)
    make_t5(out, "t5_relu", "relu", tok)
    write_readme(out, dino, t5)
    for p in sorted(out.rglob("*")):
        if p.is_file():
            print(f"{p.stat().st_size:>8}  {p.relative_to(out)}")


if __name__ == "__main__":
    main()
