#!/usr/bin/env python3
"""PyTorch implementation of the layout loss and schedule (paper Sec. 3.1 / 4.1), for the ratio
against zeroscene-gpu's wgpu kernel (`bench_gpu`) on the same card, in the same call (issue 18).

Same problem sizes as `shared/gpu/src/layout_bench.rs` (5 instances of boxes and spheres, 2,048
model and 4,096 target points each, a 640x480 camera with f = 600), same loss and schedule as
`zeroscene_core::layout` with `LayoutConfig::paper()`:
- p_cam = T + S R (p_obj - c_obj), R = exp([w]x) R0 (R0: one base rotation per epoch), S = S0 exp(rho);
- squared Euclidean Chamfer, each direction averaged, the two summed, in 3D (l1 = 1) and, from
  iteration 1,200, in 2D (l2 = 0.05; NDC-like units, the shorter image side spans [-1, 1]);
- Adam, lr 0.01 on T, w and rho; 20 epochs x 2,000 iterations; every instance x epoch in one
  batch; the epoch with the lowest final loss kept.
Nearest neighbours are exact (brute force, `torch.cdist`), as in the wgpu kernel.

Usage: python3 scripts/layout_torch.py [--epochs 20] [--iterations 2000] [--repeat 2]
Prints one JSON line with the best wall time (CUDA-synchronised) of the whole schedule.
"""
import argparse
import json
import math
import time

import torch


def box_points(n, half, g):
    """Area-weighted samples on a box surface."""
    hx, hy, hz = half
    areas = torch.tensor([hy * hz, hy * hz, hx * hz, hx * hz, hx * hy, hx * hy])
    face = torch.multinomial(areas, n, replacement=True, generator=g)
    uv = torch.rand(n, 2, generator=g) * 2 - 1
    p = torch.zeros(n, 3)
    axis = face // 2
    sign = (face % 2).float() * 2 - 1
    for a in range(3):
        others = [b for b in range(3) if b != a]
        m = axis == a
        p[m, a] = sign[m] * half[a]
        p[m, others[0]] = uv[m, 0] * half[others[0]]
        p[m, others[1]] = uv[m, 1] * half[others[1]]
    return p


def sphere_points(n, r, g):
    v = torch.randn(n, 3, generator=g)
    return r * v / v.norm(dim=1, keepdim=True)


def euler_yxz(y, x, z):
    def rot(axis, a):
        c, s = math.cos(a), math.sin(a)
        m = torch.eye(3)
        i, j = [(1, 2), (0, 2), (0, 1)][axis]
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        if axis == 1:
            m[0, 2], m[2, 0] = s, -s
        return m
    return rot(1, y) @ rot(0, x) @ rot(2, z)


def scene(instances, model_points, target_points):
    g = torch.Generator().manual_seed(7)
    shapes = [("box", (0.12, 0.06, 0.04)), ("sphere", 0.08), ("box", (0.05, 0.15, 0.05)), ("box", (0.2, 0.02, 0.1)), ("sphere", 0.05)]
    models, targets = [], []
    for k in range(instances):
        kind, size = shapes[k % len(shapes)]
        sample = (lambda n: box_points(n, size, g)) if kind == "box" else (lambda n: sphere_points(n, size, g))
        r = euler_yxz(0.3 * k, 0.2, -0.1 * k)
        t = torch.tensor([-0.3 + 0.15 * k, 0.05 * (k - 2.0), 1.0 + 0.1 * k])
        s = 1.0 + 0.1 * k
        models.append(sample(model_points))
        targets.append(t + s * sample(target_points) @ r.T)
    return torch.stack(models), torch.stack(targets)


def super_fibonacci(n):
    """n rotations spread over SO(3) (super-Fibonacci spiral, Alexa 2022), as rotation matrices."""
    phi = math.sqrt(2.0)
    psi = 1.533751168755204288118041
    out = []
    for i in range(n):
        s = i + 0.5
        r = math.sqrt(s / n)
        R = math.sqrt(1.0 - s / n)
        a, b = s * 2 * math.pi / phi, s * 2 * math.pi / psi
        q = (r * math.sin(a), r * math.cos(a), R * math.sin(b), R * math.cos(b))
        x, y, z, w = q
        out.append(torch.tensor([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]))
    return torch.stack(out)


def so3_exp(w):
    theta = w.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    k = w / theta
    K = torch.zeros(w.shape[0], 3, 3, device=w.device, dtype=w.dtype)
    K[:, 0, 1], K[:, 0, 2] = -k[:, 2], k[:, 1]
    K[:, 1, 0], K[:, 1, 2] = k[:, 2], -k[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -k[:, 1], k[:, 0]
    th = theta[:, :, None]
    eye = torch.eye(3, device=w.device, dtype=w.dtype).expand_as(K)
    return eye + torch.sin(th) * K + (1 - torch.cos(th)) * (K @ K)


def chamfer(a, b):
    d = torch.cdist(a, b).square()
    return d.min(dim=2).values.mean(dim=1) + d.min(dim=1).values.mean(dim=1)


def run(models, targets, epochs, iterations, start_2d, device):
    fx = fy = 600.0
    cx, cy, w_img, h_img = 320.0, 240.0, 640, 480
    half = 0.5 * min(w_img, h_img)
    proj = torch.tensor([fx / half, fy / half, (cx - w_img / 2) / half, (cy - h_img / 2) / half], device=device)
    n_inst = models.shape[0]
    c = models.mean(dim=1, keepdim=True)
    x = (models - c).repeat_interleave(epochs, dim=0).to(device)  # (B, M, 3)
    tgt = targets.repeat_interleave(epochs, dim=0).to(device)  # (B, N, 3)

    def project(p):
        return torch.stack([proj[0] * p[..., 0] / p[..., 2] + proj[2], proj[1] * p[..., 1] / p[..., 2] + proj[3]], dim=-1)

    tgt2 = project(tgt)
    diag = lambda p: (p.max(dim=1).values - p.min(dim=1).values).norm(dim=-1)
    s0 = (diag(tgt) / diag(x)).to(device)
    r0 = super_fibonacci(epochs).repeat(n_inst, 1, 1).to(device)
    t = tgt.mean(dim=1).clone().requires_grad_(True)
    w = torch.zeros(t.shape, device=device, requires_grad=True)
    rho = torch.zeros(t.shape[0], device=device, requires_grad=True)
    opt = torch.optim.Adam([t, w, rho], lr=0.01)
    for it in range(iterations):
        opt.zero_grad(set_to_none=True)
        r = so3_exp(w) @ r0
        p = t[:, None, :] + (s0 * rho.exp())[:, None, None] * (x @ r.transpose(1, 2))
        loss = chamfer(p, tgt)
        if it >= start_2d:
            loss = loss + 0.05 * chamfer(project(p), tgt2)
        loss.sum().backward()
        opt.step()
    best = loss.detach().view(n_inst, epochs).min(dim=1)
    return best.values.cpu(), best.indices.cpu()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--instances", type=int, default=5)
    ap.add_argument("--model-points", type=int, default=2048)
    ap.add_argument("--target-points", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    device = "cuda" if torch.cuda.is_available() else "cpu"
    start_2d = 1200 if (a.epochs, a.iterations) == (20, 2000) else int(0.6 * a.iterations)
    models, targets = scene(a.instances, a.model_points, a.target_points)
    times = []
    for _ in range(max(1, a.repeat)):
        if device == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        losses, _ = run(models, targets, a.epochs, a.iterations, start_2d, device)
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    print(json.dumps({
        "torch": torch.__version__, "device": torch.cuda.get_device_name() if device == "cuda" else "cpu",
        "instances": a.instances, "epochs": a.epochs, "iterations": a.iterations, "model_points": a.model_points,
        "target_points": a.target_points, "seconds_best": min(times), "seconds_all": times,
        "sum_of_best_losses": float(losses.sum()),
    }))


if __name__ == "__main__":
    main()
