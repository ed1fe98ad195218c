"""Training benchmark: the md3d module's step against a bare diffusers step of the same tiny model; latent editing.

    python benchmarks/bench_training.py [--repeats 7] [--steps 10]

1. Training step (tiny SVD and tiny CogVideoX, CPU, one thread): the module's step (VAE encode, CLIP/T5,
   edited latent, loss, backward, AdamW) and the same step driven by a Lightning Trainer, against a bare
   hand-written diffusers step doing the same encoder + denoiser work with the original repeated /
   zero-padded image-latent condition (so the ratio includes building the edited latent). The
   Lightning column is the steady-state time between batch starts. Target: module / bare <= 1.15.
2. Edited-latent construction for 49 frames at 60x90x16 (CogVideoX-5B's latent grid) with pooling and the
   49 -> 13 temporal pooling, against a per-frame loop over the same steps. Target: <= 10 ms.
Numbers are medians over `--repeats` runs.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import lightning as L  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "models"))

TARGET_RATIO = 1.15
TARGET_EDIT_MS = 10.0


def _median_time(fn, repeats: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


class _StepTimer(L.Callback):
    """Lightning callback: seconds between consecutive batch starts (data, step, hooks, logging)."""

    def __init__(self) -> None:
        self.intervals: list[float] = []
        self._last: float | None = None

    def on_train_batch_start(self, *args) -> None:  # noqa: ANN002 - Lightning's hook arguments
        now = time.perf_counter()
        if self._last is not None:
            self.intervals.append(now - self._last)
        self._last = now


def _bare_svd_step(m, batch, opt):
    """SVD fine-tuning written directly against diffusers (repeated first-frame latent condition)."""
    from md3d.models.edm import edm_loss_weight, edm_preconditioning, sample_lognormal_sigmas

    g = torch.Generator().manual_seed(0)
    frames = batch["frames"]
    b, t = frames.shape[:2]
    with torch.no_grad():
        lat = m.vae.encode(frames.flatten(0, 1)).latent_dist.sample(g) * m.vae.config.scaling_factor
        lat = lat.unflatten(0, (b, t))
        first = m.vae.encode(frames[:, 0] + 0.02 * torch.randn(frames[:, 0].shape, generator=g)).latent_dist.mode()
        cond = first[:, None].expand(-1, t, -1, -1, -1)
        x = torch.nn.functional.interpolate(frames[:, 0], size=(32, 32), mode="bicubic", antialias=True)
        emb = m.image_encoder(x).image_embeds[:, None]
        ids = torch.tensor([[4.0, 127.0, 0.02]]).expand(b, 3)
    sigma = sample_lognormal_sigmas(b, 0.7, 1.6, g).view(b, 1, 1, 1, 1)
    noisy = lat + sigma * torch.randn(lat.shape, generator=g)
    c_skip, c_out, c_in, c_noise = edm_preconditioning(sigma)
    out = m.unet(torch.cat([c_in * noisy, cond], 2), c_noise.view(b), encoder_hidden_states=emb,
                 added_time_ids=ids).sample
    loss = (edm_loss_weight(sigma) * (c_skip * noisy + c_out * out - lat) ** 2).mean()
    loss.backward()
    opt.step()
    opt.zero_grad()


def _bare_cog_step(m, batch, opt):
    """CogVideoX I2V fine-tuning written directly against diffusers (zero-padded image latent)."""
    g = torch.Generator().manual_seed(0)
    frames = batch["frames"]
    b = frames.shape[0]
    sf = m.vae.config.scaling_factor
    with torch.no_grad():
        lat = m.vae.encode(frames.permute(0, 2, 1, 3, 4)).latent_dist.sample(g).permute(0, 2, 1, 3, 4) * sf
        img = m.vae.encode(frames[:, :1].permute(0, 2, 1, 3, 4)).latent_dist.sample(g).permute(0, 2, 1, 3, 4) * sf
        cond = torch.cat([img, torch.zeros_like(lat[:, 1:])], 1)
        ids = m.tokenizer(batch["instruction"], padding="max_length", max_length=16, truncation=True,
                          return_tensors="pt").input_ids
        text = m.text_encoder(ids)[0]
    sched = m.noise_scheduler
    ts = torch.randint(0, 1000, (b,), generator=g)
    noise = torch.randn(lat.shape, generator=g)
    noisy = sched.add_noise(lat, noise, ts)
    rope = m._rope(lat.shape[-2], lat.shape[-1], lat.shape[1], lat.device)
    pred = m.transformer(hidden_states=torch.cat([noisy, cond], 2), encoder_hidden_states=text, timestep=ts,
                         image_rotary_emb=rope).sample
    loss = torch.nn.functional.mse_loss(pred, sched.get_velocity(lat, noise, ts))
    loss.backward()
    opt.step()
    opt.zero_grad()


def bench_steps(repeats: int, steps: int) -> list[tuple[str, float, float, float]]:
    """(backbone, bare s/step, module s/step, Lightning s/step) medians."""
    from conftest import compose_backbone, make_batch

    from md3d.models import load_backbone

    rows = []
    for name, size, frames, bare in (("svd_tiny", 16, 5, _bare_svd_step), ("cogvideox_tiny", 32, 9, _bare_cog_step)):
        m = load_backbone(compose_backbone(name, ["train.mode=full", "train.cond_dropout=0.1"]))
        m.train()
        batch = make_batch(2, frames, size)
        opt = torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-5)

        def module_step(m=m, batch=batch, opt=opt):
            m.compute_loss(batch, m._generator(0)).backward()
            opt.step()
            opt.zero_grad()

        t_bare = _median_time(lambda m=m, batch=batch, opt=opt, bare=bare: bare(m, batch, opt), repeats)
        t_mod = _median_time(module_step, repeats)

        loader = torch.utils.data.DataLoader([batch] * (steps + 2), batch_size=None)

        def lightning_fit(m=m, loader=loader):
            timer = _StepTimer()
            trainer = L.Trainer(accelerator="cpu", max_steps=steps, logger=False, enable_checkpointing=False,
                                enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
                                limit_val_batches=0, callbacks=[timer])
            trainer.fit(m, train_dataloaders=loader)
            return statistics.median(timer.intervals[1:])  # steady state: start-to-start of each step

        t_light = statistics.median(lightning_fit() for _ in range(max(1, repeats // 3)))
        rows.append((name, t_bare, t_mod, t_light))
    return rows


def bench_edit(repeats: int) -> tuple[float, ...]:
    """(pooled builder, build 49 frames then pool, per-frame loop) ms for 49 frames at 60x90x16."""
    from md3d.latent_edit import (
        GripperLatentConfig,
        LatentVectors,
        TrajectoryCondition,
        build_edited_latent,
        build_pooled_edited_latent,
        circle_masks,
        cogvideox_temporal_pool,
        gripper_vectors,
        pool_object_vector,
        project_spheres,
    )

    K = np.array([[720.0, 0, 359.5], [0, 720.0, 239.5], [0, 0, 1]])
    t = 49
    s = np.linspace(0, 1, t)[:, None]
    grip = (np.array([-0.2, -0.1, 1.0]) + s * np.array([0.4, 0.2, 0.3])).astype(np.float32)
    obj = grip + np.array([0, 0.05, 0], np.float32)
    closed = s[:, 0] > 0.5
    first = torch.randn(16, 60, 90)
    mask = np.zeros((480, 720), bool)
    mask[200:260, 300:380] = True
    cond = TrajectoryCondition(K=K, gripper_xyz=grip, object_xyz=obj, closed=closed, object_mask=mask,
                               object_radius=0.08, gripper_radius=0.03)
    gcfg = GripperLatentConfig(vector_file=None, bias_scale=0.5, bias_units="scaled", open_bias_file=None,
                               closed_bias_file=None)

    def vectors() -> LatentVectors:
        return LatentVectors(pool_object_vector(first, mask), *gripper_vectors(first, cond, 8, gcfg))

    def vectorised():
        build_pooled_edited_latent(first, cond, 8, vectors())

    def build_then_pool():
        cogvideox_temporal_pool(build_edited_latent(first, cond, 8, vectors()))

    def per_frame():
        vo, vg, bo, bc = (getattr(vectors(), n) for n in ("object_vector", "gripper_vector", "open_bias",
                                                          "closed_bias"))
        frames = [first.clone()]
        for k in range(1, t):
            f = first.clone()
            om = circle_masks(*project_spheres(obj[k:k + 1], 0.08, K, 8), 60, 90)[0]
            gm = circle_masks(*project_spheres(grip[k:k + 1], 0.03, K, 8), 60, 90)[0]
            f[:, om] = vo[:, None]
            f[:, gm] = (vg + (bc if closed[k] else bo))[:, None]
            frames.append(f)
        cogvideox_temporal_pool(torch.stack(frames))

    return tuple(_median_time(f, repeats) * 1e3 for f in (vectorised, build_then_pool, per_frame))


def main() -> None:
    """Run both benchmarks and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(1)
    import logging

    logging.getLogger("lightning").setLevel(logging.ERROR)
    logging.getLogger("lightning.pytorch").setLevel(logging.ERROR)

    rows = bench_steps(args.repeats, args.steps)
    print("\nTraining step, tiny models, CPU 1 thread (median s/step)")
    print(f"{'backbone':<16}{'bare diffusers':>16}{'md3d module':>14}{'ratio':>8}{'Lightning fit':>15}{'ratio':>8}"
          f"{'target':>9}")
    for name, bare, mod, light in rows:
        print(f"{name:<16}{bare:>16.4f}{mod:>14.4f}{mod / bare:>8.2f}{light:>15.4f}{light / bare:>8.2f}"
              f"{'<= ' + str(TARGET_RATIO):>9}")
    fused, full, loop = bench_edit(args.repeats)
    print("\nEdited latent, 49 frames at 60x90x16, pooled vectors + 49->13 (median ms)")
    print(f"{'per-frame loop':>16}{'build + pool':>14}{'pooled builder':>16}{'speed-up':>10}{'target':>10}")
    print(f"{loop:>16.2f}{full:>14.2f}{fused:>16.2f}{loop / fused:>10.1f}{'<= ' + str(TARGET_EDIT_MS):>10}")


if __name__ == "__main__":
    main()
