"""The tiny world model in PyTorch eager, for `p2pt bench world-model` to be compared with.

The same architecture as engine/src/model/world.rs (tiny config: width 128, 3 pre-norm blocks,
4 heads, MLP ratio 4, 4 fusion tokens, horizon 16 -> 15 pose + 15 visual queries with the
block-causal mask, pose history 2 with the per-step motion gain), the same input shapes as the tiny encoders give (17 image tokens of width
64, the instruction's 29 byte tokens of width 64, the 16-number pose), the same batch and
optimizer (AdamW). It times the model alone at batch 1 (no grad) and one training step at
batch 64, p50/p99 over the same number of runs, and prints JSON.

Run by hand, not in CI (it needs PyPI torch, which the project does not install):

    python3 -m venv /tmp/venv-bench && /tmp/venv-bench/bin/pip install torch numpy
    /tmp/venv-bench/bin/python scripts/bench_world_model_torch.py --threads 2
    p2pt bench world-model            # the same figures from the Rust side
"""

import argparse
import json
import time

import torch
from torch import nn
import torch.nn.functional as F


class Block(nn.Module):
    def __init__(self, d, heads, ratio):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d)
        self.fc1 = nn.Linear(d, int(d * ratio))
        self.fc2 = nn.Linear(int(d * ratio), d)

    def forward(self, x, mask):
        b, s, d = x.shape
        h = self.qkv(self.norm1(x)).view(b, s, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        a = F.scaled_dot_product_attention(h[0], h[1], h[2], attn_mask=mask)
        x = x + self.out(a.transpose(1, 2).reshape(b, s, d))
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x)), approximate="tanh"))


class WorldModel(nn.Module):
    def __init__(self, d=128, layers=3, heads=4, ratio=4.0, fusion=4, horizon=16, img_w=64, txt_w=64, history=2):
        super().__init__()
        self.d, self.steps, self.fusion_n, self.history = d, horizon - 1, fusion, history
        self.image_proj = nn.Linear(img_w, d)
        self.text_proj = nn.Linear(txt_w, d)
        self.pose_proj = nn.Sequential(nn.Linear(16 * history, d), nn.GELU(approximate="tanh"), nn.Linear(d, d))
        self.velocity_gain = nn.Parameter(torch.zeros(self.steps, 16)) if history >= 2 else None
        self.modality = nn.Parameter(torch.randn(3, d) * 0.02)
        self.fusion = nn.Parameter(torch.randn(fusion, d) * 0.02)
        self.pose_q = nn.Parameter(torch.randn(1, d) * 0.02)
        self.vis_q = nn.Parameter(torch.randn(1, d) * 0.02)
        self.step = nn.Parameter(torch.randn(self.steps, d) * 0.02)
        self.blocks = nn.ModuleList(Block(d, heads, ratio) for _ in range(layers))
        self.norm = nn.LayerNorm(d)
        self.pose_head = nn.Sequential(nn.Linear(d, d), nn.GELU(approximate="tanh"), nn.Linear(d, 16))
        self.frame_head = nn.Sequential(nn.Linear(d, d), nn.GELU(approximate="tanh"), nn.Linear(d, img_w))

    def mask(self, text_mask, n_image):
        b, l = text_mask.shape
        context = n_image + l + 1 + self.fusion_n
        total = context + 2 * self.steps
        step_of = torch.full((total,), -1)
        k = torch.arange(self.steps)
        step_of[context + 2 * k] = k
        step_of[context + 2 * k + 1] = k
        si, sj = step_of[:, None], step_of[None, :]
        base = torch.where(si < 0, sj < 0, sj <= si)
        keys = torch.ones(b, total, dtype=torch.bool)
        keys[:, n_image:n_image + l] = text_mask.bool()
        return base[None, None] & keys[:, None, None, :]

    def forward(self, image, text, text_mask, pose):
        b = pose.shape[0]
        x = torch.cat([
            self.image_proj(image) + self.modality[0],
            self.text_proj(text) + self.modality[1],
            (self.pose_proj(pose) + self.modality[2])[:, None],
            self.fusion[None].expand(b, -1, -1),
            torch.stack([self.pose_q + self.step, self.vis_q + self.step], 1).reshape(1, -1, self.d).expand(b, -1, -1),
        ], 1)
        mask = self.mask(text_mask, image.shape[1])
        for blk in self.blocks:
            x = blk(x, mask)
        x = self.norm(x)
        q = x[:, -2 * self.steps:].reshape(b, self.steps, 2, self.d)
        poses = pose[:, None, :16] + self.pose_head(q[:, :, 0])
        if self.velocity_gain is not None:
            k = torch.arange(1, self.steps + 1, dtype=torch.float32)
            poses = poses + (k[:, None] * self.velocity_gain * 10.0)[None] * pose[:, None, 16:32]
        return poses, self.frame_head(q[:, :, 1])


def percentiles(samples):
    s = sorted(samples)
    at = lambda q: s[round((len(s) - 1) * q)]
    return {"p50_ms": at(0.5), "p99_ms": at(0.99), "mean_ms": sum(s) / len(s)}


def timed(f, n):
    for _ in range(3):
        f()
    out = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        out.append((time.perf_counter() - t) * 1e3)
    return percentiles(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=200)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    m = WorldModel()
    h = m.history
    one = (torch.randn(1, 17, 64), torch.randn(1, 29, 64), torch.ones(1, 29, dtype=torch.long), torch.randn(1, 16 * h))
    m.eval()

    def infer():
        with torch.no_grad():
            m(*one)

    latency = timed(infer, args.iterations)
    m.train()
    b = args.batch
    batch = (torch.randn(b, 17, 64), torch.randn(b, 29, 64), torch.ones(b, 29, dtype=torch.long), torch.randn(b, 16 * h))
    poses, frames = torch.randn(b, 15, 16), torch.randn(b, 15, 64)
    opt = torch.optim.AdamW(m.parameters(), lr=1e-4)

    def step():
        p, f = m(*batch)
        loss = F.mse_loss(p, poses) + 0.01 * F.mse_loss(f, frames)
        opt.zero_grad()
        loss.backward()
        opt.step()

    train = timed(step, args.iterations)
    print(json.dumps({
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "parameters": sum(p.numel() for p in m.parameters()),
        "world_model": latency,
        "train_step": train,
        "train_batch": b,
        "train_samples_per_s": b / (train["p50_ms"] / 1e3),
    }, indent=1))


if __name__ == "__main__":
    main()
