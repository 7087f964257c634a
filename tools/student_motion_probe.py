#!/usr/bin/env python3
"""Scratch probe (research, not part of the build): can the student's architecture see
the robot's speed, and what would help it?

A PyTorch replica of the tiny student (per-frame ResNet with global average pooling,
CLS + frames + goal transformer, MLP head; the widths of `ModelConfig::tiny`) trained on
a `humain demo --quick` dataset to plan the 12 waypoints, with per-sample photometric
jitter as in `humain/app/src/train/augment.rs`. It prints test and OOD ADE beside constant
velocity's, overall and on the samples where the robot is slow (< 0.3 m/s at t0).

    python3 tools/student_motion_probe.py --data humain-demo/data --input rgb
    python3 tools/student_motion_probe.py --data humain-demo/data --input rgb+diff
    python3 tools/student_motion_probe.py --data humain-demo/data --input rgb+diff \
        --train humain-demo/data/train,other-camera/train --per-dir 480
    python3 tools/student_motion_probe.py --data humain-demo/data --aux-odometry 1
    python3 tools/student_motion_probe.py --data humain-demo/data --odometry

`--input rgb+diff` feeds each frame's difference from the previous one as three more
channels (a deviation from the spec's 3-channel stem, tried here only). `--train` takes
several training directories (e.g. one generated with another camera through
`humain gen --config`), `--per-dir` the samples taken from each. Needs torch, numpy and
pillow.

`--aux-odometry W` adds W times a visual-odometry loss in training: an MLP on each frame's
output token recovers that frame's pose (the robot history, x and y in 4 m units). The
planner is unchanged at test time. `--odometry` gives the student the robot history as T
more tokens after the goal (the `StudentConfig::odometry` of the Rust student).
"""
import argparse, json, struct, time

import numpy as np
import torch
import torch.nn as nn
from PIL import Image

DT = {"F32": np.float32, "F64": np.float64, "U8": np.uint8, "U16": np.uint16,
      "U32": np.uint32, "I32": np.int32, "I64": np.int64}


def read_safetensors(path):
    raw = open(path, "rb").read()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8:8 + n])
    out = {}
    for name, v in header.items():
        if name == "__metadata__":
            continue
        s, e = v["data_offsets"]
        out[name] = np.frombuffer(raw[8 + n + s:8 + n + e], dtype=DT[v["dtype"]]).reshape(v["shape"])
    return out


def in_frame(pose0, p):
    """Points p (..., >= 2) of the world in the robot frame of pose0 = (x, y, yaw)."""
    c, s = np.cos(pose0[2]), np.sin(pose0[2])
    d = p[..., :2] - pose0[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def load(root):
    """Frames [B, T, 3, H, W] (ImageNet-normalised), future [B, 12, 2], goal [B, 2], the
    constant-velocity plan [B, 12, 2], the speed at t0 [B] and the robot history [B, T, 4]
    (x, y, cos yaw, sin yaw in the t0 frame)."""
    rows = json.load(open(f"{root}/index.json"))["samples"]
    frames, fut, goal, cv, speed, hist, episodes = [], [], [], [], [], [], {}
    for ep, t0, g in rows:
        if ep not in episodes:
            episodes[ep] = read_safetensors(f"{root}/episodes/e{ep:06d}.safetensors")
        e = episodes[ep]
        pose = e["robot_pose"].astype(np.float64)
        frames.append(np.stack([np.asarray(Image.open(f"{root}/images/e{ep:06d}/f{t:04d}.png"))
                                for t in range(t0 - 5, t0 + 1)]))
        fut.append(in_frame(pose[t0], pose[t0 + 1:t0 + 13]))
        goal.append(in_frame(pose[t0], pose[g]))
        step = -in_frame(pose[t0], pose[t0 - 1])
        cv.append(np.array([step * k for k in range(1, 13)]))
        speed.append(e["robot_speed"][t0])
        yaw = pose[t0 - 5:t0 + 1, 2] - pose[t0, 2]
        hist.append(np.concatenate([in_frame(pose[t0], pose[t0 - 5:t0 + 1]),
                                    np.cos(yaw)[:, None], np.sin(yaw)[:, None]], -1))
    x = torch.tensor(np.stack(frames)).float().div(255).permute(0, 1, 4, 2, 3)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 1, 3, 1, 1)
    return ((x - mean) / std, torch.tensor(np.array(fut)).float(),
            torch.tensor(np.array(goal)).float(), np.array(cv), np.array(speed),
            torch.tensor(np.array(hist)).float())


def in_units(hist):
    """The robot history with x, y in the student's 4 m position units."""
    return torch.cat([hist[..., :2] / 4, hist[..., 2:]], -1)


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.b1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(cout)
        self.short = None if (cin == cout and stride == 1) else nn.Sequential(
            nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = self.b2(self.c2(torch.relu(self.b1(self.c1(x)))))
        return torch.relu(y + (x if self.short is None else self.short(x)))


class Student(nn.Module):
    def __init__(self, cin, odometry=False, aux=False, widths=(8, 16, 24, 32), stem=8, d=32, t=6):
        super().__init__()
        layers = [nn.Conv2d(cin, stem, 3, 2, 1, bias=False), nn.BatchNorm2d(stem), nn.ReLU()]
        prev = stem
        for w, s in zip(widths, (1, 2, 2, 2)):
            layers.append(BasicBlock(prev, w, s))
            prev = w
        layers += [nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(prev, d)]
        self.cnn = nn.Sequential(*layers)
        self.goal = nn.Sequential(nn.Linear(2, d), nn.GELU(), nn.Linear(d, d))
        self.cls = nn.Parameter(torch.zeros(1, 1, d))
        self.pos = nn.Parameter(torch.randn(1, (2 * t if odometry else t) + 2, d) * 0.02)
        self.robot = nn.Sequential(nn.Linear(4, d), nn.GELU(), nn.Linear(d, d)) if odometry else None
        self.block = nn.TransformerEncoderLayer(d, 2, 4 * d, 0.0, batch_first=True,
                                                norm_first=True, activation="gelu")
        self.head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 64), nn.GELU(), nn.Linear(64, 24))
        self.odo = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 64), nn.GELU(), nn.Linear(64, 4)) if aux else None

    def forward(self, x, goal, hist):
        """The plan [B, 12, 2] and, with the auxiliary head, each frame's pose [B, T, 4]."""
        b, t = x.shape[:2]
        f = self.cnn(x.flatten(0, 1)).view(b, t, -1)
        z = [self.cls.expand(b, -1, -1), f, self.goal(goal / 10).unsqueeze(1)]
        if self.robot is not None:
            z.append(self.robot(in_units(hist)))
        o = self.block(torch.cat(z, 1) + self.pos)
        return self.head(o[:, 0]).view(b, 12, 2), None if self.odo is None else self.odo(o[:, 1:t + 1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="a demo's data directory (train, test, ood)")
    ap.add_argument("--input", choices=["rgb", "rgb+diff"], default="rgb")
    ap.add_argument("--train", help="comma-separated training directories (default DATA/train)")
    ap.add_argument("--per-dir", type=int, default=10**9)
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--aux-odometry", type=float, default=0.0, metavar="W")
    ap.add_argument("--odometry", action="store_true")
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    parts = [load(p) for p in (a.train or f"{a.data}/train").split(",")]
    train = tuple(torch.cat([p[i][:a.per_dir] for p in parts]) if torch.is_tensor(parts[0][i])
                  else np.concatenate([p[i][:a.per_dir] for p in parts]) for i in range(6))
    test, ood = load(f"{a.data}/test"), load(f"{a.data}/ood")

    def inputs(x):
        if a.input == "rgb":
            return x
        diff = torch.cat([torch.zeros_like(x[:, :1]), x[:, 1:] - x[:, :-1]], 1)
        return torch.cat([x, diff], 2)

    net = Student(3 if a.input == "rgb" else 6, a.odometry, a.aux_odometry > 0)
    steps = a.epochs * ((len(train[1]) + 31) // 32)
    opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=0.01)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, 1e-3, total_steps=steps, pct_start=0.1)

    def ade(p, y):
        return np.linalg.norm(p - y, axis=-1).mean(-1)

    def report(split):
        net.eval()
        with torch.no_grad():
            p = net(inputs(split[0]), split[2], split[5])[0].numpy()
        net.train()
        y = split[1].numpy()
        ours, cv, slow = ade(p, y), ade(split[3], y), split[4] < 0.3
        return (f"ADE {ours.mean():.3f} (CV {cv.mean():.3f}); slow {ours[slow].mean():.3f} "
                f"(CV {cv[slow].mean():.3f}, {slow.sum()} samples)")

    t0 = time.time()
    for epoch in range(a.epochs):
        for i in torch.randperm(len(train[1])).split(32):
            x = train[0][i]
            # Photometric jitter: one gain and offset per sample and channel, all frames alike.
            x = x * (0.75 + 0.5 * torch.rand(len(i), 1, 3, 1, 1)) + (-0.4 + 0.8 * torch.rand(len(i), 1, 3, 1, 1))
            p, poses = net(inputs(x), train[2][i], train[5][i])
            loss = ((p - train[1][i]) ** 2).mean()
            if poses is not None:
                loss = loss + a.aux_odometry * ((poses - in_units(train[5][i])) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            sched.step()
        if epoch % 5 == 4 or epoch == a.epochs - 1:
            print(f"{a.input} epoch {epoch + 1}: test {report(test)} | ood {report(ood)} "
                  f"[{time.time() - t0:.0f} s]", flush=True)


if __name__ == "__main__":
    main()
