"""Trains one CBL regression network (angle or distance) the paper's way and exports it to ONNX.

    python training/train.py --data DATASET --target angle --backbone small-16 \
        --out samples/models/angle_v1.onnx [--train-limit 8000] [--max-epochs 12]

The paper's training (section 5): MAE loss; SGD with momentum 0.9 and learning rate 0.001; L2
regularisation (weight decay); the learning rate divided by 5 when the training loss has not
improved for 5 epochs; training stops when the learning rate reaches a floor (the paper: 1e-15;
here --lr-floor, and a --max-epochs cap so a run fits on 2 CPU cores; --lr-drops adds fixed
epochs at which the rate is divided by 5 too). Seeds are fixed. A few training corridors
(--val-corridors) are held out for validation: the epoch with the best validation MAE is
exported. The test corridors are evaluated after every epoch for the report only.

Export: ONNX opset 17, input "image" [N, 3, 180, 320], output named after the target [N, 1],
with metadata_props the pilot reads (target, input size, channel order, mean, std,
model_version) and a description of the training data (its labels.csv sha256). ONNX Runtime's
output is checked against PyTorch's on test images; the largest difference is printed and
stored in the JSON report written beside the model.
"""

import argparse
import json
import math
import random
import time
from pathlib import Path

import numpy as np
import onnx
import torch

from data import HEIGHT, MEAN_BGR, STD_BGR, WIDTH, CorridorSet, labels_sha256
from nets import TARGET_MEAN, CblNet, parameter_count

OPSET = 17


def evaluate(model, dataset, batch_size=64):
    model.eval()
    preds = []
    with torch.no_grad():
        for x, _ in dataset.batches(batch_size, shuffle=False):
            preds.append(model(x).squeeze(1))
    model.train()
    pred = torch.cat(preds)
    err = pred - dataset.labels
    return pred, {
        "mae": err.abs().mean().item(),
        "mse": (err**2).mean().item(),
        "mre": (err.abs() / dataset.labels.abs().clamp_min(1e-6)).mean().item(),
    }


def onnx_vs_torch(path, model, dataset, batches: int = 4) -> float:
    """The largest |ONNX Runtime - PyTorch| over the first `batches` batches of 32 of `dataset`."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    model.eval()
    worst = 0.0
    with torch.no_grad():
        for i, (x, _) in enumerate(dataset.batches(32, shuffle=False)):
            ours = model(x).numpy()
            theirs = session.run(None, {"image": x.numpy()})[0]
            worst = max(worst, float(np.abs(ours - theirs).max()))
            if i + 1 == batches:
                break
    return worst


def pilot_metadata(target: str, version: str, backbone: str) -> dict:
    """The metadata_props the pilot reads (docs/CONVENTIONS.md)."""
    return {
        "target": target,
        "input_width": str(WIDTH),
        "input_height": str(HEIGHT),
        "channel_order": "BGR",
        "mean": ",".join(map(str, MEAN_BGR)),
        "std": ",".join(map(str, STD_BGR)),
        "model_version": version,
        "backbone": backbone,
    }


def save_onnx(model, out, target: str, meta: dict, test_set) -> float:
    """Exports `model` to `out` (opset 17, dynamic batch) with `meta` as metadata_props, through a
    .part file; returns ONNX Runtime's largest difference from PyTorch on test images."""
    model.eval()
    dummy = test_set.batches(4, shuffle=False).__next__()[0]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".onnx.part")
    torch.onnx.export(
        model,
        (dummy,),
        str(tmp),
        input_names=["image"],
        output_names=[target],
        dynamic_axes={"image": {0: "N"}, target: {0: "N"}},
        opset_version=OPSET,
        dynamo=False,
    )
    proto = onnx.load(str(tmp))
    del proto.metadata_props[:]
    for k, v in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(proto)
    onnx.save(proto, str(tmp))
    tmp.replace(out)
    return onnx_vs_torch(out, model, test_set)


def export(model, args, report, test_set):
    meta = pilot_metadata(args.target, args.version, args.backbone) | {
        "training_set": f"{args.data} ({report['train_images']} images of corridors "
        f"{report['train_corridors'][0]}..{report['train_corridors'][-1]}, labels sha256 {report['train_labels_sha256']})",
        "training": f"MAE, SGD momentum 0.9 lr {args.lr} weight decay {args.weight_decay}, "
        f"{report['epochs']} epochs (epoch {report['chosen_epoch']} kept: best on validation corridors "
        f"{report['validation_corridors']}), seed {args.seed}{', mirror + brightness augmentation' if args.augment else ''}",
        "test_mae": f"{report['best_test']['mae']:.6f}",
    }
    return save_onnx(model, args.out, args.target, meta, test_set)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, help="a dataset written by `cbl sim dataset`")
    ap.add_argument("--target", required=True, choices=["angle", "distance"])
    ap.add_argument("--backbone", default="small-16", help="small-16, small-32 or densenet161")
    ap.add_argument("--out", required=True, help="ONNX file to write")
    ap.add_argument("--version", default="", help="model_version metadata (default: file stem)")
    ap.add_argument("--train-limit", type=int, default=None, help="use at most this many training images")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--weight-decay", type=float, default=1e-4, help="L2 regularisation")
    ap.add_argument("--max-epochs", type=int, default=30)
    ap.add_argument("--lr-floor", type=float, default=1e-6)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--augment", action="store_true", help="mirror left-right (labels mirrored exactly) and jitter brightness")
    ap.add_argument("--val-corridors", type=int, default=6, help="training corridors held out to choose the epoch")
    ap.add_argument("--lr-drops", default="", help="comma-separated epochs after which the learning rate is divided by 5")
    args = ap.parse_args()
    args.version = args.version or Path(args.out).stem

    torch.manual_seed(args.seed)
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.set_num_threads(args.threads)

    t0 = time.time()
    from data import read_rows

    train_corridors = sorted({int(r["corridor"]) for r in read_rows(args.data, args.target, "train")})
    val_corridors = set(random.Random(args.seed).sample(train_corridors, args.val_corridors))
    fit_corridors = set(train_corridors) - val_corridors
    train = CorridorSet(args.data, args.target, "train", args.train_limit, args.seed, fit_corridors)
    val = CorridorSet(args.data, args.target, "train", None, args.seed, val_corridors)
    test = CorridorSet(args.data, args.target, "test")
    print(
        f"{len(train)} training images, {len(val)} validation images (corridors {sorted(val_corridors)}), "
        f"{len(test)} test images, loaded in {time.time() - t0:.0f} s",
        flush=True,
    )

    model = CblNet(args.backbone, TARGET_MEAN[args.target])
    opt = torch.optim.SGD(model.parameters(), lr=args.lr, momentum=0.9, weight_decay=args.weight_decay)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, mode="min", factor=0.2, patience=5)
    drops = {int(e) for e in args.lr_drops.split(",") if e.strip()}
    gen = torch.Generator().manual_seed(args.seed)
    loss_fn = torch.nn.L1Loss()
    best, best_state, history = None, None, []
    for epoch in range(1, args.max_epochs + 1):
        start, total, n = time.time(), 0.0, 0
        for x, y in train.batches(args.batch, shuffle=True, generator=gen, augment=args.augment):
            loss = loss_fn(model(x).squeeze(1), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(y)
            n += len(y)
        train_mae = total / n
        sched.step(train_mae)
        if epoch in drops:
            for group in opt.param_groups:
                group["lr"] *= 0.2
        _, val_metrics = evaluate(model, val)
        _, test_metrics = evaluate(model, test)
        lr = opt.param_groups[0]["lr"]
        history.append(
            {"epoch": epoch, "train_mae": train_mae, "val": val_metrics, "test": test_metrics, "lr": lr, "seconds": time.time() - start}
        )
        unit = "°" if args.target == "angle" else ""
        scale = 180 / math.pi if args.target == "angle" else 1
        print(
            f"epoch {epoch:3d}  train MAE {train_mae * scale:.4f}{unit}  val MAE {val_metrics['mae'] * scale:.4f}{unit}  "
            f"test MAE {test_metrics['mae'] * scale:.4f}{unit}  "
            f"lr {lr:.2e}  {time.time() - start:.0f} s",
            flush=True,
        )
        if best is None or val_metrics["mae"] < best["val"]["mae"]:
            best = {"epoch": epoch, "val": val_metrics, "test": test_metrics}
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        if lr < args.lr_floor:
            break
    model.load_state_dict(best_state)
    report = {
        "target": args.target,
        "backbone": args.backbone,
        "parameters": parameter_count(model),
        "train_images": len(train),
        "train_corridors": train.corridors,
        "test_images": len(test),
        "test_corridors": test.corridors,
        "train_labels_sha256": labels_sha256(args.data, args.target, "train"),
        "validation_corridors": sorted(val_corridors),
        "validation_images": len(val),
        "epochs": len(history),
        "chosen_epoch": best["epoch"],
        "best_test": best["test"],
        "best_val": best["val"],
        "history": history,
        "seconds": time.time() - t0,
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    report["onnxruntime_vs_pytorch_max_abs_diff"] = export(model, args, report, test)
    Path(args.out).with_suffix(".json").write_text(json.dumps(report, indent=2))
    print(f"wrote {args.out}: epoch {best['epoch']} (best validation MAE {best['val']['mae']:.6f}), "
          f"test MAE {best['test']['mae']:.6f}, ORT vs PyTorch max |diff| "
          f"{report['onnxruntime_vs_pytorch_max_abs_diff']:.2e}, {report['seconds'] / 60:.1f} min")


if __name__ == "__main__":
    main()
