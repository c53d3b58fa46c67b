#!/usr/bin/env python3
"""PyTorch reference of one PD attention layer (360BEV's BEVFormerLayer around SpatialCrossAttention /
MSDeformableAttention3D, plus HumanoidPano's SGC offsets) and of the SDA kernel's grid_sample formulation.

Usage:
  python3 scripts/torch_reference.py fixtures [OUT_DIR]   # writes tests/fixtures/sda_parity/layer.safetensors
  python3 scripts/torch_reference.py bench [--queries N]  # times the grid_sample SDA kernel (median of runs)

The fixture is written once and committed; the Rust test (tests/model.rs) loads it, CI needs no torch.
Shapes and key names follow 360BEV's state dict (`encoder.layers.0.attentions.0.deformable_attention.*`).
"""
import json
import math
import os
import struct
import sys
import time

import torch
import torch.nn.functional as F

E, HEADS, POINTS, FF = 16, 4, 2, 32
FH, FW = 4, 8  # feature map rows, columns
ROWS, COLS = 4, 4  # BEV grid
PREFIX = "encoder.layers.0."


def make_weights(gen):
    def rnd(*shape, scale=0.3):
        return (torch.randn(*shape, generator=gen) * scale).float()

    w = {}
    da = PREFIX + "attentions.0.deformable_attention."
    w[da + "sampling_offsets.weight"] = rnd(HEADS * POINTS * 2, E)
    # Offsets of a few feature pixels, some across the seam.
    w[da + "sampling_offsets.bias"] = rnd(HEADS * POINTS * 2, scale=2.0)
    w[da + "attention_weights.weight"] = rnd(HEADS * POINTS, E)
    w[da + "attention_weights.bias"] = rnd(HEADS * POINTS)
    w[da + "value_proj.weight"] = rnd(E, E)
    w[da + "value_proj.bias"] = rnd(E)
    at = PREFIX + "attentions.0."
    w[at + "output_proj.weight"] = rnd(E, E)
    w[at + "output_proj.bias"] = rnd(E)
    w[at + "sgc.f_pos.weight"] = rnd(E, 2)
    w[at + "sgc.f_pos.bias"] = rnd(E)
    w[at + "sgc.f_ds.weight"] = rnd(2, E, scale=0.05)
    w[at + "sgc.f_ds.bias"] = rnd(2, scale=0.1)
    for n in ("norms.0.", "norms.1."):
        w[PREFIX + n + "weight"] = 1.0 + rnd(E, scale=0.1)
        w[PREFIX + n + "bias"] = rnd(E, scale=0.1)
    w[PREFIX + "ffns.0.layers.0.0.weight"] = rnd(FF, E)
    w[PREFIX + "ffns.0.layers.0.0.bias"] = rnd(FF)
    w[PREFIX + "ffns.0.layers.1.weight"] = rnd(E, FF)
    w[PREFIX + "ffns.0.layers.1.bias"] = rnd(E)
    return w


def sda_grid_sample(value, loc_u, loc_v, weights, fh, fw, wrap):
    """value [HW, heads, Dh] (row-major cells), loc_* [Nq, heads, points] feature pixels,
    weights [Nq, heads, points] -> [Nq, heads * Dh]. mmcv's multi_scale_deformable_attn_pytorch with one
    level; `wrap` pads one column circularly and clamps rows (padding_mode='border')."""
    hw, heads, dh = value.shape
    nq = loc_u.shape[0]
    v = value.permute(1, 2, 0).reshape(heads, dh, fh, fw)
    if wrap:
        v = torch.cat([v[..., -1:], v, v[..., :1]], dim=-1)
        u = torch.remainder(loc_u, fw) + 1.0
        gx = u / (fw + 2) * 2 - 1
        mode = "border"
    else:
        gx = loc_u / fw * 2 - 1
        mode = "zeros"
    gy = loc_v / fh * 2 - 1
    grid = torch.stack([gx, gy], -1).permute(1, 0, 2, 3)  # [heads, Nq, points, 2]
    s = F.grid_sample(v, grid, mode="bilinear", padding_mode=mode, align_corners=False)  # [heads, Dh, Nq, P]
    out = (s * weights.permute(1, 0, 2)[:, None]).sum(-1)  # [heads, Dh, Nq]
    return out.permute(2, 0, 1).reshape(nq, heads * dh)


def layer_forward(w, query, feature, cells, spherical, wrap):
    lin = lambda x, k: F.linear(x, w[k + ".weight"], w[k + ".bias"])
    at = PREFIX + "attentions.0."
    da = at + "deformable_attention."
    q = query[cells]
    ds = lin(q + lin(spherical, at + "sgc.f_pos"), at + "sgc.f_ds")
    moved = spherical + ds
    u = torch.remainder(FW * (0.5 - moved[:, 0] / (2 * math.pi)), FW)
    vv = FH * moved[:, 1] / math.pi
    value = lin(feature, da + "value_proj").view(FH * FW, HEADS, E // HEADS)
    nq = q.shape[0]
    off = lin(q, da + "sampling_offsets").view(nq, HEADS, 1, POINTS, 2)[:, :, 0]
    loc_u = u[:, None, None] + off[..., 1]
    loc_v = vv[:, None, None] + off[..., 0]
    aw = lin(q, da + "attention_weights").view(nq, HEADS, POINTS).softmax(-1)
    sampled = sda_grid_sample(value, loc_u, loc_v, aw, FH, FW, wrap)
    slots = torch.zeros_like(query)
    slots[cells] = sampled
    attn = lin(slots, at + "output_proj") + query
    x = F.layer_norm(attn, (E,), w[PREFIX + "norms.0.weight"], w[PREFIX + "norms.0.bias"], 1e-5)
    h = F.relu(lin(x, PREFIX + "ffns.0.layers.0.0"))
    x = x + lin(h, PREFIX + "ffns.0.layers.1")
    x = F.layer_norm(x, (E,), w[PREFIX + "norms.1.weight"], w[PREFIX + "norms.1.bias"], 1e-5)
    return {
        "spherical_offsets": ds,
        "reference": torch.stack([u, vv], -1),
        "locations": torch.stack([loc_u, loc_v], -1),
        "weights": aw,
        "sampled": sampled,
        "attn": attn,
        "layer": x,
    }


def write_safetensors(path, tensors, metadata):
    header, blobs, offset = {"__metadata__": metadata}, [], 0
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        dtype = {torch.float32: "F32", torch.int64: "I64", torch.uint8: "U8", torch.int32: "I32"}[t.dtype]
        data = t.numpy().tobytes()
        header[name] = {"dtype": dtype, "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)


def fixtures(out_dir):
    gen = torch.Generator().manual_seed(20250601)
    w = make_weights(gen)
    query = torch.randn(ROWS * COLS, E, generator=gen)
    feature = torch.randn(FH * FW, E, generator=gen)  # [HW, E], row-major cells
    cells = torch.tensor([0, 1, 3, 5, 6, 9, 10, 12, 14, 15], dtype=torch.int64)
    phi = torch.rand(len(cells), generator=gen) * 2 * math.pi - math.pi
    # Include azimuths next to the seam (phi = +-pi is the 0 / W column boundary).
    phi[0], phi[1] = math.pi - 0.05, -math.pi + 0.05
    theta = torch.rand(len(cells), generator=gen) * 2.2 + 0.5
    spherical = torch.stack([phi, theta], -1)
    tensors = dict(w)
    tensors["input.query"] = query
    tensors["input.feature"] = feature
    tensors["input.cells"] = cells.to(torch.int64)
    tensors["input.spherical"] = spherical
    for mode, wrap in (("wrap", True), ("zeros", False)):
        with torch.no_grad():
            out = layer_forward(w, query, feature, cells, spherical, wrap)
        for k, v in out.items():
            tensors[f"output.{mode}.{k}"] = v.float()
    meta = {
        "embed_dims": str(E), "num_heads": str(HEADS), "num_points": str(POINTS), "feedforward_channels": str(FF),
        "feature_height": str(FH), "feature_width": str(FW), "rows": str(ROWS), "cols": str(COLS),
        "torch": torch.__version__, "generator": "scripts/torch_reference.py fixtures",
    }
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "layer.safetensors")
    write_safetensors(path, tensors, meta)
    print(f"wrote {path} ({os.path.getsize(path)} bytes)")


def bench(queries):
    """The paper's grid: 250 000 queries x 4 heads x 2 points on a 128 x 256 feature map of 128 channels."""
    torch.set_num_threads(int(os.environ.get("BENCH_THREADS", os.cpu_count() or 1)))
    gen = torch.Generator().manual_seed(1)
    fh, fw, heads, dh, points = 128, 256, 4, 32, 2
    value = torch.randn(fh * fw, heads, dh, generator=gen)
    loc_u = torch.rand(queries, heads, points, generator=gen) * fw
    loc_v = torch.rand(queries, heads, points, generator=gen) * fh
    weights = torch.rand(queries, heads, points, generator=gen)
    times = {}
    for mode, wrap in (("zeros", False), ("wrap", True)):
        runs = []
        with torch.no_grad():
            sda_grid_sample(value, loc_u, loc_v, weights, fh, fw, wrap)
            for _ in range(7):
                t0 = time.perf_counter()
                sda_grid_sample(value, loc_u, loc_v, weights, fh, fw, wrap)
                runs.append(time.perf_counter() - t0)
        runs.sort()
        times[mode] = runs[len(runs) // 2]
        print(f"torch grid_sample SDA ({mode}): {queries} queries x {heads} heads x {points} points, "
              f"median {times[mode] * 1e3:.1f} ms over {len(runs)} runs, {torch.get_num_threads()} threads")
    return times


if __name__ == "__main__":
    cmd = sys.argv[1] if len(sys.argv) > 1 else "fixtures"
    if cmd == "fixtures":
        fixtures(sys.argv[2] if len(sys.argv) > 2 else "tests/fixtures/sda_parity")
    elif cmd == "bench":
        n = 250_000
        if "--queries" in sys.argv:
            n = int(sys.argv[sys.argv.index("--queries") + 1])
        bench(n)
    else:
        sys.exit(__doc__)
