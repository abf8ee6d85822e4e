"""Train ``boxnet`` on rendered scenes (synthetic) and write its weights.

The training scenes are ``scenes.WIDE`` seeds ``TRAIN_SEEDS`` rendered at 320 × 180: disjoint
from the bench's tuning seeds (0..N-1, N < 1000) and from its held-out seeds (100000+), which
no training or tuning ever sees. Augmented by mirror images and colour, gain and contrast
jitter (other cameras, other woods).

    .venv/bin/python -m worker.pipeline.calibration.boxnet_train [--scenes 700] [--epochs 10]

The shipped ``boxnet.pt`` is these defaults' result (1400 frames, about 12 minutes on two busy
CPU cores; final training loss 0.09).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import time
from pathlib import Path

import cv2
import numpy as np

from worker.pipeline.calibration.boxnet import WEIGHTS, build_net, to_input
from worker.pipeline.calibration.scenes import WIDE, render_scene

log = logging.getLogger(__name__)

TRAIN_SEED_BASE = 1000
HELD_OUT_BASE = 100_000


def render_set(n_scenes: int, frames: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3, 72, 128) float32 inputs and (N, 72, 128) float32 {0, 1} box masks."""
    params = dataclasses.replace(WIDE, size=(256, 144))
    xs, ys = [], []
    for seed in range(TRAIN_SEED_BASE, TRAIN_SEED_BASE + n_scenes):
        assert seed < HELD_OUT_BASE  # never the held-out scenes
        scene = render_scene(seed, params, n_frames=frames)
        for rgb in scene.frames:
            x, (sh, sw) = to_input(rgb)
            mask = cv2.resize((scene.mask > 0).astype(np.uint8), (sw, sh),
                              interpolation=cv2.INTER_AREA)  # fmt: skip
            y = np.zeros(x.shape[1:], np.float32)
            y[:sh, :sw] = mask
            xs.append(x)
            ys.append(y)
    return np.array(xs), np.array(ys)


def train(
    x: np.ndarray, y: np.ndarray, epochs: int, out: Path | None = None, seed: int = 0
) -> dict[str, object]:
    """Train the net on (N, 3, H, W) inputs and (N, H, W) masks; returns its state dict
    (float16), also written to ``out`` after every epoch when given."""
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = build_net()
    opt = torch.optim.AdamW(net.parameters(), lr=3e-3, weight_decay=1e-4)
    steps = epochs * (len(x) // 32)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=max(steps, 1))
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)[:, None]
    net.train()
    for epoch in range(epochs):
        order = torch.from_numpy(rng.permutation(len(x)))
        total = 0.0
        for k in range(len(x) // 32):
            idx = order[k * 32 : (k + 1) * 32]
            xb, yb = xt[idx].clone(), yt[idx]
            # Other cameras and woods: per-image channel gains, contrast and offset.
            gain = torch.from_numpy(rng.uniform(0.75, 1.25, (len(idx), 3, 1, 1)).astype(np.float32))
            shift = torch.from_numpy(rng.uniform(-0.1, 0.1, (len(idx), 1, 1, 1)).astype(np.float32))
            xb = ((xb + 0.5) * gain + shift).clamp(0, 1) - 0.5
            if rng.random() < 0.5:
                xb, yb = xb.flip(-1), yb.flip(-1)
            logits = net(xb)
            prob = torch.sigmoid(logits)
            dice = 1 - (2 * (prob * yb).sum() + 1) / (prob.sum() + yb.sum() + 1)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, yb) + dice
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach())
        log.info("epoch %d loss %.4f", epoch, total / max(len(x) // 32, 1))
        if out is not None:
            torch.save({k: v.half() for k, v in net.state_dict().items()}, out)
    net.eval()
    return {k: v.half() for k, v in net.state_dict().items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=700)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--out", type=Path, default=WEIGHTS)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO)
    t0 = time.perf_counter()
    x, y = render_set(args.scenes)
    log.info("rendered %d frames in %.0f s", len(x), time.perf_counter() - t0)
    train(x, y, args.epochs, args.out)
    log.info("wrote %s (%.0f s in all)", args.out, time.perf_counter() - t0)


if __name__ == "__main__":
    main()
