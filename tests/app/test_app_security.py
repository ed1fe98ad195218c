"""The app as a trust boundary: injections are a message in the page, logins, file routes only for its runs."""

from __future__ import annotations

import json
import urllib.error
import urllib.request

import pytest

pytest.importorskip("gradio")
pytest.importorskip("gradio_client")

from .test_app import _free_port, served  # noqa: E402, F401 - the served app fixture, used by name


def _status(url: str) -> int:
    try:
        with urllib.request.urlopen(url) as response:
            return response.status
    except urllib.error.HTTPError as exc:
        return exc.code


def _predict(client, extra: str, **kw) -> str:
    _, _, clicks_text, prompt = client.predict(api_name="/demo")
    args = {"source": "demo", "clicks": clicks_text, "prompt": prompt, "planner": "astar_chomp", "velocity": "sine",
            "backbone": "demo", **kw}
    values = client.predict(args["source"], None, None, "", 1000, args["clicks"], args["prompt"], args["backbone"], "",
                            7, 1, 0, args["planner"], args["velocity"], extra, api_name="/run")
    return values[0]


@pytest.mark.parametrize("extra", ["~scene +scene._target_=os.system +scene.command='touch {m}'",
                                   "segmenter._target_=os.system segmenter.command='touch {m}'",
                                   "hydra.run.dir={m}", "planner=os.system"])
def test_more_settings_injection_is_a_message_in_the_page(served, tmp_path, extra):  # noqa: F811
    client, session = served
    marker = tmp_path / "PWNED"
    runs = session.runs
    message = _predict(client, extra.format(m=marker))
    assert message.startswith("**error:** more settings") and not marker.exists()
    assert session.runs == runs  # refused before a run folder was even named


def test_dropdown_values_from_a_client_are_registry_names(served, tmp_path):  # noqa: F811
    from gradio_client.exceptions import AppError

    client, _ = served
    with pytest.raises(AppError, match="not in the list of choices"):  # Gradio's own check, then the session's
        _predict(client, "", planner="md3d.planning.Planner")
    clicks = json.dumps({"object": [76, 128], "target": [184, 117], "gripper": [116, 25],
                         "_target_": "os.system"})
    assert "_target_" in _predict(client, "", clicks=clicks)


def test_file_routes_serve_only_the_run_folders(served):  # noqa: F811
    client, _ = served
    base = client.src.rstrip("/")
    assert _status(f"{base}/gradio_api/file=/etc/passwd") == 403
    assert _status(f"{base}/gradio_api/file=../../../../etc/passwd") == 403


def test_login_when_md3d_app_auth_is_set(tmp_path):
    from gradio_client import Client

    from md3d.app.__main__ import app_auth
    from md3d.app.session import AppSession
    from md3d.app.ui import build_app

    session = AppSession(tmp_path / "runs", demo_ckpt="null")
    app = build_app(session).queue()
    port = _free_port()
    app.launch(server_name="127.0.0.1", server_port=port, prevent_thread_lock=True, quiet=True,
               allowed_paths=[str(session.out_root)], auth=app_auth("ann:s3cret"))
    try:
        base = f"http://127.0.0.1:{port}"
        assert _status(f"{base}/config") == 401 and _status(f"{base}/gradio_api/file=/etc/passwd") == 401
        client = Client(f"{base}/", auth=("ann", "s3cret"), verbose=False)
        assert client.predict(api_name="/demo")[0] == "demo"
    finally:
        app.close()


def test_auth_setting_and_the_open_address_warning(tmp_path, monkeypatch, capsys):
    import gradio as gr

    from md3d.app.__main__ import app_auth, main, open_warning
    from md3d.errors import InputError

    assert app_auth(None) is None and app_auth("ann:a:b") == [("ann", "a:b")]
    logins = tmp_path / "logins"
    logins.write_text("# who may use the app\nann:one\nbob:two\n")
    assert app_auth(str(logins)) == [("ann", "one"), ("bob", "two")]
    for bad in ("ann", ":pw", "ann:"):
        with pytest.raises(InputError, match="user:password"):
            app_auth(bad)
    assert open_warning("127.0.0.1", None) is None and open_warning("localhost", None) is None
    assert open_warning("::1", None) is None and open_warning("0.0.0.0", [("a", "b")]) is None
    assert "without a login" in open_warning("0.0.0.0", None) and open_warning("192.168.1.5", None)

    seen = {}
    monkeypatch.setattr(gr.Blocks, "launch", lambda self, **kw: seen.update(kw))
    monkeypatch.delenv("MD3D_APP_AUTH", raising=False)
    main(["host=0.0.0.0", f"out_root={tmp_path / 'runs'}"])
    err = capsys.readouterr().err
    assert err.startswith("warning: the app listens on 0.0.0.0 without a login") and seen["auth"] is None
    monkeypatch.setenv("MD3D_APP_AUTH", str(logins))
    main(["host=0.0.0.0", f"out_root={tmp_path / 'runs'}"])
    assert "warning" not in capsys.readouterr().err and seen["auth"] == [("ann", "one"), ("bob", "two")]
    monkeypatch.setenv("MD3D_APP_AUTH", "no-colon")
    with pytest.raises(SystemExit) as exit_info:
        main([f"out_root={tmp_path / 'runs'}"])
    assert exit_info.value.code == 2 and capsys.readouterr().err.startswith("error: MD3D_APP_AUTH")
