"""`python -m md3d.app`: serve the app on 127.0.0.1:7860 (GRADIO_SERVER_NAME / GRADIO_SERVER_PORT override)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field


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


def main(argv: list[str] | None = None) -> None:
    """Parse the options, build the page and serve it until interrupted."""
    from md3d.utils.cli import parse_overrides

    args = parse_overrides(argv, AppOptions(), "python -m md3d.app", __doc__.splitlines()[0])

    from md3d.app.session import AppSession
    from md3d.app.ui import build_app

    session = AppSession(args.out_root)
    build_app(session, args.run_demo_on_load, args.demo_frames, args.demo_steps).queue().launch(
        server_name=args.host, server_port=args.port, allowed_paths=[str(session.out_root)])


if __name__ == "__main__":
    main()
