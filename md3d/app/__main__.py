"""`python -m md3d.app`: serve the app on 127.0.0.1:7860 (GRADIO_SERVER_NAME / GRADIO_SERVER_PORT override).

MD3D_APP_AUTH=user:password (or the path of a file with one user:password per line) asks for a login;
served on another address than loopback without one, the app says so in a `warning:` line at start.
"""

from __future__ import annotations

import ipaddress
import os
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

from md3d.app.budget import ClientBudget
from md3d.errors import InputError


def app_auth(value: str | None) -> list[tuple[str, str]] | None:
    """The logins of MD3D_APP_AUTH: `user:password`, or a file of such lines ('#' comments); None unset."""
    if not value:
        return None
    path = Path(value)
    lines = path.read_text().splitlines() if path.is_file() else [value]
    logins = []
    for line in (x.strip() for x in lines):
        if not line or line.startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            where = f"{path} " if path.is_file() else ""
            raise InputError(f"MD3D_APP_AUTH: {where}expected user:password (or a file of such lines)")
        logins.append((user, password))
    if not logins:
        raise InputError(f"MD3D_APP_AUTH: {path} holds no user:password line")
    return logins


def is_loopback(host: str) -> bool:
    """True for an address only this machine can reach (127.x, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def open_warning(host: str, auth: list | None) -> str | None:
    """The start-up warning for a page anyone on the network can use, else None."""
    if auth or is_loopback(host):
        return None
    return (f"the app listens on {host} without a login: anyone who can reach it can run jobs and read its run "
            "folders; set MD3D_APP_AUTH=user:password (or a file of such lines)")


@dataclass
class AppOptions:
    """Options of `python -m md3d.app` (`key=value`)."""

    host: str = field(default_factory=lambda: os.environ.get("GRADIO_SERVER_NAME", "127.0.0.1"),
                      metadata={"help": "address to listen on (default $GRADIO_SERVER_NAME or 127.0.0.1)"})
    port: int = field(default_factory=lambda: int(os.environ.get("GRADIO_SERVER_PORT", "7860")),
                      metadata={"help": "port (default $GRADIO_SERVER_PORT or 7860)"})
    out_root: str = field(default="outputs/app", metadata={"help": "where the run folders go"})
    run_demo_on_load: bool = field(default=False, metadata={
        "help": "generate the demo scene whenever the page loads (scripts/app_screenshot.sh)"})
    demo_frames: int = field(default=0, metadata={"help": "frames of that run (0 = the model's)"})
    demo_steps: int = field(default=0, metadata={"help": "denoising steps of that run (0 = the model's)"})
    max_frames: int = field(default=ClientBudget.max_frames, metadata={
        "help": "the most frames one request may ask for"})
    max_steps: int = field(default=ClientBudget.max_steps, metadata={
        "help": "the most denoising steps one request may ask for"})
    max_planner_iterations: int = field(default=ClientBudget.max_planner_iterations, metadata={
        "help": "the most trajectory-optimisation iterations one request may ask for (planner.iterations)"})
    max_points_per_path: int = field(default=ClientBudget.max_points_per_path, metadata={
        "help": "the most points per planned stage one request may ask for (planner.points_per_path)"})
    max_grid_cells: int = field(default=ClientBudget.max_grid_cells, metadata={
        "help": "the most occupancy voxels one request may ask for (the product of grid.shape)"})

    def budget(self) -> ClientBudget:
        """The per-request bounds these options set."""
        return ClientBudget(**{f.name: getattr(self, f.name) for f in fields(ClientBudget)})


def main(argv: list[str] | None = None) -> None:
    """Parse the options, build the page and serve it until interrupted."""
    from md3d.utils.cli import parse_overrides

    args = parse_overrides(argv, AppOptions(), "python -m md3d.app", __doc__.splitlines()[0])
    try:
        auth = app_auth(os.environ.get("MD3D_APP_AUTH"))
    except (InputError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    warning = open_warning(args.host, auth)
    if warning:
        print(f"warning: {warning}", file=sys.stderr, flush=True)

    # Gradio names a cached file by its content's hash and saves an array's copy in place; two apps on one
    # machine sharing /tmp/gradio could rewrite one file under each other's download, so each app's cache
    # lives under its own run folders.
    os.environ.setdefault("GRADIO_TEMP_DIR", str(Path(args.out_root).resolve() / ".gradio_cache"))
    from md3d.app.session import AppSession
    from md3d.app.ui import build_app

    try:
        budget = args.budget()
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    session = AppSession(args.out_root, budget=budget)
    build_app(session, args.run_demo_on_load, args.demo_frames, args.demo_steps).queue().launch(
        server_name=args.host, server_port=args.port, allowed_paths=[str(session.out_root)], auth=auth)


if __name__ == "__main__":
    main()
