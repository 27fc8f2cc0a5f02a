#!/usr/bin/env python3
"""Train navi-seg, the perception service's default model, on the CPU.

navi-seg is a small encoder-decoder that labels every pixel of a 112x112 RGB image
with one of the simulator's 30 classes (void, floor, wall, ceiling, door, and 25
object categories) and classifies the room type from pooled encoder features.

Data: `navi-sim export-dataset --split train` (train scenes only; the export refuses
any other split). A few train scenes are held out for the figures printed here; the
real test is `navi eval perception` on val_unseen scenes, run from Rust on the
exported ONNX file.

The network is written as plain JAX functions so that the ONNX graph can be written
node by node with the `onnx` package; the export is checked against the JAX forward
pass with onnxruntime before anything is written to the output folder.

    python3 training/navi-seg/train.py --data /tmp/seg-train --out assets/navi-seg
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

SIZE = 112
ROOM_TYPES = [
    "bedroom", "kitchen", "bathroom", "living_room", "dining_room", "hallway",
    "office", "library", "storage", "laundry", "entrance_hall", "stairs_landing",
]

# (name, in, out, stride) of the 3x3 convolutions, all padded by 1 on every side.
ENC = [
    ("stem", 3, 24, 1),
    ("e1", 24, 32, 2),   # 56
    ("e2a", 32, 48, 2),  # 28
    ("e2b", 48, 48, 1),
    ("e3a", 48, 80, 2),  # 14
    ("e3b", 80, 80, 1),
    ("e4a", 80, 128, 2),  # 7
    ("e4b", 128, 128, 1),
]
DEC = [
    ("d3", 128 + 80, 80),  # 14
    ("d2", 80 + 48, 48),  # 28
    ("d1", 48 + 32, 24),  # 56
]


def load_dataset(root: Path, limit: int | None):
    from PIL import Image

    classes = json.loads((root / "classes.json").read_text())
    names = {c["label"]: c["name"] for c in classes}
    n_classes = max(names) + 1
    rows = [json.loads(line) for line in (root / "index.jsonl").read_text().splitlines() if line]
    if limit:
        rows = rows[:limit]
    xs = np.zeros((len(rows), SIZE, SIZE, 3), np.uint8)
    ys = np.zeros((len(rows), SIZE, SIZE), np.uint8)
    rooms = np.full((len(rows),), -1, np.int32)
    scenes = []
    plain = np.zeros((len(rows),), bool)
    for i, r in enumerate(rows):
        rgb = Image.open(root / r["rgb"]).convert("RGB")
        lab = np.asarray(Image.open(root / r["labels"]))
        if rgb.size != (SIZE, SIZE):
            rgb = rgb.resize((SIZE, SIZE), Image.BOX)
            step = lab.shape[0] // SIZE
            # Nearest label at the centre of each box.
            lab = lab[step // 2 :: step, step // 2 :: step][:SIZE, :SIZE]
        xs[i] = np.asarray(rgb)
        ys[i] = lab
        if r.get("room") in ROOM_TYPES:
            rooms[i] = ROOM_TYPES.index(r["room"])
        scenes.append(r["scene_id"])
        plain[i] = bool(r.get("plain_surfaces", False))
    return xs, ys, rooms, scenes, plain, [names.get(i, f"label_{i}") for i in range(n_classes)]


def init_params(rng: np.random.Generator, n_classes: int):
    p = {}

    def conv(name, cin, cout, k=3):
        std = np.sqrt(2.0 / (cin * k * k))
        p[name + ".w"] = (rng.standard_normal((k, k, cin, cout)) * std).astype(np.float32)
        p[name + ".b"] = np.zeros((cout,), np.float32)

    for name, cin, cout, _ in ENC:
        conv(name, cin, cout)
    for name, cin, cout in DEC:
        conv(name, cin, cout)
    conv("head", 24 + 24, n_classes, k=1)
    p["room.w"] = (rng.standard_normal((128, len(ROOM_TYPES))) * np.sqrt(1.0 / 128)).astype(np.float32)
    p["room.b"] = np.zeros((len(ROOM_TYPES),), np.float32)
    return p


def forward(p, x):
    """x: [B,112,112,3] float in 0..1. Returns (seg logits [B,112,112,C], room logits [B,12]).

    The 1x1 head is written as a matrix product and the upsampling as a broadcast: the
    same function as a 1x1 convolution and `repeat`, but XLA's CPU weight gradient of a
    1x1 convolution at 112x112 took 0.7 s a step on its own (measured, batch 16), the
    product's 0.04 s.
    """
    import jax
    import jax.numpy as jnp

    def conv(name, h, stride=1, pad=1):
        y = jax.lax.conv_general_dilated(
            h, p[name + ".w"], (stride, stride), ((pad, pad), (pad, pad)),
            dimension_numbers=("NHWC", "HWIO", "NHWC"),
        )
        return y + p[name + ".b"]

    def up(h):
        b, hh, ww, c = h.shape
        return jnp.broadcast_to(h[:, :, None, :, None, :], (b, hh, 2, ww, 2, c)).reshape(b, 2 * hh, 2 * ww, c)

    relu = jax.nn.relu
    feats = {}
    h = x
    for name, _, _, stride in ENC:
        h = relu(conv(name, h, stride))
        feats[name] = h
    room = jnp.mean(h, axis=(1, 2)) @ p["room.w"] + p["room.b"]
    h = relu(conv("d3", jnp.concatenate([up(h), feats["e3b"]], axis=-1)))
    h = relu(conv("d2", jnp.concatenate([up(h), feats["e2b"]], axis=-1)))
    h = relu(conv("d1", jnp.concatenate([up(h), feats["e1"]], axis=-1)))
    hc = jnp.concatenate([up(h), feats["stem"]], axis=-1)
    w = p["head.w"]
    seg = (hc.reshape(-1, w.shape[2]) @ w.reshape(w.shape[2], w.shape[3])).reshape(hc.shape[:3] + (w.shape[3],))
    return seg + p["head.b"], room


def export_onnx(p, n_classes: int, path: Path, meta: dict):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, inits = [], []

    def const(name, arr):
        inits.append(numpy_helper.from_array(np.ascontiguousarray(arr), name))
        return name

    def conv(name, inp, stride=1, pad=1):
        w = np.transpose(p[name + ".w"], (3, 2, 0, 1))  # HWIO -> OIHW
        out = name + ".out"
        nodes.append(helper.make_node(
            "Conv", [inp, const(name + ".w", w), const(name + ".b", p[name + ".b"])], [out],
            strides=[stride, stride], pads=[pad, pad, pad, pad], kernel_shape=list(w.shape[2:]),
        ))
        return out

    def relu(inp):
        out = inp + ".relu"
        nodes.append(helper.make_node("Relu", [inp], [out]))
        return out

    scales = const("up.scales", np.array([1.0, 1.0, 2.0, 2.0], np.float32))

    def up(inp):
        out = inp + ".up"
        nodes.append(helper.make_node(
            "Resize", [inp, "", scales], [out], mode="nearest",
            coordinate_transformation_mode="asymmetric", nearest_mode="floor",
        ))
        return out

    def cat(a, b, name):
        nodes.append(helper.make_node("Concat", [a, b], [name], axis=1))
        return name

    feats = {}
    h = "image"
    for name, _, _, stride in ENC:
        h = relu(conv(name, h, stride))
        feats[name] = h
    nodes.append(helper.make_node("GlobalAveragePool", [h], ["pool"]))
    nodes.append(helper.make_node("Flatten", ["pool"], ["pool.flat"], axis=1))
    nodes.append(helper.make_node(
        "Gemm", ["pool.flat", const("room.w", p["room.w"]), const("room.b", p["room.b"])],
        ["room_logits"],
    ))
    h = relu(conv("d3", cat(up(h), feats["e3b"], "cat3")))
    h = relu(conv("d2", cat(up(h), feats["e2b"], "cat2")))
    h = relu(conv("d1", cat(up(h), feats["e1"], "cat1")))
    last = conv("head", cat(up(h), feats["stem"], "cat0"), pad=0)
    nodes.append(helper.make_node("Identity", [last], ["seg_logits"]))

    graph = helper.make_graph(
        nodes, "navi-seg",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["batch", 3, SIZE, SIZE])],
        [
            helper.make_tensor_value_info("seg_logits", TensorProto.FLOAT, ["batch", n_classes, SIZE, SIZE]),
            helper.make_tensor_value_info("room_logits", TensorProto.FLOAT, ["batch", len(ROOM_TYPES)]),
        ],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="navi-seg-train")
    model.ir_version = 8
    for k, v in meta.items():
        model.metadata_props.append(onnx.StringStringEntryProto(key=k, value=v))
    onnx.checker.check_model(model)
    path.write_bytes(model.SerializeToString())


def params_from_onnx(path: Path, like: dict) -> dict:
    """The parameters of an exported navi-seg (the inverse of export_onnx's layout)."""
    import onnx
    from onnx import numpy_helper

    found = {t.name: numpy_helper.to_array(t) for t in onnx.load(str(path)).graph.initializer}
    out = {}
    for k, v in like.items():
        if k not in found:
            raise SystemExit(f"{path}: no initializer {k}: not the same architecture")
        a = found[k]
        if k.endswith(".w") and a.ndim == 4:
            a = np.transpose(a, (2, 3, 1, 0))  # OIHW -> HWIO
        if a.shape != v.shape:
            raise SystemExit(f"{path}: {k} has shape {a.shape}, expected {v.shape}")
        out[k] = a.astype(np.float32)
    return out


def confusion(pred: np.ndarray, gt: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(gt.astype(np.int64).ravel() * n + pred.astype(np.int64).ravel(), minlength=n * n).reshape(n, n)


def iou_table(conf: np.ndarray, names: list[str]):
    tp = np.diag(conf).astype(np.float64)
    denom = conf.sum(0) + conf.sum(1) - tp
    out = {}
    for i, name in enumerate(names):
        if conf[i].sum() > 0:
            out[name] = float(tp[i] / denom[i])
    return out


def mean_iou(per_class: dict) -> float:
    vals = [v for k, v in per_class.items() if k not in ("void", "ceiling")]
    return float(np.mean(vals)) if vals else 0.0


def augment_batch(xs, ys, rooms, idx, rng: np.random.Generator, strength: str, crop: int = SIZE):
    """One augmented batch: uint8 views -> float [B,112,112,3] in 0..1, labels, rooms.

    `basic` is the original recipe (flip, gain/bias, noise). `strong` adds what another
    renderer changes: per-channel colour gain, hue rotation, saturation, contrast and
    gamma, a small scale/crop jitter (labels resampled nearest), blur, JPEG round trip.
    """
    from PIL import Image, ImageFilter
    import io

    n = len(idx)
    x = xs[idx].astype(np.float32) / 255.0
    y = ys[idx].copy()
    flip = rng.random(n) < 0.5
    x[flip] = x[flip, :, ::-1]
    y[flip] = y[flip, :, ::-1]
    if strength == "strong":
        for i in range(n):
            if rng.random() < 0.5:  # zoom in: crop 80..100 % of the side, resize back
                side = int(round(SIZE * rng.uniform(0.8, 1.0)))
                oy, ox = rng.integers(0, SIZE - side + 1, 2)
                im = Image.fromarray((x[i, oy:oy + side, ox:ox + side] * 255).astype(np.uint8))
                x[i] = np.asarray(im.resize((SIZE, SIZE), Image.BILINEAR), np.float32) / 255.0
                src = (np.arange(SIZE) * side / SIZE + side / (2 * SIZE)).astype(np.int64)
                y[i] = y[i, oy:oy + side, ox:ox + side][src[:, None], src[None, :]]
        # Hue rotation about the grey axis, saturation, per-channel gain.
        ang = rng.uniform(-0.6, 0.6, n)
        sat = rng.uniform(0.6, 1.4, n)
        gain = rng.uniform(0.8, 1.2, (n, 3))
        g = np.full((3, 3), 1.0 / 3.0)
        for i in range(n):
            c, sn = np.cos(ang[i]), np.sin(ang[i])
            k = np.array([[0, -1, 1], [1, 0, -1], [-1, 1, 0]]) / np.sqrt(3.0)
            rot = np.eye(3) * c + k * sn + g * (1 - c)  # Rodrigues about (1,1,1)
            m = (g + sat[i] * (rot - g)) * gain[i][None, :]
            x[i] = x[i] @ m.T.astype(np.float32)
        mean = x.mean(axis=(1, 2, 3), keepdims=True)
        contrast = rng.uniform(0.7, 1.3, (n, 1, 1, 1)).astype(np.float32)
        x = (x - mean) * contrast + mean
        x = np.clip(x, 0.0, 1.0) ** rng.uniform(0.7, 1.4, (n, 1, 1, 1)).astype(np.float32)
    bias = rng.uniform(-0.08 if strength == "strong" else -0.06, 0.08 if strength == "strong" else 0.06,
                       (n, 1, 1, 1)).astype(np.float32)
    if strength != "strong":
        x = x * rng.uniform(0.8, 1.2, (n, 1, 1, 1)).astype(np.float32)
    noise = rng.uniform(0.0, (12.0 if strength == "strong" else 8.0) / 255.0, (n, 1, 1, 1)).astype(np.float32)
    x = np.clip(x + bias + rng.standard_normal(x.shape).astype(np.float32) * noise, 0.0, 1.0)
    if strength == "strong":
        for i in range(n):
            blur = rng.random() < 0.3
            jpeg = rng.random() < 0.4
            if not (blur or jpeg):
                continue
            im = Image.fromarray((x[i] * 255 + 0.5).astype(np.uint8))
            if blur:
                im = im.filter(ImageFilter.GaussianBlur(rng.uniform(0.3, 1.2)))
            if jpeg:
                buf = io.BytesIO()
                im.save(buf, "JPEG", quality=int(rng.integers(30, 90)))
                im = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
            x[i] = np.asarray(im, np.float32) / 255.0
    if crop < SIZE:  # a random crop-by-crop window of every view (the network is convolutional)
        oy, ox = rng.integers(0, SIZE - crop + 1, (2, n))
        x = np.stack([x[i, oy[i]:oy[i] + crop, ox[i]:ox[i] + crop] for i in range(n)])
        y = np.stack([y[i, oy[i]:oy[i] + crop, ox[i]:ox[i] + crop] for i in range(n)])
    return np.ascontiguousarray(x), np.ascontiguousarray(y), rooms[idx]


def batch_indices(tr: np.ndarray, batch: int, seed: int, step: int) -> np.ndarray:
    """The images of step `step`: a fixed function of (seed, step), so a resumed run
    draws exactly the batches the uninterrupted run would have drawn."""
    per_epoch = max(len(tr) // batch, 1)
    epoch, k = divmod(step, per_epoch)
    order = np.random.default_rng([seed, epoch, 1]).permutation(tr)
    return order[k * batch:(k + 1) * batch]


def save_checkpoint(path: Path, step: int, params, state, best, sig: dict, log: list):
    import jax

    leaves = jax.tree_util.tree_leaves((params, state))
    arrays = {f"leaf{i:04d}": np.asarray(v) for i, v in enumerate(leaves)}
    if best is not None:
        arrays.update({f"best.{k}": np.asarray(v) for k, v in best["params"].items()})
    meta = {"step": step, "signature": sig, "log": log,
            "best": None if best is None else {k: v for k, v in best.items() if k != "params"}}
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    os.replace(tmp, path)


def load_checkpoint(path: Path, params, state, sig: dict):
    import jax
    import jax.numpy as jnp

    z = np.load(path)
    meta = json.loads(bytes(z["meta"]).decode())
    if meta["signature"] != sig:
        return None
    leaves, treedef = jax.tree_util.tree_flatten((params, state))
    new = [jnp.asarray(z[f"leaf{i:04d}"]).astype(l.dtype) for i, l in enumerate(leaves)]
    params, state = jax.tree_util.tree_unflatten(treedef, new)
    best = meta["best"]
    if best is not None:
        best["params"] = {k[5:]: z[k] for k in z.files if k.startswith("best.")}
    return meta["step"], params, state, best, meta.get("log", [])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True, help="folder written by navi-sim export-dataset")
    ap.add_argument("--out", type=Path, required=True, help="where navi-seg.onnx and model.json go")
    ap.add_argument("--epochs", type=float, default=6.0)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--holdout-scenes", type=int, default=4)
    ap.add_argument("--limit", type=int, default=None, help="read only the first N images (smoke runs)")
    ap.add_argument("--max-minutes", type=float, default=90.0,
                    help="stop this invocation after this much training wall time (a rerun resumes)")
    ap.add_argument("--init-onnx", type=Path, default=None,
                    help="start from the weights of an earlier navi-seg.onnx of the same architecture")
    ap.add_argument("--augment", choices=["basic", "strong"], default="basic",
                    help="basic: flips, gain/bias, noise (v1); strong: + colour, hue, contrast, gamma, "
                         "crop jitter, blur, JPEG")
    ap.add_argument("--train-crop", type=int, default=SIZE,
                    help="train on random crops of this side (a multiple of 16; fewer pixels a step); "
                         "evaluation and export stay at 112")
    ap.add_argument("--work", type=Path, default=None,
                    help="checkpoint folder (default DATA/checkpoints); a rerun with the same arguments resumes")
    ap.add_argument("--ckpt-minutes", type=float, default=5.0, help="checkpoint every this many minutes")
    ap.add_argument("--eval-every", type=int, default=250,
                    help="score the held-out train scenes every N steps; the best scoring weights are exported")
    args = ap.parse_args()
    if args.train_crop % 16 or not 16 <= args.train_crop <= SIZE:
        ap.error(f"--train-crop must be a multiple of 16 in 16..{SIZE}")

    import jax
    import jax.numpy as jnp
    import optax

    t0 = time.time()
    xs, ys, rooms, scenes, plain, names = load_dataset(args.data, args.limit)
    n_classes = len(names)
    uniq = sorted(set(scenes))
    held = set(uniq[-args.holdout_scenes:]) if args.holdout_scenes else set()
    is_val = np.array([s in held for s in scenes])
    tr, va = np.where(~is_val)[0], np.where(is_val)[0]
    # Held-out views rendered with plain surfaces (export-dataset --plain-fraction) are
    # scored apart from the textured ones; the textured figure stays comparable with
    # models trained without any plain view.
    va_plain = va[plain[va]]
    va = va[~plain[va]]
    print(f"loaded {len(xs)} images ({len(tr)} train, {int(plain[tr].sum())} of them plain; {len(va)} + "
          f"{len(va_plain)} plain held out from {len(held)} scenes) in {time.time() - t0:.0f} s; "
          f"{n_classes} classes", flush=True)

    # Class weights: inverse square root of pixel frequency, void ignored, clipped.
    freq = np.bincount(ys[tr].ravel(), minlength=n_classes).astype(np.float64)
    freq /= freq.sum()
    w = np.where(freq > 0, 1.0 / np.sqrt(np.maximum(freq, 1e-6)), 0.0)
    w[0] = 0.0
    w = w / (w[freq > 0].mean())
    w = np.clip(w, 0.0, 10.0).astype(np.float32)
    class_w = jnp.asarray(w)

    rng = np.random.default_rng(args.seed)
    init = init_params(rng, n_classes)
    if args.init_onnx:
        init = params_from_onnx(args.init_onnx, init)
        print(f"starting from the weights of {args.init_onnx}", flush=True)
    params = jax.tree_util.tree_map(jnp.asarray, init)
    steps = int(args.epochs * len(tr) / args.batch)
    sched = optax.warmup_cosine_decay_schedule(0.0, args.lr, min(300, steps // 10 + 1), steps, args.lr * 0.02)
    opt = optax.adamw(sched, weight_decay=1e-4)
    state = opt.init(params)

    # What must match for a checkpoint to be continued (not --max-minutes, not --out).
    sig = {"data": str(args.data.resolve()), "images": len(xs), "epochs": args.epochs, "batch": args.batch,
           "lr": args.lr, "seed": args.seed, "holdout": args.holdout_scenes, "augment": args.augment,
           "crop": args.train_crop,
           "init": None if args.init_onnx is None else hashlib.sha256(args.init_onnx.read_bytes()).hexdigest()}
    work = args.work or args.data / "checkpoints"
    work.mkdir(parents=True, exist_ok=True)
    ckpt = work / "train-state.npz"
    start = 0
    eval_log = []
    best = None  # {"step", "miou", "room_accuracy", "params"}
    if ckpt.exists():
        got = load_checkpoint(ckpt, params, state, sig)
        if got is None:
            moved = ckpt.with_name(f"train-state.{int(time.time())}.npz")
            os.replace(ckpt, moved)
            print(f"{ckpt} was written with other arguments; kept as {moved}, starting afresh", flush=True)
        else:
            start, params, state, best, eval_log = got
            print(f"resuming from {ckpt} at step {start}"
                  + (f" (best so far: step {best['step']}, held-out mIoU {best['miou']:.3f})" if best else ""),
                  flush=True)

    def loss_fn(p, x, y, room):
        seg, rl = forward(p, x)
        logp = jax.nn.log_softmax(seg, axis=-1)
        onehot = jax.nn.one_hot(y, n_classes)
        wpix = class_w[y]
        seg_loss = -(jnp.sum(logp * onehot, axis=-1) * wpix).sum() / jnp.maximum(wpix.sum(), 1.0)
        valid = room >= 0
        rlogp = jax.nn.log_softmax(rl, axis=-1)
        rl_loss = -(jnp.take_along_axis(rlogp, jnp.maximum(room, 0)[:, None], axis=1)[:, 0] * valid).sum() / jnp.maximum(valid.sum(), 1)
        return seg_loss + 0.3 * rl_loss, (seg_loss, rl_loss)

    @jax.jit
    def step(p, s, x, y, room):
        (loss, parts), g = jax.value_and_grad(loss_fn, has_aux=True)(p, x, y, room)
        upd, s = opt.update(g, s, p)
        return optax.apply_updates(p, upd), s, loss, parts

    @jax.jit
    def predict(p, x):
        seg, rl = forward(p, x)
        return jnp.argmax(seg, axis=-1).astype(jnp.uint8), jnp.argmax(rl, axis=-1)

    def evaluate(p, idx):
        conf = np.zeros((n_classes, n_classes), np.int64)
        room_ok = room_n = 0
        for i in range(0, len(idx), 64):
            b = idx[i:i + 64]
            pred, pr = predict(p, jnp.asarray(xs[b].astype(np.float32) / 255.0))
            conf += confusion(np.asarray(pred), ys[b], n_classes)
            valid = rooms[b] >= 0
            room_ok += int((np.asarray(pr)[valid] == rooms[b][valid]).sum())
            room_n += int(valid.sum())
        per = iou_table(conf, names)
        return {
            "miou": mean_iou(per),
            "pixel_accuracy": float(np.diag(conf)[1:].sum() / max(conf[1:].sum(), 1)),
            "room_accuracy": room_ok / max(room_n, 1),
            "per_class": per,
        }

    def score(p):
        """Held-out figures: textured, plain (when exported) and the selection score, the
        mean of the two mIoUs (the textured mIoU alone without plain views)."""
        m = evaluate(p, va)
        mp = evaluate(p, va_plain) if len(va_plain) else None
        m["plain"] = mp
        m["score"] = m["miou"] if mp is None else 0.5 * (m["miou"] + mp["miou"])
        return m

    def line(m):
        plain_part = "" if m["plain"] is None else (
            f"; plain mIoU {m['plain']['miou']:.3f} room acc {m['plain']['room_accuracy']:.3f}; "
            f"score {m['score']:.3f}")
        return f"mIoU {m['miou']:.3f} room acc {m['room_accuracy']:.3f}{plain_part}"

    def log_row(step_no, m):
        row = {"step": step_no, "miou": round(m["miou"], 4), "room_accuracy": round(m["room_accuracy"], 4)}
        if m["plain"] is not None:
            row.update({"plain_miou": round(m["plain"]["miou"], 4), "score": round(m["score"], 4)})
        return row

    if len(va) and args.eval_every and start == 0:
        m0 = score(params)
        eval_log.append(log_row(0, m0))
        print(f"  held-out at step 0 (the initial weights): {line(m0)}", flush=True)

    # Batches are made (and augmented) in a background thread while XLA runs the step;
    # each is a fixed function of (seed, step), so resuming draws the same batches.
    import queue
    import threading

    batches: queue.Queue = queue.Queue(maxsize=3)
    stop_feed = threading.Event()

    def feed():
        for i in range(start, steps):
            if stop_feed.is_set():
                return
            b = batch_indices(tr, args.batch, args.seed, i)
            item = augment_batch(xs, ys, rooms, b, np.random.default_rng([args.seed, i, 2]), args.augment,
                                 args.train_crop)
            while not stop_feed.is_set():
                try:
                    batches.put(item, timeout=1.0)
                    break
                except queue.Full:
                    pass

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()

    print(f"training {steps} steps of {args.batch} ({args.epochs} epochs), from step {start}; "
          f"augment {args.augment}; checkpoints in {work}", flush=True)
    t_train = time.time()
    t_ckpt = time.time()
    done = start
    for it in range(start, steps):
        x, y, r = batches.get()
        params, state, loss, (sl, rl) = step(params, state, jnp.asarray(x), jnp.asarray(y), jnp.asarray(r))
        done = it + 1
        if it % 100 == 0 or it == steps - 1:
            el = time.time() - t_train
            print(f"step {it:5d}/{steps} loss {float(loss):.3f} seg {float(sl):.3f} room {float(rl):.3f} "
                  f"{el / (done - start):.2f} s/step {el / 60:.1f} min", flush=True)
        if len(va) and args.eval_every and (done % args.eval_every == 0 or done == steps):
            m = score(params)
            eval_log.append(log_row(done, m))
            better = best is None or m["score"] > best.get("score", best["miou"])
            print(f"  held-out at step {done}: {line(m)}" + (" (best)" if better else ""), flush=True)
            if better:
                best = {"step": done, "miou": m["miou"], "room_accuracy": m["room_accuracy"], "score": m["score"],
                        "params": {k: np.asarray(v) for k, v in params.items()}}
        stop_now = (time.time() - t_train) / 60 > args.max_minutes
        if stop_now or done == steps or (time.time() - t_ckpt) / 60 > args.ckpt_minutes:
            save_checkpoint(ckpt, done, params, state, best, sig, eval_log)
            t_ckpt = time.time()
        if stop_now:
            print(f"stopping at step {done}: --max-minutes reached (rerun the same command to resume)", flush=True)
            break
    stop_feed.set()
    train_minutes = (time.time() - t_train) / 60

    last_metrics = score(params) if len(va) else None
    if last_metrics:
        print(f"held-out train scenes, last weights (step {done}): {line(last_metrics)} pixel acc "
              f"{last_metrics['pixel_accuracy']:.3f}", flush=True)
    chosen = done
    if best is not None and last_metrics is not None and best.get("score", best["miou"]) > last_metrics["score"]:
        params = jax.tree_util.tree_map(jnp.asarray, best["params"])
        chosen = best["step"]
    held_metrics = score(params) if len(va) else None
    if held_metrics:
        print(f"exporting the weights of step {chosen}: held-out {line(held_metrics)} pixel acc "
              f"{held_metrics['pixel_accuracy']:.3f}", flush=True)
    plain_metrics = None if held_metrics is None else held_metrics.pop("plain")

    args.out.mkdir(parents=True, exist_ok=True)
    onnx_path = args.out / "navi-seg.onnx"
    np_params = {k: np.asarray(v) for k, v in params.items()}
    export_onnx(np_params, n_classes, onnx_path, {"classes": ",".join(names), "room_types": ",".join(ROOM_TYPES)})

    # The exported graph must compute what JAX computed.
    import onnxruntime as ort

    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    probe = xs[va[:4] if len(va) else tr[:4]].astype(np.float32) / 255.0
    seg_j, room_j = forward(params, jnp.asarray(probe))
    seg_o, room_o = sess.run(["seg_logits", "room_logits"], {"image": np.transpose(probe, (0, 3, 1, 2))})
    err = max(float(np.abs(np.transpose(np.asarray(seg_j), (0, 3, 1, 2)) - seg_o).max()),
              float(np.abs(np.asarray(room_j) - room_o).max()))
    print(f"onnx vs jax: max abs difference {err:.2e}", flush=True)
    if err > 1e-3:
        print("the ONNX export disagrees with the trained network", file=sys.stderr)
        return 1

    card = {
        "name": "navi-seg",
        "version": "1",
        "input": {"name": "image", "width": SIZE, "height": SIZE, "layout": "NCHW", "scale": "rgb / 255"},
        "outputs": {"seg": "seg_logits", "room": "room_logits"},
        "classes": names,
        "room_types": ROOM_TYPES,
        "parameters": int(sum(v.size for v in np_params.values())),
        "sha256": hashlib.sha256(onnx_path.read_bytes()).hexdigest(),
        "training": {
            "data": f"navi-sim export-dataset --split train ({len(tr)} images for training, "
                    f"{len(va)} from {len(held)} held-out train scenes)",
            "steps": done,
            "exported_step": chosen,
            "batch": args.batch,
            "epochs": round(done * args.batch / max(len(tr), 1), 2),
            "augment": args.augment,
            "train_crop": args.train_crop,
            "init_onnx_sha256": sig["init"],
            "lr": args.lr,
            "seed": args.seed,
            "minutes_this_run": round(train_minutes, 1),
            "held_out_log": eval_log,
            "machine": f"{platform.machine()}, {os.cpu_count()} cpus, jax {jax.__version__}",
        },
        "metrics": {"held_out_train_scenes": held_metrics, "held_out_plain_surfaces": plain_metrics},
    }
    (args.out / "model.json").write_text(json.dumps(card, indent=2) + "\n")
    print(f"wrote {onnx_path} ({onnx_path.stat().st_size / 1e6:.2f} MB) and model.json", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
