"""`python -m md3d.app`: serve the app on 127.0.0.1:7860 (GRADIO_SERVER_NAME / GRADIO_SERVER_PORT override)."""

from __future__ import annotations

import argparse
import os


def main(argv: list[str] | None = None) -> None:
    """Parse the options, build the page and serve it until interrupted."""
    parser = argparse.ArgumentParser(prog="python -m md3d.app", description=__doc__)
    parser.add_argument("--host", default=os.environ.get("GRADIO_SERVER_NAME", "127.0.0.1"),
                        help="address to listen on (default $GRADIO_SERVER_NAME or 127.0.0.1)")
    parser.add_argument("--port", type=int, default=int(os.environ.get("GRADIO_SERVER_PORT", "7860")),
                        help="port (default $GRADIO_SERVER_PORT or 7860)")
    parser.add_argument("--out-root", default="outputs/app", help="where the run folders go (default outputs/app)")
    parser.add_argument("--run-demo-on-load", action="store_true",
                        help="generate the demo scene whenever the page loads (scripts/app_screenshot.sh)")
    parser.add_argument("--demo-frames", type=int, default=0, help="frames of that run (0 = the model's)")
    parser.add_argument("--demo-steps", type=int, default=0, help="denoising steps of that run (0 = the model's)")
    args = parser.parse_args(argv)

    from md3d.app.session import AppSession
    from md3d.app.ui import build_app

    session = AppSession(args.out_root)
    build_app(session, args.run_demo_on_load, args.demo_frames, args.demo_steps).queue().launch(server_name=args.host, server_port=args.port,
                                      allowed_paths=[str(session.out_root)])


if __name__ == "__main__":
    main()
