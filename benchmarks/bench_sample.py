"""Benchmark of sample.py: time per stage on the demo scene, and planning + editing against generation.

Measured here (median of --repeats runs): every stage of the pipeline with the tiny demo backbone; the
planner on the same 64^3 grid for 14 and 49 frames; the latent editing at the real backbones' latent sizes
(SVD 14x4x40x64; CogVideoX 49x16x60x90 pooled to 13 frames, one thread); the CPU's dense fp32 matmul rate
(all threads); and the tiny backbone's time and FLOPs per denoising step.
Extrapolated (no pretrained weights or GPU here): the real backbones' generation time = steps x CFG x the
FLOPs of one full-size denoiser forward (counted exactly with torch's FlopCounterMode on fake tensors, no
memory) / the faster of the two measured CPU rates (which makes generation look as short as possible, so
the ratio is conservative). A last column shows the ratio if the denoiser ran at an H100's dense bf16 peak
(989 TFLOP/s; a bound, not a measurement), where the CPU-side planner would no longer be negligible.

    .venv/bin/python benchmarks/bench_sample.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

H100_BF16_DENSE = 989e12  # FLOP/s, NVIDIA's datasheet figure; not measured here
REAL = {
    # name: (frames, height, width, latent channels, steps, guidance, spatial factor)
    "SVD (14x320x512, 25 steps)": (14, 320, 512, 4, 25, 3.0, 8),
    "CogVideoX-5B I2V (49x480x720, 50 steps)": (49, 480, 720, 16, 50, 6.0, 8),
}


def compose(*overrides: str):
    """conf/sample.yaml with overrides, typed as sample.py runs it (md3d.pipeline.config.SampleConfig)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from md3d.pipeline.config import register_schemas, sample_config

    register_schemas()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return sample_config(hydra_compose("sample", overrides=list(overrides)))


def median(values: list[float]) -> float:
    """Median of a list."""
    return float(statistics.median(values))


def pipeline_runs(repeats: int) -> tuple[list[dict[str, float]], object, object, tuple]:
    """Run the demo `repeats` times in-process (backbone loaded once); per-run stage timings."""
    from md3d.pipeline.generator import LazyGenerator
    from md3d.pipeline.inputs import inputs_from_config
    from md3d.pipeline.run import run_job
    from md3d.pipeline.stages import perceive, plan

    cfg = compose()
    generators = LazyGenerator(cfg)
    generators.get()
    inputs = inputs_from_config(cfg)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        print("warm-up run (numba / torch) ...", file=sys.stderr, flush=True)
        run_job(cfg, inputs, generators, Path(tmp) / "warmup", cfg.to_yaml())  # numba / torch warm-up
        for i in range(repeats):
            runs.append(run_job(cfg, inputs, generators, Path(tmp) / f"run{i}", cfg.to_yaml()).timings)
            total = sum(v for k, v in runs[-1].items() if "/" not in k)
            print(f"run {i + 1}/{repeats}: {total:.2f} s", file=sys.stderr, flush=True)
    scene = perceive(cfg, inputs)
    return runs, cfg, generators.get(), (scene, plan, inputs)


def step_flops(module, cfg, inputs, scene, motion) -> float:
    """FLOPs of one denoising step of the tiny backbone (generate with k+1 steps minus k steps)."""
    from torch.utils.flop_counter import FlopCounterMode

    from md3d.pipeline.stages import condition, generate

    counts = []
    for steps in (1, 2):
        cfg.num_inference_steps = steps
        with FlopCounterMode(display=False) as fc:
            generate(module, condition(module, inputs, scene, motion, 0.03), steps)
        counts.append(fc.get_total_flops())
    cfg.num_inference_steps = None
    return float(counts[1] - counts[0])


def full_size_flops() -> dict[str, float]:
    """FLOPs of one denoiser forward (batch 1) of the real SVD UNet and CogVideoX-5B transformer."""
    import torch
    from diffusers import CogVideoXTransformer3DModel, UNetSpatioTemporalConditionModel
    from torch._subclasses.fake_tensor import FakeTensorMode
    from torch.utils.flop_counter import FlopCounterMode

    out = {}
    with FakeTensorMode(allow_non_fake_inputs=True):
        unet = UNetSpatioTemporalConditionModel()  # diffusers' defaults are SVD's UNet (1.5 B parameters)
        with FlopCounterMode(display=False) as fc:
            unet(torch.empty(1, 14, 8, 40, 64), torch.tensor(1.0), torch.empty(1, 1, 1024), torch.empty(1, 3))
        out["SVD (14x320x512, 25 steps)"] = float(fc.get_total_flops())
        tr = CogVideoXTransformer3DModel(  # CogVideoX-5B I2V's transformer (5.6 B parameters)
            num_attention_heads=48, attention_head_dim=64, in_channels=32, out_channels=16, num_layers=42,
            sample_width=90, sample_height=60, sample_frames=49, use_rotary_positional_embeddings=True,
            use_learned_positional_embeddings=True, text_embed_dim=4096, time_embed_dim=512)
        with FlopCounterMode(display=False) as fc:
            tr(hidden_states=torch.empty(1, 13, 32, 60, 90), encoder_hidden_states=torch.empty(1, 226, 4096),
               timestep=torch.tensor([1]))
        out["CogVideoX-5B I2V (49x480x720, 50 steps)"] = float(fc.get_total_flops())
    return out


def matmul_rate(n: int = 1536, repeats: int = 5) -> float:
    """Dense fp32 matmul FLOP/s of this CPU (median)."""
    import torch

    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - t0)
    return 2 * n**3 / median(times)


def planning_seconds(scene, frames: int, repeats: int) -> tuple[float, object]:
    """Median planner time on the demo's perceived 64^3 grid for `frames` frames, and the plan."""
    from md3d.planning import plan_pick_and_place

    cfg = compose()
    config = cfg.plan
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        plan = plan_pick_and_place(scene.grid, scene.gripper_start, scene.grasp_point, scene.place_point, frames,
                                   scene.object_voxels, config, object_centre=scene.object_centre)
        times.append(time.perf_counter() - t0)
    return median(times[1:]), plan


def editing_seconds(scene, plan, spec, repeats: int) -> float:
    """Median time of the condition of one sample at a real backbone's latent size (pool, edit, align),
    single-threaded."""
    import torch

    from md3d.geometry import scale_intrinsics
    from md3d.latent_edit import (
        GripperLatentConfig,
        TrajectoryCondition,
        build_edited_latent,
        build_pooled_edited_latent,
        latent_vectors,
    )

    frames, height, width, channels, _, _, factor = spec
    h0, w0 = scene.object_mask.shape
    K = scale_intrinsics(scene.K, width / w0, height / h0)
    rows = (np.arange(height) * h0) // height
    cols = (np.arange(width) * w0) // width
    mask = scene.object_mask[rows][:, cols]
    first = torch.randn(channels, height // factor, width // factor)
    cond = TrajectoryCondition.from_plan(plan, K, mask, scene.object_radius, 0.03)
    gcfg = GripperLatentConfig(vector_file=None, bias_scale=0.5, bias_units="scaled", open_bias_file=None,
                               closed_bias_file=None)
    times = []
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small ops: a thread pool on a shared 2-core machine only adds waiting
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        vectors = latent_vectors(first, cond, factor, gcfg)
        # the condition each backbone builds: SVD the per-frame edited latent, CogVideoX its 4x pooled form
        build = build_pooled_edited_latent if frames == 49 else build_edited_latent
        build(first, cond, factor, vectors)
        times.append(time.perf_counter() - t0)
    torch.set_num_threads(threads)
    return median(times[1:])


def main() -> None:
    """Print the stage table and the extrapolation table."""
    from rich.console import Console
    from rich.table import Table

    from md3d.pipeline.control import motion_from_plan
    from md3d.pipeline.timing import ordered

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    console = Console(width=160)

    runs, cfg, module, (scene, _, inputs) = pipeline_runs(args.repeats)
    stages = ordered({k: median([r.get(k, 0.0) for r in runs]) for k in runs[0]})
    steps = int(cfg.backbone.sampling.num_inference_steps)
    table = Table(title=f"sample.py on the demo scene, tiny demo backbone ({cfg.backbone.num_frames} frames "
                        f"{cfg.backbone.height}x{cfg.backbone.width}, {steps} steps): median of {args.repeats}, "
                        "seconds (measured)")
    table.add_column("stage")
    table.add_column("seconds", justify="right")
    for k, v in stages.items():
        if k != "loading":
            table.add_row("  " + k.split("/")[1] if "/" in k else k, f"{v:.4f}")
    console.print(table)

    tiny_step = stages.get("generation/denoise", stages["generation"]) / steps
    plans = {frames: planning_seconds(scene, frames, args.repeats) for frames in (14, 49)}
    tiny_flops = step_flops(module, cfg, inputs, scene, motion_from_plan(plans[14][1]))
    tiny_rate = tiny_flops / tiny_step
    cpu_rate = matmul_rate()
    rate = max(tiny_rate, cpu_rate)
    full = full_size_flops()
    console.print(f"tiny backbone: {tiny_step * 1e3:.1f} ms and {tiny_flops / 1e6:.1f} MFLOP per step (CFG "
                  f"included) = {tiny_rate / 1e9:.2f} GFLOP/s (measured); dense fp32 matmul on this CPU: "
                  f"{cpu_rate / 1e9:.1f} GFLOP/s (measured); full-size steps extrapolated at {rate / 1e9:.1f} GFLOP/s")

    out = Table(title="planning + editing vs generation for the real backbones (planning, editing measured at "
                      "full size; generation extrapolated)")
    for col in ("backbone", "TFLOP/forward", "est. s/step", "est. generation s", "planning ms", "editing ms",
                "ratio (CPU est.)", "< 1%", "ratio at H100 peak*"):
        out.add_column(col, justify="right" if col != "backbone" else "left")
    for name, spec in REAL.items():
        frames, _, _, _, n_steps, guidance, _ = spec
        plan_time, plan = plans[frames]
        edit = editing_seconds(scene, plan, spec, args.repeats)
        cfg_factor = 2 if guidance > 1 else 1  # classifier-free guidance doubles the batch
        per_step = cfg_factor * full[name] / rate
        gen = n_steps * per_step
        ratio = (plan_time + edit) / gen
        peak = (plan_time + edit) / (n_steps * cfg_factor * full[name] / H100_BF16_DENSE)
        out.add_row(name, f"{full[name] / 1e12:.1f}", f"{per_step:.1f}", f"{gen:.0f}", f"{plan_time * 1e3:.1f}",
                    f"{edit * 1e3:.2f}", f"{100 * ratio:.4f}%", "yes" if ratio < 0.01 else "NO", f"{100 * peak:.1f}%")
    console.print(out)
    console.print("* generation at 989 TFLOP/s dense bf16 with perfect utilisation: a lower bound on GPU time, "
                  "so an upper bound on the ratio; not measured (no GPU here).")


if __name__ == "__main__":
    main()
