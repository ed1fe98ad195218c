"""Data benchmark: synthetic episode generation, DataModule throughput, and a tiny training step's appetite.

    .venv/bin/python benchmarks/bench_data.py [--episodes 6] [--resolution 128] [--frames 14] [--repeats 3]

Tables (medians over repeats):
  1. one synthetic episode (scene + exact occupancy + plan + render, one thread; CPU seconds, so a shared
     machine does not distort it) vs the renderer baseline that rebuilds and re-casts the whole scene
     every frame;
  2. EpisodeDataModule samples/s (2 workers) vs the same pipeline in the main process (0 workers), next to
     the samples/s one tiny training step consumes (the models part's svd_tiny module at the same clips,
     and a bare tiny UNetSpatioTemporalConditionModel forward+backward on a 14x4x16x16 latent); ratio
     column = loader / consumer, target >= 3.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def _median_time(fn, repeats: int, clock=time.perf_counter) -> float:  # noqa: ANN001
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return statistics.median(times)


def bench_generation(args: argparse.Namespace):  # noqa: ANN201
    """Per-episode generation time and the render stage against the rebuild-every-frame baseline."""
    from md3d.data.synthetic.render import SceneRenderer
    from md3d.data.synthetic.world import generate

    cfg = {"image_size": args.resolution, "num_frames": args.frames, "nthreads": 1}
    generate(10_000, cfg)  # warm numba's planner caches and imports
    samples, gen_times = [], []
    for i in range(args.episodes):
        t0 = time.process_time()  # single-threaded: CPU time is one core's time, whatever else runs
        samples.append(generate(i, cfg))
        gen_times.append(time.process_time() - t0)

    def render_cached(smp):  # noqa: ANN001, ANN202
        r = SceneRenderer(smp.scene, nthreads=1)
        for g, c, o in zip(smp.episode.gripper, smp.episode.closed, smp.episode.object, strict=True):
            r.render(g, bool(c), o)

    def render_naive(smp):  # noqa: ANN001, ANN202
        for g, c, o in zip(smp.episode.gripper, smp.episode.closed, smp.episode.object, strict=True):
            SceneRenderer(smp.scene, nthreads=1).render(g, bool(c), o)

    cpu = time.process_time
    cached = statistics.median(_median_time(lambda s=s: render_cached(s), args.repeats, cpu) for s in samples)
    naive = statistics.median(_median_time(lambda s=s: render_naive(s), args.repeats, cpu) for s in samples)
    return samples, statistics.median(gen_times), cached, naive


def _loader_rate(shard_dir: Path, args: argparse.Namespace, workers: int, n: int) -> float:
    from md3d.data.loading.datamodule import EpisodeDataModule

    dm = EpisodeDataModule(shard_dir, image_size=args.resolution, num_frames=args.frames, batch_size=2,
                           num_workers=workers, persistent_workers=False, resampled=True, epoch_size=n)
    it = iter(dm.train_dataloader())
    for _ in range(max(1, 2 * workers)):  # worker start-up (paid once per fit) and the prefetched batches
        next(it)
    t0, count = time.perf_counter(), 0
    for batch in it:
        count += len(batch["key"])
    return count / (time.perf_counter() - t0)


def _svd_tiny_rate(batch: dict, repeats: int) -> float | None:
    """Samples/s of the models part's svd_tiny module: loss, backward, AdamW step (None if unavailable)."""
    import torch

    try:
        from hydra import compose, initialize_config_dir

        from md3d.models import load_backbone
        from md3d.models.config import register_schemas

        register_schemas()

        conf = Path(__file__).resolve().parents[1] / "conf"
        with initialize_config_dir(str(conf), version_base="1.3"):
            cfg = compose(config_name="train", overrides=["backbone=svd_tiny"])
        module = load_backbone(cfg.backbone)
    except Exception as exc:  # noqa: BLE001 - the comparison row is optional
        print(f"(svd_tiny module unavailable: {type(exc).__name__}: {exc})")
        return None
    opt = torch.optim.AdamW([p for p in module.parameters() if p.requires_grad], lr=1e-4)

    def step() -> None:
        loss = module.compute_loss(batch, torch.Generator().manual_seed(0))
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    return len(batch["key"]) / _median_time(step, repeats)


def _unet_rate(frames: int, repeats: int, batch_size: int = 2) -> float:
    """Samples/s of a tiny UNetSpatioTemporalConditionModel forward + backward on (frames, 4, 16, 16) latents."""
    import torch
    from diffusers import UNetSpatioTemporalConditionModel

    torch.manual_seed(0)
    unet = UNetSpatioTemporalConditionModel(
        sample_size=16, in_channels=8, out_channels=4, block_out_channels=(32, 32), layers_per_block=1,
        down_block_types=("CrossAttnDownBlockSpatioTemporal", "DownBlockSpatioTemporal"),
        up_block_types=("UpBlockSpatioTemporal", "CrossAttnUpBlockSpatioTemporal"), cross_attention_dim=16,
        num_attention_heads=(2, 2), addition_time_embed_dim=4, projection_class_embeddings_input_dim=12,
        num_frames=frames)
    opt = torch.optim.AdamW(unet.parameters(), lr=1e-4)
    x = torch.randn(batch_size, frames, 8, 16, 16)
    ctx = torch.randn(batch_size, 1, 16)
    added = torch.randn(batch_size, 3)

    def step() -> None:
        out = unet(x, torch.tensor([10.0] * batch_size), ctx, added_time_ids=added).sample
        opt.zero_grad()
        out.square().mean().backward()
        opt.step()

    step()
    return batch_size / _median_time(step, repeats)


def main() -> None:
    """Run the benchmark and print the tables."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--resolution", type=int, default=128)
    p.add_argument("--frames", type=int, default=14)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--loader-samples", type=int, default=96)
    p.add_argument("--step-resolution", type=int, default=64, help="clip size for the svd_tiny step")
    p.add_argument("--threads", type=int, default=1, help="torch threads of the main process")
    args = p.parse_args()

    import torch
    from rich.console import Console
    from rich.table import Table

    from md3d.data.episodes.shards import write_shards

    # One torch thread per process (as in the loader workers): on a small shared machine torch's default
    # thread count oversubscribes the cores and slows the training step several-fold.
    torch.set_num_threads(args.threads)

    console = Console()
    samples, gen, cached, naive = bench_generation(args)
    t = Table(title=f"synthetic episode {args.frames}x{args.resolution}x{args.resolution}, one core (median CPU s)")
    for c in ("stage", "s / episode", "episodes / s", "vs baseline"):
        t.add_column(c, justify="right" if c != "stage" else "left")
    t.add_row("generate (scene+occupancy+plan+render)", f"{gen:.3f}", f"{1 / gen:.2f}", "")
    t.add_row("render, static scene cast once", f"{cached:.3f}", f"{1 / cached:.2f}", f"{naive / cached:.1f}x faster")
    t.add_row("render baseline: rebuild scene per frame", f"{naive:.3f}", f"{1 / naive:.2f}", "1.0x")
    console.print(t)

    with tempfile.TemporaryDirectory() as tmp:
        shard_dir = Path(tmp)
        eps = [s.episode for s in samples]
        write_shards(eps, shard_dir, max_count=2)
        rates = {w: statistics.median(_loader_rate(shard_dir, args, w, args.loader_samples)
                                      for _ in range(args.repeats)) for w in (0, 2)}
        from md3d.data.loading.datamodule import EpisodeDataModule

        dm = EpisodeDataModule(shard_dir, image_size=args.step_resolution, num_frames=args.frames, batch_size=2,
                               num_workers=0)
        batch = next(iter(dm.train_dataloader()))
    svd = _svd_tiny_rate(batch, args.repeats)
    unet = _unet_rate(args.frames, args.repeats)
    t = Table(title=f"DataModule vs consumption, {args.frames}x{args.resolution}x{args.resolution} clips, batch 2")
    for c in ("", "samples / s", "loader (2 workers) / this"):
        t.add_column(c, justify="right" if c else "left")
    t.add_row("EpisodeDataModule, 2 workers", f"{rates[2]:.1f}", "1.0")
    t.add_row("EpisodeDataModule, 0 workers (baseline)", f"{rates[0]:.1f}", f"{rates[2] / rates[0]:.1f}")
    if svd is not None:
        t.add_row(f"svd_tiny training step ({args.step_resolution}px clips)", f"{svd:.2f}", f"{rates[2] / svd:.1f}")
    t.add_row(f"tiny UNet fwd+bwd ({args.frames}x4x16x16 latent)", f"{unet:.2f}", f"{rates[2] / unet:.1f}")
    console.print(t)
    ok = rates[2] >= 3 * max(unet, svd or 0)
    console.print(f"loader >= 3x the tiny step's consumption: {'yes' if ok else 'NO'}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
