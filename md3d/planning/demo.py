"""Planning demo: a procedural tabletop scene -> three-stage plan -> plan_3d.png, velocity.png, plan.npz."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from md3d.errors import InputError
from md3d.utils.cli import parse_overrides, reports_errors
from md3d.utils.typed import require_one_of

ABOUT = ("Plan a pick-and-place in a procedurally generated tabletop scene (a table, an object and a wall "
         "between the object and its target) and write plan_3d.png, velocity.png and plan.npz.")


@dataclass
class DemoOptions:
    """Options of the planning demo (`key=value`)."""

    out: str | None = field(default=None, metadata={"help": "output folder, must not exist yet (default: "
                                                            "outputs/planning_demo/<time>)"})
    seed: int = field(default=0, metadata={"help": "scene seed"})
    grid: int = field(default=64, metadata={"help": "voxels per side (16..256)"})
    frames: int = field(default=49, metadata={"help": "number of frames"})
    method: str = field(default="astar_chomp", metadata={"help": "planner: astar_chomp (the paper's), astar, linear"})
    velocity: str = field(default="sine", metadata={"help": "velocity profile: sine, trapezoid, minjerk, constant"})


@reports_errors
def main(argv: list[str] | None = None) -> Path:
    """Run the demo and print the output folder as the last line."""
    from md3d.planning.config import METHODS
    from md3d.planning.velocity import PROFILES

    args = parse_overrides(argv, DemoOptions(), "python -m md3d.planning.demo", ABOUT)
    if not 16 <= args.grid <= 256:
        raise InputError(f"grid: expected 16..256 voxels per side, got {args.grid}")
    require_one_of("method", args.method, METHODS)
    require_one_of("velocity", args.velocity, PROFILES)
    out = Path(args.out) if args.out else Path("outputs") / "planning_demo" / time.strftime("%Y%m%d-%H%M%S")
    if out.exists():
        raise InputError(f"out: {out} already exists; give a new folder")

    from md3d.planning import PlannerConfig, plan_pick_and_place
    from md3d.planning.planner import warmup
    from md3d.planning.scenes import tabletop_scene
    from md3d.utils.atomic import atomic_dir
    from md3d.viz.planning import plot_motion_3d, plot_speeds

    ready = warmup()  # compiles the numba kernels once (then loads them from the cache), timed apart
    scene = tabletop_scene(args.grid, seed=args.seed)
    config = PlannerConfig.shipped(method=args.method, velocity=args.velocity)
    plan = plan_pick_and_place(scene.grid, scene.start, scene.grasp, scene.place, num_frames=args.frames,
                               object_voxels=scene.object_voxels, config=config)
    with atomic_dir(out) as tmp:
        plan.save(tmp / "plan.npz")
        plot_motion_3d(tmp / "plan_3d.png", scene.grid, plan.gripper_xyz, plan.object_xyz, plan=plan,
                       object_voxels=scene.object_voxels, title=f"tabletop {args.grid}^3, seed {args.seed}", up="z")
        plot_speeds(tmp / "velocity.png", plan.gripper_xyz, plan=plan, title=f"velocity profile: {args.velocity}")
    counts = [int((plan.stage == k).sum()) for k in range(3)]
    print(f"planned {plan.num_frames} frames (approach/manipulate/return: {counts[0]}/{counts[1]}/{counts[2]}) "
          f"with {args.method} + {args.velocity}")
    print(f"kernels ready in {ready:.2f} s; plan timings (ms): " + ", ".join(f"{k} {v * 1e3:.1f}" for k, v in plan.timings.items()))
    for note in plan.adjustments:
        print(f"note: {note}")
    print(out)
    return out


if __name__ == "__main__":
    main()
