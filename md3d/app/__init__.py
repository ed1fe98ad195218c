"""The md3d app: click an image, see the mask, the 3D plan, the condition and the generated video.

    python -m md3d.app            # Gradio on 127.0.0.1:7860 (GRADIO_SERVER_NAME / GRADIO_SERVER_PORT override)

`session.AppSession` holds the loaded models and runs a job through md3d.pipeline (the same stages as
sample.py); `figures` draws the interactive 3D view and the speed profile; `ui.build_app` lays out the page.
"""
