#!/usr/bin/env python3
"""Train, evaluate and export the three iCaps networks of one category.

    python training/train_category.py --data DIR --out models/<category> \
        [--steps-ae N --steps-sdf N --steps-latent N] [--resume] [--threads N]

Order: auto-encoder -> DeepSDF auto-decoder -> LatentNet (its targets are the DeepSDF codes),
then evaluation, ONNX export with onnxruntime checks, int8 encoder, golden pairs, loss curves,
``metrics.json`` and ``manifest.toml`` in ``--out``. Checkpoints go to ``--run-dir`` (default
``training/runs/<category>``, git-ignored); ``--resume`` continues every stage from there and
skips stages already trained to the requested steps. Exits non-zero on any failed check.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import logging
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from icaps_train import ae, deepsdf, export, latentnet, manifest, sdf_weights
from icaps_train.data import CategoryData, load_category
from icaps_train.loop import LOG, TrainingRecord, run_training
from icaps_train.macs import count_macs

TRAINING_DIR = Path(__file__).resolve().parent
Y_SYMMETRIC = {"bottle", "bowl", "can"}
ENCODER_CHUNK = 8
SDF_QUERY_POINTS = 1024

CROP_NORMALISATION = (
    "value = clamp((d - z) / s + 0.5, 0, 1) with d the depth, z the hypothesised object-centre "
    "depth and s the object size (3D box diagonal), all in metres; holes (d = 0) -> 0; far "
    "background clamps to 1. Layout [B, 1, crop_px, crop_px] float32, row-major, row = image row.")
CODEBOOK_NORMALISATION = (
    "codebook renders of the canonical instance use the crop convention: object pixels as above, "
    "pixels with nothing behind the object = far background = 1 (not 0 as in ae_target)")
POINT_NORMALISATION = (
    "points in the estimated object frame divided by the estimated size s: "
    "p = R^T (p_camera - t) / s (NOCS canonical frame, box diagonal 1), [1, 512, 3] as x, y, z; "
    "farthest point sampled to 512, repeats when fewer")
SDF_NORMALISATION = (
    "input row = [latent (latent_dim), x, y, z] with x, y, z in the canonical frame (box "
    "diagonal 1, i.e. p_object / s); output = signed distance in the same units, truncated: "
    "clamp it to [-clamp, clamp]")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--data", required=True, type=Path, help="dataset written by icaps datagen")
    p.add_argument("--out", required=True, type=Path, help="model directory, e.g. models/mug")
    p.add_argument("--run-dir", type=Path, help="checkpoints (default training/runs/<category>)")
    p.add_argument("--resume", action="store_true", help="continue from the run dir's checkpoints")
    p.add_argument("--threads", type=int, default=2, help="torch intra-op threads for training")
    p.add_argument("--seed", type=int, default=0, help="seed of batch sampling and augmentation")
    p.add_argument("--steps-ae", type=int, default=20000)
    p.add_argument("--steps-sdf", type=int, default=6000)
    p.add_argument("--steps-latent", type=int, default=8000)
    p.add_argument("--ae-batch", type=int, default=64)
    p.add_argument("--ae-lr", type=float, default=2e-4)
    p.add_argument("--sdf-shapes", type=int, default=16, help="shapes per DeepSDF batch")
    p.add_argument("--sdf-points", type=int, default=1024, help="points per shape per batch")
    p.add_argument("--latent-batch", type=int, default=32)
    p.add_argument("--latent-lr", type=float, default=5e-4)
    p.add_argument("--recon-steps", type=int, default=300, help="latent optimisation steps")
    p.add_argument("--recon-points", type=int, default=2048, help="points per step per shape")
    p.add_argument("--eval-resolution", type=int, default=48, help="surface extraction grid")
    p.add_argument("--eval-shapes", type=int, default=16, help="shapes per Chamfer evaluation")
    p.add_argument("--eval-clouds", type=int, default=48, help="val clouds for LatentNet Chamfer")
    p.add_argument("--codebook-max", type=int, default=20000, help="proxy codebook entries")
    p.add_argument("--calib-batches", type=int, default=32, help="int8 calibration batches of 8")
    p.add_argument("--timing-runs", type=int, default=50, help="onnxruntime timing repetitions")
    p.add_argument("--checkpoint-every", type=int, default=500)
    p.add_argument("--log-every", type=int, default=100)
    return p.parse_args(argv)


def setup_logging(out: Path) -> None:
    LOG.setLevel(logging.INFO)
    LOG.handlers.clear()
    fmt = logging.Formatter("%(asctime)s %(message)s", "%Y-%m-%d %H:%M:%S")
    for handler in (logging.FileHandler(out / "train.log"), logging.StreamHandler(sys.stdout)):
        handler.setFormatter(fmt)
        LOG.addHandler(handler)
    LOG.propagate = False


def record_summary(record: TrainingRecord, **extra: object) -> dict:
    return {"steps": record.steps, "seconds": round(record.seconds, 2),
            "steps_per_s": round(record.steps_per_s, 3),
            "final_loss": record.final("loss"), **extra, "history": record.downsampled()}


def spread(n_items: int, count: int) -> np.ndarray:
    """``count`` indices spread evenly over ``n_items`` (all of them if fewer)."""
    if n_items <= count:
        return np.arange(n_items)
    return np.unique(np.linspace(0, n_items - 1, count).round().astype(int))


def chamfer_summary(values: np.ndarray) -> dict:
    """Chamfer statistics reported x1e-3 (canonical units squared)."""
    finite = values[np.isfinite(values)]
    return {"count": int(values.size), "empty_surfaces": int(values.size - finite.size),
            "mean_x1e3": float(finite.mean() * 1e3) if finite.size else float("inf"),
            "median_x1e3": float(np.median(finite) * 1e3) if finite.size else float("inf")}


# --------------------------------------------------------------------------- auto-encoder

def make_ae_trainer(args: argparse.Namespace, data: CategoryData) -> ae.AeTrainer:
    """A fresh auto-encoder and its trainer, configured from the command line."""
    model = ae.AutoEncoder(ae.AeConfig(crop_px=data.crop_px))
    train_cfg = ae.AeTrainConfig(batch=args.ae_batch, lr=args.ae_lr, seed=args.seed)
    train_cfg = replace(train_cfg, augment=replace(train_cfg.augment, crop_px=data.crop_px))
    return ae.AeTrainer(model, data.ae_train, train_cfg)


def stage_ae(args: argparse.Namespace, data: CategoryData, run_dir: Path) -> tuple[ae.AutoEncoder, dict]:
    trainer = make_ae_trainer(args, data)
    model, cfg = trainer.model, trainer.model.cfg
    record = run_training(trainer, args.steps_ae, run_dir, args.resume, args.checkpoint_every,
                          args.log_every)
    val = ae.evaluate_reconstruction(model, data.ae_val, trainer.cfg.bootstrap_fraction)
    LOG.info("ae val bootstrapped L2 %.5f, MSE %.5f", val["bootstrap_l2"], val["mse"])
    metrics = record_summary(record, batch=args.ae_batch, val=val,
                             encoder_macs=count_macs(model.encoder, torch.zeros(1, 1, cfg.crop_px, cfg.crop_px)),
                             config=asdict(cfg))
    return model, metrics


def retrieval_proxy(encode_fn, data: CategoryData, limit: int) -> dict:
    """Rotation retrieval against a codebook of encoded canonical targets (see ae.rotation_retrieval)."""
    book = spread(len(data.ae_train), limit)
    codes_book = encode_fn(ae.codebook_style(data.ae_train.target[book]))
    codes_val = encode_fn(data.ae_val.input[:])
    return ae.rotation_retrieval(codes_val, np.asarray(data.ae_val.rotation), codes_book,
                                 np.asarray(data.ae_train.rotation)[book],
                                 data.category in Y_SYMMETRIC)


# --------------------------------------------------------------------------- DeepSDF

def make_sdf_trainer(args: argparse.Namespace, data: CategoryData) -> deepsdf.SdfTrainer:
    """A fresh SDF decoder with its latent codes and trainer."""
    decoder = deepsdf.SdfDecoder(deepsdf.SdfConfig(latent_dim=data.latent_dim))
    return deepsdf.SdfTrainer(decoder, data.shapes_train, deepsdf.SdfTrainConfig(
        shapes_per_batch=args.sdf_shapes, points_per_shape=args.sdf_points, seed=args.seed))


def stage_sdf(args: argparse.Namespace, data: CategoryData,
              run_dir: Path) -> tuple[deepsdf.SdfDecoder, np.ndarray, np.ndarray, dict]:
    trainer = make_sdf_trainer(args, data)
    decoder, cfg = trainer.decoder, trainer.decoder.cfg
    record = run_training(trainer, args.steps_sdf, run_dir, args.resume, args.checkpoint_every,
                          args.log_every)
    train_latents = trainer.latents.detach().numpy().copy()

    recon_cfg = deepsdf.ReconstructConfig(steps=args.recon_steps, points_per_step=args.recon_points,
                                          seed=args.seed)
    cache = run_dir / "val_latents.pt"
    key = {"sdf_steps": record.steps, "recon": asdict(recon_cfg)}
    saved = torch.load(cache, weights_only=False) if args.resume and cache.is_file() else None
    if saved is not None and saved["key"] == key:
        val_latents, val_fit = saved["latents"], saved["fit"]
        LOG.info("sdf: reusing reconstructed val latents from %s", cache)
    else:
        started = time.perf_counter()
        val_latents, val_fit = deepsdf.reconstruct(decoder, data.shapes_val.sdf_points,
                                                   data.shapes_val.sdf_values, recon_cfg)
        LOG.info("sdf: reconstructed %d val latents in %.1f s", len(val_latents),
                 time.perf_counter() - started)
        torch.save({"key": key, "latents": val_latents, "fit": val_fit}, cache)

    res = args.eval_resolution
    tr = spread(data.shapes_train.shape_count, args.eval_shapes)
    va = spread(data.shapes_val.shape_count, args.eval_shapes)
    cd_train = deepsdf.chamfer_of_latents(decoder, train_latents[tr],
                                          data.shapes_train.surface_points[tr], res)
    cd_val = deepsdf.chamfer_of_latents(decoder, val_latents[va], data.shapes_val.surface_points[va], res)
    LOG.info("sdf Chamfer x1e-3 mean (median): train (trained codes) %.3f (%.3f), "
             "val (reconstructed) %.3f (%.3f)", np.mean(cd_train) * 1e3, np.median(cd_train) * 1e3,
             np.mean(cd_val) * 1e3, np.median(cd_val) * 1e3)
    metrics = record_summary(
        record, final_l1=record.final("l1"), shapes_per_batch=args.sdf_shapes,
        points_per_shape=args.sdf_points, config=asdict(cfg),
        macs_per_point=count_macs(decoder, torch.zeros(1, cfg.input_dim)),
        reconstruct=asdict(recon_cfg), val_reconstruct_l1_mean=float(np.mean(val_fit)),
        chamfer_train=chamfer_summary(cd_train), chamfer_val=chamfer_summary(cd_val),
        latent_norm_mean=float(np.linalg.norm(train_latents, axis=1).mean()))
    return decoder, train_latents, val_latents, metrics


# --------------------------------------------------------------------------- LatentNet

def make_latent_trainer(args: argparse.Namespace, data: CategoryData,
                        train_latents: np.ndarray) -> latentnet.LatentTrainer:
    """A fresh LatentNet regressing ``train_latents`` (one row per training shape)."""
    cfg = latentnet.LatentNetConfig(points=data.shapes_train.pc_points.shape[1],
                                    latent_dim=data.latent_dim)
    return latentnet.LatentTrainer(latentnet.LatentNet(cfg), data.shapes_train, train_latents,
                                   latentnet.LatentTrainConfig(batch=args.latent_batch,
                                                               lr=args.latent_lr, seed=args.seed))


def stage_latent(args: argparse.Namespace, data: CategoryData, run_dir: Path,
                 decoder: deepsdf.SdfDecoder, train_latents: np.ndarray,
                 val_latents: np.ndarray) -> tuple[latentnet.LatentNet, dict]:
    trainer = make_latent_trainer(args, data, train_latents)
    model, cfg = trainer.model, trainer.model.cfg
    record = run_training(trainer, args.steps_latent, run_dir, args.resume,
                          args.checkpoint_every, args.log_every)
    val = data.shapes_val
    metrics = record_summary(record, batch=args.latent_batch, config=asdict(cfg),
                             macs=count_macs(model, torch.zeros(1, cfg.points, 3)))
    if len(val.pc_points) == 0:
        LOG.warning("latentnet: no validation clouds, evaluation skipped")
        nan = float("nan")
        metrics.update(val_mse=nan, val_target_mean_square=nan,
                       chamfer_val_predicted=chamfer_summary(np.zeros(0)))
        return model, metrics
    pred = latentnet.predict(model, val.pc_points)
    target = val_latents[val.pc_instance]
    val_mse = float(np.mean((pred - target) ** 2))
    pick = spread(len(pred), args.eval_clouds)
    cd_pred = deepsdf.chamfer_of_latents(decoder, pred[pick], val.surface_points[val.pc_instance[pick]],
                                         args.eval_resolution)
    LOG.info("latentnet val MSE %.6f (codes' mean square %.6f), val Chamfer x1e-3 mean %.3f, "
             "median %.3f", val_mse, float(np.mean(target**2)), np.mean(cd_pred) * 1e3,
             np.median(cd_pred) * 1e3)
    metrics.update(val_mse=val_mse, val_target_mean_square=float(np.mean(target**2)),
                   chamfer_val_predicted=chamfer_summary(cd_pred))
    return model, metrics


# --------------------------------------------------------------------------- export

def unit_crops(crops_u8: np.ndarray) -> np.ndarray:
    return (np.asarray(crops_u8, dtype=np.float32) / 255.0)[:, None]


def stage_export(args: argparse.Namespace, data: CategoryData, out: Path, model: ae.AutoEncoder,
                 decoder: deepsdf.SdfDecoder, net: latentnet.LatentNet, val_latents: np.ndarray,
                 retrieval_f32: dict) -> tuple[dict, dict]:
    """Write every file of the model directory; returns (manifest ``nets`` and ``golden`` tables).

    ``retrieval_f32`` is the float encoder's rotation-retrieval proxy, the int8 baseline.
    """
    nets: dict[str, dict] = {}
    golden: dict[str, dict] = {}
    runs = args.timing_runs
    enc = model.encoder.eval()
    px = data.crop_px

    def save(name: str, arr: np.ndarray) -> str:
        np.save(out / name, np.ascontiguousarray(arr))
        return name

    def add_net(key: str, path: Path, torch_model: torch.nn.Module | None, x: np.ndarray,
                items: int, **extra: object) -> None:
        sig = export.io_signature(path)
        diff = export.check_against_torch(path, torch_model, x) if torch_model is not None else None
        ms = export.ort_time_ms(path, x, runs)
        entry = {**manifest.file_entry(out, path.name),
                 "input_name": sig["input"]["name"], "input_shape": sig["input"]["shape"],
                 "input_dtype": sig["input"]["dtype"], "output_name": sig["output"]["name"],
                 "output_shape": sig["output"]["shape"], "output_dtype": sig["output"]["dtype"],
                 "opset": sig["opset"], "ops": export.op_histogram(path),
                 "ort_ms_per_call_1thread": round(ms, 4),
                 "ort_ms_per_item_1thread": round(ms / items, 4), **extra}
        if diff is not None:
            entry["ort_max_abs_diff_vs_torch"] = diff
            entry["ort_tolerance"] = export.EXPORT_TOLERANCE
        nets[key] = entry
        LOG.info("export %s: %s, ORT 1 thread %.3f ms per call%s", key, path.name, ms,
                 f", max |ORT - torch| {diff:.2e}" if diff is not None else "")

    # Encoder, chunk of 8 and single crop; golden = the first val crops.
    x8 = unit_crops(data.ae_val.input[:ENCODER_CHUNK])
    if x8.shape[0] < ENCODER_CHUNK:
        x8 = np.concatenate([x8] * ENCODER_CHUNK)[:ENCODER_CHUNK]
    f8 = export.export_onnx(enc, torch.from_numpy(x8), out / f"encoder_b{ENCODER_CHUNK}.onnx",
                            "crop", "code")
    f1 = export.export_onnx(enc, torch.from_numpy(x8[:1]), out / "encoder_b1.onnx", "crop", "code")
    enc_macs = count_macs(enc, torch.from_numpy(x8[:1]))
    add_net("encoder", f8, enc, x8, ENCODER_CHUNK, macs_per_item=enc_macs, crop_px=px)
    add_net("encoder_b1", f1, enc, x8[:1], 1, macs_per_item=enc_macs, crop_px=px)
    with torch.no_grad():
        code8 = enc(torch.from_numpy(x8)).numpy()
    golden["encoder"] = {**manifest.file_entry(out, save("golden_encoder_input.npy", x8), "input_"),
                         **manifest.file_entry(out, save("golden_encoder_output.npy", code8), "output_"),
                         "net": f8.name, "tolerance": export.EXPORT_TOLERANCE}

    # int8 encoder (QOp-std) calibrated on training crops; accuracy measured on val crops.
    calib_idx = spread(len(data.ae_train), args.calib_batches * ENCODER_CHUNK)
    calib = unit_crops(data.ae_train.input[calib_idx])
    usable = calib.shape[0] // ENCODER_CHUNK * ENCODER_CHUNK
    batches = [calib[s:s + ENCODER_CHUNK] for s in range(0, usable, ENCODER_CHUNK)] or [x8]
    f8q = export.quantize_qop_std(f8, out / f"encoder_b{ENCODER_CHUNK}_int8.onnx", batches)

    def encode_ort(path: Path):
        sess = export.session(path)

        def run(crops_u8: np.ndarray) -> np.ndarray:
            x = unit_crops(crops_u8)
            n = x.shape[0]
            pad = (-n) % ENCODER_CHUNK
            x = np.concatenate([x, np.repeat(x[-1:], pad, 0)]) if pad else x
            codes = [sess.run(None, {"crop": x[s:s + ENCODER_CHUNK]})[0]
                     for s in range(0, x.shape[0], ENCODER_CHUNK)]
            return np.concatenate(codes)[:n]
        return run

    val_u8 = data.ae_val.input[:]
    codes_f = encode_ort(f8)(val_u8)
    codes_q = encode_ort(f8q)(val_u8)
    cos = np.sum(codes_f * codes_q, 1) / np.maximum(
        np.linalg.norm(codes_f, axis=1) * np.linalg.norm(codes_q, axis=1), 1e-12)
    accuracy = {"code_cosine_mean": float(cos.mean()), "code_cosine_min": float(cos.min()),
                "rotation_retrieval_f32": retrieval_f32,
                "rotation_retrieval_int8": retrieval_proxy(encode_ort(f8q), data, args.codebook_max)}
    add_net("encoder_int8", f8q, None, x8, ENCODER_CHUNK,
            quantisation="onnxruntime quantize_static QOperator after Gemm -> MatMul + Add; "
                         f"ops {list(export.QOP_STD_OPS)}; per-tensor; uint8 activations, int8 "
                         f"weights; MinMax calibration on {usable or ENCODER_CHUNK} training crops",
            accuracy_vs_f32=accuracy, crop_px=px)
    q_out = export.ort_run(f8q, x8)
    golden["encoder_int8"] = {**manifest.file_entry(out, "golden_encoder_input.npy", "input_"),
                              **manifest.file_entry(out, save("golden_encoder_int8_output.npy", q_out), "output_"),
                              "net": f8q.name,
                              "tolerance_note": "onnxruntime output; int8 kernels may round differently"}
    LOG.info("int8 encoder: code cosine vs f32 mean %.4f min %.4f; retrieval median %.1f deg "
             "(f32 %.1f deg)", accuracy["code_cosine_mean"], accuracy["code_cosine_min"],
             accuracy["rotation_retrieval_int8"]["median_deg"],
             accuracy["rotation_retrieval_f32"]["median_deg"])

    # LatentNet on the first val cloud (a training cloud if there is none).
    clouds = data.shapes_val.pc_points if len(data.shapes_val.pc_points) else data.shapes_train.pc_points
    pts = np.asarray(clouds[:1], dtype=np.float32)
    fl = export.export_onnx(net.eval(), torch.from_numpy(pts), out / "latentnet.onnx", "points", "latent")
    add_net("latentnet", fl, net, pts, 1, macs_per_item=count_macs(net, torch.from_numpy(pts)),
            points=int(pts.shape[1]), latent_dim=data.latent_dim)
    with torch.no_grad():
        lat = net(torch.from_numpy(pts)).numpy()
    golden["latentnet"] = {**manifest.file_entry(out, save("golden_latentnet_input.npy", pts), "input_"),
                           **manifest.file_entry(out, save("golden_latentnet_output.npy", lat), "output_"),
                           "net": fl.name, "tolerance": export.EXPORT_TOLERANCE}

    # SDF decoder: the first val shape's reconstructed latent with its first sample points.
    q_pts = np.asarray(data.shapes_val.sdf_points[0], dtype=np.float32)
    q_pts = np.resize(q_pts, (SDF_QUERY_POINTS, 3))
    q = np.concatenate([np.repeat(val_latents[:1].astype(np.float32), SDF_QUERY_POINTS, 0), q_pts], 1)
    fs = export.export_onnx(decoder.eval(), torch.from_numpy(q), out / "sdf_decoder.onnx",
                            "latent_xyz", "sdf")
    sdf_macs = count_macs(decoder, torch.from_numpy(q[:1]))
    add_net("sdf_decoder", fs, decoder, q, SDF_QUERY_POINTS, macs_per_item=sdf_macs,
            latent_dim=data.latent_dim, clamp=decoder.cfg.clamp, activation="relu",
            output_activation="none")
    header, bin_path = sdf_weights.write_weights(decoder, out)
    _, layers = sdf_weights.load_weights(header)
    f_np, grad_np = sdf_weights.evaluate(layers, q)
    with torch.no_grad():
        f_torch = decoder(torch.from_numpy(q)).numpy()[:, 0]
    weights_diff = float(np.max(np.abs(f_np - f_torch)))
    if not weights_diff <= export.EXPORT_TOLERANCE:
        raise export.ExportError(f"{header}: numpy evaluation differs from torch by {weights_diff}")
    nets["sdf_decoder_weights"] = {**manifest.file_entry(out, header.name),
                                   **manifest.file_entry(out, bin_path.name, "data_"),
                                   "format": sdf_weights.FORMAT, "version": sdf_weights.VERSION,
                                   "numpy_max_abs_diff_vs_torch": weights_diff}
    golden["sdf_decoder"] = {**manifest.file_entry(out, save("golden_sdf_decoder_input.npy", q), "input_"),
                             **manifest.file_entry(out, save("golden_sdf_decoder_output.npy", f_torch[:, None]), "output_"),
                             **manifest.file_entry(out, save("golden_sdf_decoder_gradient.npy", grad_np.astype(np.float32)), "gradient_"),
                             "net": fs.name, "tolerance": export.EXPORT_TOLERANCE,
                             "gradient_note": "d sdf / d (x, y, z), [Q, 3], from sdf_weights.evaluate"}
    return nets, golden


# --------------------------------------------------------------------------- outputs

def plot_losses(out: Path, records: dict[str, dict]) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(records), figsize=(5 * len(records), 3.6))
    for ax, (name, rec) in zip(np.atleast_1d(axes), records.items()):
        for key, series in rec["history"].items():
            arr = np.asarray(series)
            if arr.size:
                ax.plot(arr[:, 0], arr[:, 1], label=key)
        ax.set_title(name)
        ax.set_xlabel("step")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.tight_layout()
    path = out / "loss_curves.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    setup_logging(args.out)
    torch.set_num_threads(args.threads)
    data = load_category(args.data)
    run_dir = args.run_dir or TRAINING_DIR / "runs" / data.category
    run_dir.mkdir(parents=True, exist_ok=True)
    LOG.info("category %s: %d/%d crops, %d/%d shapes, %d/%d clouds; run dir %s; %d threads",
             data.category, len(data.ae_train), len(data.ae_val), data.shapes_train.shape_count,
             data.shapes_val.shape_count, data.shapes_train.pc_points.shape[0],
             data.shapes_val.pc_points.shape[0], run_dir, args.threads)
    started = time.perf_counter()

    model, ae_metrics = stage_ae(args, data, run_dir)
    ae_metrics["rotation_retrieval_proxy"] = retrieval_proxy(lambda c: ae.encode(model.encoder, c),
                                                             data, args.codebook_max)
    LOG.info("ae rotation retrieval proxy: median %.1f deg",
             ae_metrics["rotation_retrieval_proxy"]["median_deg"])
    decoder, train_latents, val_latents, sdf_metrics = stage_sdf(args, data, run_dir)
    net, latent_metrics = stage_latent(args, data, run_dir, decoder, train_latents, val_latents)
    nets, golden = stage_export(args, data, args.out, model, decoder, net, val_latents,
                                ae_metrics["rotation_retrieval_proxy"])

    nets["encoder"].update(training_steps=ae_metrics["steps"], final_loss=ae_metrics["final_loss"],
                           loss="bootstrapped L2, top 12.2 % pixels")
    nets["sdf_decoder"].update(training_steps=sdf_metrics["steps"],
                               final_loss=sdf_metrics["final_loss"],
                               final_l1=sdf_metrics["final_l1"],
                               loss="L1 to clamp(sdf, -0.1, 0.1) + 1e-4 |z|^2")
    nets["latentnet"].update(training_steps=latent_metrics["steps"],
                             final_loss=latent_metrics["final_loss"], loss="MSE to DeepSDF codes")
    records = {"ae": ae_metrics, "sdf": sdf_metrics, "latentnet": latent_metrics}
    plot_losses(args.out, records)
    commit, dirty = manifest.git_commit(TRAINING_DIR)
    metrics = {"category": data.category, "data": str(args.data), "seed": args.seed,
               "threads": args.threads, "total_seconds": round(time.perf_counter() - started, 1),
               **records, "export": nets}
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")

    doc = {
        "format_version": manifest.FORMAT_VERSION,
        "category": data.category,
        "created_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "git_commit": commit,
        "git_dirty": dirty,
        "crop_px": data.crop_px,
        "latent_dim": data.latent_dim,
        "code_dim": model.cfg.code_dim,
        "encoder_chunk": ENCODER_CHUNK,
        "data": {"seed": int(data.meta["seed"]), "canonical": str(data.meta["canonical"]),
                 "train_instances": list(data.meta["train_instances"]),
                 "val_instances": list(data.meta["val_instances"]),
                 "ae_train_crops": len(data.ae_train), "ae_val_crops": len(data.ae_val),
                 "train_clouds": int(data.shapes_train.pc_points.shape[0]),
                 "training_seed": args.seed},
        "normalisation": {"crop": CROP_NORMALISATION, "codebook": CODEBOOK_NORMALISATION,
                          "points": POINT_NORMALISATION,
                          "sdf": SDF_NORMALISATION, "sdf_clamp": decoder.cfg.clamp,
                          # Crop geometry of the training data (Rust's RoI and codebook renders):
                          # crop side = side_per_size * s metres; canonical renders at z0 * s.
                          "z0": float(data.meta["z0"]),
                          "side_per_size": float(data.meta["side_per_size"])},
        "nets": nets,
        "golden": golden,
        "evaluation": {
            "ae_val_bootstrap_l2": ae_metrics["val"]["bootstrap_l2"],
            "ae_val_mse": ae_metrics["val"]["mse"],
            "ae_rotation_retrieval_median_deg": ae_metrics["rotation_retrieval_proxy"]["median_deg"],
            "sdf_val_chamfer_median_x1e3": sdf_metrics["chamfer_val"]["median_x1e3"],
            "sdf_val_chamfer_mean_x1e3": sdf_metrics["chamfer_val"]["mean_x1e3"],
            "latentnet_val_chamfer_median_x1e3": latent_metrics["chamfer_val_predicted"]["median_x1e3"],
            "latentnet_val_chamfer_mean_x1e3": latent_metrics["chamfer_val_predicted"]["mean_x1e3"],
            "latentnet_val_mse": latent_metrics["val_mse"],
            "chamfer_definition": "(sum_a min_b |a-b|^2 + sum_b min_a |b-a|^2) / (N_a + N_b), "
                                  "canonical units^2, x1e-3",
        },
    }
    path = manifest.write_manifest(args.out / "manifest.toml", doc)
    problems = manifest.verify_manifest(path)
    if problems:
        for p in problems:
            LOG.error("manifest: %s", p)
        return 1
    LOG.info("done in %.1f s: %s", time.perf_counter() - started, path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
