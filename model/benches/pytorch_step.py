#!/usr/bin/env python3
"""The scenefilter seed network in PyTorch, layer for layer the architecture of
`model/net/src/` (same sizes, same op order), for a side-by-side CPU timing against
`bench_step`. Run by hand, not by CI:

    pip install torch
    python3 model/benches/pytorch_step.py            # streaming step, 256x512, batch 1
    python3 model/benches/pytorch_step.py --train    # training step on a 6-frame clip
    python3 model/benches/pytorch_step.py --train --per-frame   # the same, stepping frame by frame
    python3 model/benches/pytorch_step.py --device cuda [--train]   # on the GPU

`--train` runs the clip as `forward_sequence` does (encoder and heads batched over the clip,
BatchNorm statistics of the clip); `--train --per-frame` steps the streaming `step` frame by
frame in training mode (state carried, BatchNorm statistics per frame), sums the frames'
losses and runs one backward: the same work, and on a 2-core CPU the faster form of the two.

Eager mode, `torch.set_num_threads(2)` by default. On `--device cuda` each timed step ends
with `torch.cuda.synchronize()` and reads its outputs back to the host, as bench_step does.
Last line: one JSON object with the same keys as bench_step ("ms_per_frame"/"fps" or
"ms_per_train_step", "params", "peak_rss_mb", "backend"), plus "device".
"""
import argparse
import json
import resource
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class Up(nn.Module):
    def __init__(self, mode, c):
        super().__init__()
        self.t = nn.ConvTranspose2d(c, c, 2, stride=2) if mode == "transposed" else None

    def forward(self, x):
        if self.t is not None:
            return self.t(x)
        return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)


class SceneFilter(nn.Module):
    def __init__(self, classes=22, mode="bilinear"):
        super().__init__()
        self.enc = nn.ModuleList([nn.Conv2d(3, 32, 3, padding=1), nn.Conv2d(32, 64, 3, padding=1)])
        self.gates = nn.Conv2d(128, 256, 3, padding=1)  # ConvLSTM: concat(x, h) -> i, f, g, o
        self.seg_up = nn.ModuleList([Up(mode, 64), Up(mode, 32)])
        self.seg_conv = nn.ModuleList([nn.Conv2d(64, 32, 3, padding=1), nn.Conv2d(32, 32, 3, padding=1)])
        self.seg_bn = nn.ModuleList([nn.BatchNorm2d(32), nn.BatchNorm2d(32)])
        self.seg_cls = nn.Conv2d(32, classes, 1)
        self.dep_up = nn.ModuleList([Up(mode, 64), Up(mode, 32)])
        self.dep_conv = nn.ModuleList([nn.Conv2d(64, 32, 3, padding=1), nn.Conv2d(32, 32, 3, padding=1)])
        self.dep_head = nn.Conv2d(32, 1, 3, padding=1)
        self.motion = nn.Conv2d(66, 64, 3, padding=1)
        self.cam = nn.ModuleList([nn.Conv2d(64, 64, 3, padding=1), nn.Conv2d(64, 128, 3, padding=1),
                                  nn.Conv2d(128, 128, 3, padding=1)])
        self.lstm = nn.LSTM(2048, 256, batch_first=True)
        self.ego = nn.Linear(256, 256)
        self.dec1 = nn.Linear(256, 128)
        self.dec2 = nn.Linear(128, 6)

    def encode(self, x):
        for c in self.enc:
            x = F.max_pool2d(F.relu(c(x)), 2)
        return x

    def cell(self, x, state):
        if state is None:
            z = torch.zeros_like(x)
            state = (z, z)
        h, c = state
        i, f, g, o = self.gates(torch.cat([x, h], 1)).chunk(4, 1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, (h, c)

    def heads(self, g, flow):
        s = g
        for up, conv, bn in zip(self.seg_up, self.seg_conv, self.seg_bn):
            s = F.relu(bn(conv(up(s))))
        seg = self.seg_cls(s)
        d = g
        for up, conv in zip(self.dep_up, self.dep_conv):
            d = F.relu(conv(up(d)))
        depth = torch.exp(self.dep_head(d).clamp(-6.907755, 6.907755))
        h, w = g.shape[-2:]
        H, W = flow.shape[-2:]
        fl = F.interpolate(flow, size=(h, w), mode="bilinear", align_corners=False)
        fl = fl * torch.tensor([w / W, h / H], device=flow.device).view(1, 2, 1, 1)
        m = F.relu(self.motion(torch.cat([g, fl], 1)))
        for k, c in enumerate(self.cam):
            m = F.relu(c(m))
            if k < 2:
                m = F.max_pool2d(m, 2)
        cam = F.adaptive_avg_pool2d(m, 4).flatten(1)
        return seg, depth, cam

    def step(self, state, frame, flow):
        conv_state, lstm_state, seen = state
        g, conv_state = self.cell(self.encode(frame), conv_state)
        seg, depth, cam = self.heads(g, flow)
        out, lstm_state = self.lstm(cam.unsqueeze(1), lstm_state)
        pose = self.dec2(F.relu(self.dec1(self.ego(out[:, 0]))))
        if seen == 0:
            pose = torch.zeros_like(pose)
        return (seg, depth, pose), (conv_state, lstm_state, seen + 1)

    def forward_sequence(self, frames, flows):
        b, t, _, H, W = frames.shape
        f = self.encode(frames.reshape(b * t, 3, H, W))
        c, h, w = f.shape[1:]
        f = f.reshape(b, t, c, h, w)
        state, hs = None, []
        for i in range(t):
            hi, state = self.cell(f[:, i], state)
            hs.append(hi)
        g = torch.stack(hs, 1).reshape(b * t, c, h, w)
        seg, depth, cam = self.heads(g, flows.reshape(b * t, 2, H, W))
        out, _ = self.lstm(cam.reshape(b, t, -1))
        pose = self.dec2(F.relu(self.dec1(self.ego(out))))
        mask = torch.ones(1, t, 1, device=frames.device)
        mask[:, 0] = 0
        return seg.reshape(b, t, -1, H, W), depth.reshape(b, t, 1, H, W), pose * mask


def losses(seg, depth, pose, seg_t, depth_t, pose_t, with_pose):
    """Cross-entropy, log-depth L1 and (where `with_pose`) pose MSE, as `LossConfig::new()`."""
    loss = F.cross_entropy(seg, seg_t)
    loss = loss + (depth_t.clamp(min=1e-3).log() - depth.clamp(min=1e-3).log()).abs().mean()
    if with_pose:
        d = (pose - pose_t) ** 2
        loss = loss + d[..., :3].mean() + d[..., 3:].mean()
    return loss


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--train", action="store_true")
    p.add_argument("--per-frame", action="store_true", help="with --train: step frame by frame")
    p.add_argument("--height", type=int, default=256)
    p.add_argument("--width", type=int, default=512)
    p.add_argument("--clip", type=int, default=6)
    p.add_argument("--iters", type=int, default=None)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--transposed", action="store_true")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    if a.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit(f"--device {a.device}: torch {torch.__version__} sees no CUDA device")
    dev = torch.device(a.device)

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    H, W = a.height, a.width
    model = SceneFilter(mode="transposed" if a.transposed else "bilinear").to(dev)
    params = sum(p.numel() for p in model.parameters())
    if a.per_frame and not a.train:
        raise SystemExit("--per-frame is a form of --train")
    form = ("train per frame" if a.per_frame else "train") if a.train else "step"
    print(f"pytorch {torch.__version__} | {H}x{W} | {form} | threads {a.threads} | {dev}")
    if not a.train:
        model.eval()
        iters = a.iters or 30
        frame = torch.rand(1, 3, H, W, device=dev)
        flow = torch.rand(1, 2, H, W, device=dev) * 4 - 2
        state = (None, None, 0)
        times = []
        with torch.no_grad():
            for i in range(a.warmup + iters):
                t0 = time.perf_counter()
                (seg, depth, pose), state = model.step(state, frame, flow)
                plain = (seg.argmax(1).to(torch.uint8).cpu().numpy().copy(), depth.cpu().numpy().copy(),
                         pose.cpu().numpy().copy())
                sync()
                ms = (time.perf_counter() - t0) * 1e3
                if i >= a.warmup:
                    times.append(ms)
        ms = statistics.median(times)
        print(f"step: median {ms:.1f} ms, min {min(times):.1f} ms over {iters}")
        result = {"ms_per_frame": ms, "fps": 1000 / ms, "params": params}
    else:
        model.train()
        iters = a.iters or 5
        t = a.clip
        frames = torch.rand(1, t, 3, H, W, device=dev)
        flows = torch.rand(1, t, 2, H, W, device=dev) * 4 - 2
        seg_t = torch.randint(0, 22, (1, t, H, W), device=dev)
        depth_t = torch.rand(1, t, 1, H, W, device=dev) * 99 + 1
        pose_t = torch.rand(1, t, 6, device=dev) * 0.2 - 0.1
        opt = torch.optim.Adam(model.parameters(), lr=3e-4)
        times = []
        for i in range(min(a.warmup, 1) + iters):
            t0 = time.perf_counter()
            if a.per_frame:
                state, loss = (None, None, 0), 0.0
                for k in range(t):
                    (seg, depth, pose), state = model.step(state, frames[:, k], flows[:, k])
                    loss = loss + losses(seg, depth, pose, seg_t[:, k], depth_t[:, k], pose_t[:, k], k > 0)
            else:
                seg, depth, pose = model.forward_sequence(frames, flows)
                seg, depth = seg.reshape(t, 22, H, W), depth.reshape(t, 1, H, W)
                loss = losses(seg, depth, pose[0, 1:], seg_t.reshape(t, H, W), depth_t.reshape(t, 1, H, W),
                              pose_t[0, 1:], True)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sync()
            ms = (time.perf_counter() - t0) * 1e3
            print(f"train step {i}: {ms:.0f} ms (loss {loss.item():.3f})")
            if i >= min(a.warmup, 1):
                times.append(ms)
        result = {"ms_per_train_step": statistics.median(times), "clip_frames": t, "params": params,
                  "per_frame": a.per_frame}
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    result.update({"backend": f"pytorch-{torch.__version__}", "device": str(dev), "height": H, "width": W,
                   "iters": iters})
    print(json.dumps(result))


if __name__ == "__main__":
    main()
